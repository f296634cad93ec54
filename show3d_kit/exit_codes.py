"""The exit statuses of every ``show3d-kit`` command (README, "Exit codes").

- ``OK`` (0): the command did its work; a check found nothing wrong.
- ``CHECK_FAILED`` (1): a check ran to its end and the thing checked failed it:
  ``validate`` (an invalid or unreadable submission), ``split-check`` (train and eval
  overlap), ``clean-score`` (a score below ``--min-precision`` / ``--min-recall``).
- ``BAD_INPUT`` (2): bad input or usage: a :class:`~show3d_kit.errors.KitError` (one line
  on stderr, nothing half-written), an OS error on an input or output (permission, a
  read-only or full disk: :class:`~show3d_kit.errors.DiskError`, one line naming the path
  and the cause), a module of an extra that is not installed or a third-party module that
  is installed but fails to load (the environment's, not a bug: :mod:`show3d_kit.extras`),
  and click's own usage errors (unknown option, missing argument), which
  are 2 as well.

- ``BUG`` (70, ``EX_SOFTWARE`` of sysexits.h): an uncaught exception, a bug of the kit:
  one line that says so and where the traceback went (a file; stderr with ``-v``).
  Never 1, which would read as "a check failed".
"""

from __future__ import annotations

from typing import Final

OK: Final = 0
CHECK_FAILED: Final = 1
BAD_INPUT: Final = 2
BUG: Final = 70
