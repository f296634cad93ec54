"""Test-wide settings: the labels cache goes to a temporary folder, never the user's cache."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _labels_cache_in_tmp(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SHOW3D_KIT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "kit-cache"))
