"""Test-wide settings: a run refuses to start on a disk too full for it (one line, not dozens
of ENOSPC errors)."""

from __future__ import annotations

import shutil
import tempfile

import pytest

#: A whole run writes about 0.5 GB under the temporary folder (measured 15 December 2026:
#: 474 MB kept with every folder retained, 388 MB of it the full-path rehearsal).
MIN_FREE_TMP_BYTES = 1 << 30


def pytest_sessionstart(session: pytest.Session) -> None:
    tmp = tempfile.gettempdir()
    free = shutil.disk_usage(tmp).free
    if free < MIN_FREE_TMP_BYTES:
        pytest.exit(
            f"{tmp}: {free / 2**30:.2f} GiB free; the test suite needs at least "
            f"{MIN_FREE_TMP_BYTES / 2**30:.0f} GiB there (it writes about 0.5 GB)",
            returncode=3,
        )
