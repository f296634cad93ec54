"""Outputs get the mode the umask gives (0644 under umask 022), not 0600 (issue 11).

``package`` writes through submission/file_unit.py and passes today (see
test_package_unit.py). ``evaluate --json``, ``ensemble`` and ``labels`` write
through show3d_kit/atomic.py, whose temporaries come from ``mkstemp`` (0600);
h-robust owns atomic.py and is fixing it. Until that is merged these tests are
expected to fail: they are marked xfail (not strict), and the marker goes once
they pass on main.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.submission.jsonl import write_rows
from show3d_kit.submission.predfile import write_predictions

NEEDS_ATOMIC_FIX = pytest.mark.xfail(
    reason="atomic.py (h-robust) still creates 0600 temporaries; passes after h-robust's fix is merged",
    strict=False,
)
IDS = np.asarray([f"AAA001/mug_x_01:{12 * i:06d}" for i in range(4)])
HANDS = ("left", "right")


@pytest.fixture()
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _inputs(tmp_path: Path) -> tuple[Path, Path]:
    rng = np.random.default_rng(0)
    fields = {h: rng.normal(0, 50, (4, 21, 3)) for h in HANDS}
    mask = {h: np.ones(4, bool) for h in HANDS}
    write_predictions(tmp_path / "p.npz", IDS, fields, mask, {"made_by": "test"})
    write_rows(tmp_path / "labels.jsonl", IDS, fields, mask)
    return tmp_path / "p.npz", tmp_path / "labels.jsonl"


def _mode(path: Path) -> int:
    return path.stat().st_mode & 0o777


@NEEDS_ATOMIC_FIX
def test_evaluate_json_mode(tmp_path: Path, umask_022) -> None:
    pred, labels = _inputs(tmp_path)
    out = tmp_path / "m.json"
    r = CliRunner().invoke(
        cli, ["evaluate", str(pred), "--labels", str(labels), "--json", str(out)]
    )
    assert r.exit_code == 0, r.output
    assert _mode(out) == 0o644


@NEEDS_ATOMIC_FIX
def test_ensemble_mode(tmp_path: Path, umask_022) -> None:
    pred, _ = _inputs(tmp_path)
    out = tmp_path / "e.npz"
    r = CliRunner().invoke(cli, ["ensemble", str(pred), str(pred), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert _mode(out) == 0o644


@NEEDS_ATOMIC_FIX
def test_labels_jsonl_mode(tmp_path: Path, umask_022) -> None:
    _, labels = _inputs(tmp_path)
    assert _mode(labels) == 0o644
