"""The main loss's scale (``main_loss_scale_mm``): main terms in units of 100 mm beside L_surf."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from show3d_kit.constants import ABLATION_VARIANTS
from show3d_kit.models.batch import synthetic_batch
from show3d_kit.models.registry import build_model, load_variant_config


def _loss(variant: str, scale: float | None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    torch.manual_seed(0)
    cfg = load_variant_config(variant, "smoke")
    if scale is not None:
        cfg = replace(cfg, main_loss_scale_mm=scale)
    model = build_model(variant, cfg)
    batch = synthetic_batch(2, model.window, model.input_size_px, seed=1)
    with torch.no_grad():
        return model.loss(batch, model(batch))


def test_default_is_the_papers_scale() -> None:
    for variant in ABLATION_VARIANTS:
        assert load_variant_config(variant, "smoke").main_loss_scale_mm == 100.0
        assert load_variant_config(variant, "full").main_loss_scale_mm == 100.0


@pytest.mark.parametrize("variant", ["official_resnet50", "full_jssr"])
def test_main_terms_are_divided_and_surf_is_not(variant: str) -> None:
    total_1, parts_1 = _loss(variant, 1.0)
    total_100, parts_100 = _loss(variant, None)
    surf = parts_100.get("surf", torch.tensor(0.0))
    torch.testing.assert_close(parts_100["main"], parts_1["main"] / 100.0)
    torch.testing.assert_close(total_100, parts_100["main"] + surf)
    torch.testing.assert_close(total_1 - surf, 100.0 * (total_100 - surf))
    # the raw parts stay in mm; at initialisation the main loss is of order 1, as L_surf's ADE/100 is
    assert float(parts_100["field_mm"]) > 10.0
    assert 0.1 < float(parts_100["main"]) < 100.0


def test_a_non_positive_scale_is_refused() -> None:
    cfg = load_variant_config("dino_direct", "smoke")
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="main_loss_scale_mm"):
            replace(cfg, main_loss_scale_mm=bad)
