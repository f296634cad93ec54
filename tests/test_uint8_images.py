"""Images travel as uint8 and become float on the device, at the model's entry."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from show3d_kit.models.batch import images_to_float, synthetic_batch
from show3d_kit.models.registry import build_model, load_variant_config


def test_images_to_float_matches_the_old_dataset_arithmetic() -> None:
    u8 = np.random.default_rng(0).integers(0, 256, size=(2, 7, 2, 8, 6), dtype=np.uint8)
    old = u8.astype(np.float32)
    old *= 1.0 / 255.0  # what FieldDataset.images did before
    new = images_to_float(torch.from_numpy(u8))
    assert new.dtype == torch.float32 and torch.equal(new, torch.from_numpy(old))
    assert float(new.max()) <= 1.0
    torch.testing.assert_close(images_to_float(new), new, rtol=0, atol=0)  # float kept


@pytest.mark.parametrize("variant", ["official_resnet50", "dino_direct", "full_jssr"])
def test_model_output_on_uint8_equals_float(variant: str) -> None:
    torch.manual_seed(0)
    model = build_model(variant, load_variant_config(variant, "smoke")).eval()
    batch = synthetic_batch(2, model.window, model.input_size_px, seed=3)
    u8 = (batch["images"] * 255).round().to(torch.uint8)
    old = u8.numpy().astype(np.float32)
    old *= 1.0 / 255.0
    with torch.no_grad():
        out_u8 = model({**batch, "images": u8})
        out_f = model({**batch, "images": torch.from_numpy(old)})
    assert torch.equal(out_u8["field_cam0_mm"], out_f["field_cam0_mm"])
