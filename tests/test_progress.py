"""Progress for people, not for log files (show3d_kit/progress.py)."""

from __future__ import annotations

import logging

import pytest
from tqdm import tqdm

from show3d_kit import progress
from show3d_kit.progress import progress_bar


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class _Terminal:
    def isatty(self) -> bool:
        return True

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass


def _lines(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == "show3d_kit.progress"]


def test_a_log_file_gets_a_line_every_few_seconds(
    caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    clock = _Clock()
    monkeypatch.setattr(progress._LogLines, "clock", clock)
    caplog.set_level(logging.INFO, logger="show3d_kit.progress")
    bar = progress_bar(total=100, desc="train", unit="step")  # stderr is captured: no terminal
    assert isinstance(bar, progress._LogLines)
    for _ in range(100):
        clock.t += 1.0  # one step a second, each one asking to be drawn
        bar.update(1)
        bar.refresh()
    bar.close()
    lines = _lines(caplog)
    interval = progress.LOG_INTERVAL_S
    # the first state, one line per interval of the 100 s, the last state; never a redraw
    assert 100 / interval - 1 <= len(lines) <= 100 / interval + 2
    assert all("\r" not in line and line.startswith("train:") for line in lines)
    assert "100/100" in lines[-1]


def test_a_terminal_gets_the_bar(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.stderr", _Terminal())
    bar = progress_bar(range(3), desc="x")
    assert type(bar) is tqdm
    assert list(bar) == [0, 1, 2]


def test_quiet_hides_the_progress(
    caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    caplog.set_level(logging.INFO, logger="show3d_kit.progress")
    monkeypatch.setattr(logging.getLogger("show3d_kit"), "level", logging.WARNING)
    assert list(progress_bar(range(3), desc="quiet")) == [0, 1, 2]
    monkeypatch.setattr("sys.stderr", _Terminal())
    assert progress_bar(range(3), desc="quiet").disable
    assert _lines(caplog) == []
