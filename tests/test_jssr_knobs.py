"""The selection's knobs as model-config keys (issues 18, 23): σ of π, the KL weight and the
selector warm-up; `train --set model.surface_sigma_mm=10` trains and run.json records it."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from show3d_kit.constants import SELECTOR_WARMUP_STEPS, SOFT_TARGET_SIGMA_MM, SURF_LOSS_KL_WEIGHT
from show3d_kit.models.batch import synthetic_batch
from show3d_kit.models.registry import build_model, load_variant_config
from tests.test_dataset import make_split
from tests.test_train import REPO, _cli


def test_the_defaults_are_the_papers() -> None:
    for scale in ("smoke", "science", "full"):
        cfg = load_variant_config("full_jssr", scale)
        assert cfg.surface_sigma_mm == SOFT_TARGET_SIGMA_MM == 35.0
        assert cfg.surface_kl_weight == SURF_LOSS_KL_WEIGHT == 0.02
        assert cfg.selector_warmup_steps == SELECTOR_WARMUP_STEPS == 0
        assert cfg.epipolar_ray == "view0_endpoint"


def _parts(step: int, **changes) -> tuple[float, dict[str, float]]:
    torch.manual_seed(0)
    cfg = replace(load_variant_config("full_jssr", "smoke"), **changes)
    model = build_model("full_jssr", cfg)
    model.training_step = step
    batch = synthetic_batch(2, 7, model.input_size_px, seed=1)
    with torch.no_grad():
        total, parts = model.loss(batch, model(batch))
    return float(total), {k: float(v) for k, v in parts.items()}


def test_sigma_kl_weight_and_warm_up_reach_the_loss() -> None:
    total, parts = _parts(0)
    assert total == pytest.approx(parts["main"] + parts["surf"])
    _, sharp = _parts(0, surface_sigma_mm=10.0)
    assert sharp["surf_kl"] > parts["surf_kl"]  # a sharper π is further from a broad P
    _, heavy = _parts(0, surface_kl_weight=0.2)
    assert heavy["surf"] - parts["surf"] == pytest.approx(0.18 * parts["surf_kl"], rel=1e-4)
    # the warm-up freezes parameters (tests/test_selector_warmup.py); the loss stays whole
    warm, wparts = _parts(2, selector_warmup_steps=3)
    assert warm == pytest.approx(wparts["main"] + wparts["surf"]) and wparts["main"] > 0


def test_train_with_a_sharper_sigma_records_it(tmp_path: Path) -> None:
    manifest, store, _ = make_split(tmp_path)
    args = ["train", "--variant", "full_jssr", "--config", str(REPO / "pipelines/train/smoke.toml")]
    args += ["--train", str(manifest), "--store", str(store), "--workers", "0"]
    sets = ["max_steps=1", "global_batch=2", "micro_batch=2", "model.surface_sigma_mm=10"]
    res = _cli(*args, "--out", str(tmp_path / "run"), *[a for s in sets for a in ("--set", s)])
    assert res.exit_code == 0, res.output
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["model_config"]["surface_sigma_mm"] == 10.0
    assert run["model_config"]["surface_kl_weight"] == 0.02
    bad = ["model.surface_sigma_mm=0", 'model.epipolar_ray="sideways"']
    for kv in bad:
        res = _cli(*args, "--out", str(tmp_path / "bad"), "--set", kv)
        assert res.exit_code == 2 and res.output.count("\n") == 1, res.output


def test_a_checkpoint_config_without_epipolar_ray_keeps_its_old_ray() -> None:
    """Configs written before issue 18 had no epipolar_ray: their ray was the coarse
    endpoint's, and the factory builds them so (new configs name theirs)."""
    from show3d_kit.config import to_dict
    from show3d_kit.models.registry import registry_factory

    old = to_dict(load_variant_config("full_jssr", "smoke"))
    del old["epipolar_ray"]
    assert registry_factory().build("full_jssr", old).config.epipolar_ray == "coarse_endpoint"
    new = to_dict(load_variant_config("full_jssr", "smoke"))
    assert registry_factory().build("full_jssr", new).config.epipolar_ray == "view0_endpoint"
