"""Progress of long work: a bar for a person at a terminal, a few log lines for a log file.

:func:`progress_bar` takes tqdm's arguments. When stderr is a terminal it is tqdm's
bar, redrawn in place. When it is not (CI, ``make ... > log``) the bar is drawn as a
log line (logger ``show3d_kit.progress``, level INFO) at most once every
:data:`LOG_INTERVAL_S` seconds, plus its first and last state, instead of a carriage-
return redraw per step. ``show3d-kit -q`` (logger ``show3d_kit`` above INFO) hides both.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterable
from typing import Any

from tqdm import tqdm

#: Seconds between two progress lines written to a file.
LOG_INTERVAL_S = 5.0

log = logging.getLogger(__name__)


class _Discard:
    """A file that drops what is written (tqdm's own output, when the bar is a log line)."""

    def write(self, _text: str) -> int:
        return 0

    def flush(self) -> None:
        pass


class _LogLines(tqdm):
    """tqdm drawn as log lines, at most one every ``interval_s`` seconds (first and last always)."""

    #: The clock of the line rate (a test may replace it).
    clock = staticmethod(time.monotonic)

    def __init__(self, *args: Any, interval_s: float | None = None, **kwargs: Any) -> None:
        self._interval_s = LOG_INTERVAL_S if interval_s is None else interval_s
        interval_s = self._interval_s
        self._last_line_t = -float("inf")
        self._closing = False
        kwargs.pop("dynamic_ncols", None)
        kwargs.update(file=_Discard(), mininterval=interval_s, ascii=True)
        super().__init__(*args, **kwargs)

    def display(self, msg: str | None = None, pos: int | None = None) -> bool:
        if msg == "":  # tqdm clearing its line: nothing to clear in a log
            return True
        now = self.clock()
        if self._closing or now - self._last_line_t >= self._interval_s:
            self._last_line_t = now
            log.info("%s", self.__str__() if msg is None else msg)
        return True

    def close(self) -> None:
        self._closing = not self.disable
        super().close()


def _hidden() -> bool:
    """``-q``: the kit's logger was set above INFO (only the CLI sets it)."""
    level = logging.getLogger("show3d_kit").level
    return level != logging.NOTSET and level > logging.INFO


def progress_bar(iterable: Iterable[Any] | None = None, **kwargs: Any) -> tqdm:
    """tqdm's bar (same arguments) for a terminal; log lines every few seconds otherwise."""
    if _hidden():
        kwargs["disable"] = True
    stream = sys.stderr
    if stream is not None and hasattr(stream, "isatty") and stream.isatty():
        return tqdm(iterable, **kwargs)
    return _LogLines(iterable, **kwargs)
