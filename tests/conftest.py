"""Test-wide settings: a run refuses to start on a disk too full for it (one line, not dozens
of ENOSPC errors); ``--core`` runs the tests that need no optional extra.

The core install (no torch) is tested at the lowest versions ``pyproject.toml`` allows
(``.ci/run``): ``pytest --core`` collects only :data:`CORE_TEST_FILES`, whose modules import
no extra, and a test of those files that does need the ``train`` extra carries
``@pytest.mark.train``: it is skipped where a module of that extra is not installed (a module
that is installed but fails to import still fails the test).
"""

from __future__ import annotations

import importlib.util
import shutil
import tempfile
from pathlib import Path

import pytest

from show3d_kit.extras import MODULE_EXTRAS, TRAIN

#: The test files that run on the core install alone (``pytest --core``).
CORE_TEST_FILES: frozenset[str] = frozenset(
    {
        "test_clean.py",
        "test_compare.py",
        "test_core_install.py",
        "test_docs_links.py",
        "test_durable.py",
        "test_ensemble.py",
        "test_evaluate.py",
        "test_exit_codes.py",
        "test_house.py",
        "test_leaderboard.py",
        "test_metrics.py",
        "test_official_semantics.py",
        "test_output_modes.py",
        "test_package_unit.py",
        "test_predfile.py",
        "test_resources.py",
        "test_row_reader.py",
        "test_split.py",
        "test_stale_temporaries.py",
        "test_strict_json.py",
        "test_submission.py",
        "test_wheel.py",
    }
)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--core",
        action="store_true",
        help="run only the tests that need no optional extra (CORE_TEST_FILES of tests/conftest.py)",
    )


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    if not config.getoption("--core") or collection_path.is_dir():
        return None
    if collection_path.name.startswith("test_") and collection_path.suffix == ".py":
        return collection_path.name not in CORE_TEST_FILES or None
    return None


def _missing_train_modules() -> list[str]:
    return sorted(
        m
        for m, (extra, _dist) in MODULE_EXTRAS.items()
        if extra == TRAIN and importlib.util.find_spec(m) is None
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    missing = _missing_train_modules()
    if not missing:
        return
    skip = pytest.mark.skip(reason=f"needs the [train] extra ({', '.join(missing)} not installed)")
    for item in items:
        if item.get_closest_marker("train"):
            item.add_marker(skip)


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
