"""The kit's own files (show3d_kit/resources.py): the default configs wherever the kit is
imported from, and a source checkout told from an installed package."""

from __future__ import annotations

from pathlib import Path

import pytest

from show3d_kit import provenance, resources

ROOT = Path(__file__).resolve().parents[1]


def test_the_default_configs_are_the_checkouts_pipelines() -> None:
    assert resources.pipelines_dir() == (ROOT / "pipelines").resolve()
    assert resources.pipeline_file("train/smoke.toml") == (ROOT / "pipelines/train/smoke.toml")
    assert resources.source_checkout() == ROOT


def test_a_pipelines_path_is_the_kits_unless_it_exists_here(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    packaged = resources.resolve_config_path("pipelines/variants/dino_direct.smoke.toml")
    assert packaged == ROOT / "pipelines/variants/dino_direct.smoke.toml" and packaged.is_file()
    (tmp_path / "pipelines").mkdir()
    (tmp_path / "pipelines" / "mine.toml").write_text("")
    assert resources.resolve_config_path("pipelines/mine.toml") == Path("pipelines/mine.toml")
    assert resources.resolve_config_path("other/x.toml") == Path("other/x.toml")
    assert resources.resolve_config_path(tmp_path / "abs.toml") == tmp_path / "abs.toml"


def test_an_installed_package_has_no_checkout_and_no_commit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    site = tmp_path / "site-packages"
    (site / "show3d_kit").mkdir(parents=True)
    # a repository around the venv is not the kit's
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "show3d-kit"\nversion = "9"\n')
    monkeypatch.setattr(resources, "package_dir", lambda: site / "show3d_kit")
    resources.source_checkout.cache_clear()
    try:
        assert resources.source_checkout() is None
        assert resources.checkout_version() is None
        assert provenance.git_commit().startswith("installed ")
        (site / "pyproject.toml").write_text('[project]\nname = "another-kit"\n')
        resources.source_checkout.cache_clear()
        assert resources.source_checkout() is None
    finally:
        resources.source_checkout.cache_clear()
