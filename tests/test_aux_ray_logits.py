"""The D4RT hook's side file (show3d_kit/models/jssr/aux_logits.py): per-sample logits of the 32
ray depths, attached by the datasets by sample id, read by the model's epipolar stage."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from show3d_kit.config import load_config
from show3d_kit.constants import EPIPOLAR_CANDIDATES_K, NUM_JOINTS
from show3d_kit.errors import KitError
from show3d_kit.models.model_config import ModelConfig
from show3d_kit.models.registry import build_model
from show3d_kit.training.dataset import make_loader
from show3d_kit.training.feature_dataset import dataset_for
from tests.test_dataset import make_split
from tests.test_feature_cache import VIT


def _model(tmp: Path, aux: Path | None) -> torch.nn.Module:
    path = tmp / "jssr.toml"
    extra = "use_aux_candidate_logits = true\n"
    if aux is not None:
        extra += f'aux_ray_logits = "{aux}"\n'
    path.write_text('variant = "full_jssr"\n' + VIT + extra)
    torch.manual_seed(0)
    return build_model("full_jssr", load_config(ModelConfig, path)).eval()


def test_the_datasets_attach_each_samples_logits_by_id(tmp_path: Path) -> None:
    manifest, store, df = make_split(tmp_path)
    ids = np.asarray(df["sample_id"], dtype=str)[::-1].copy()  # another order than the manifest
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(len(ids), 2, NUM_JOINTS, EPIPOLAR_CANDIDATES_K)).astype(np.float32)
    side = tmp_path / "aux.npz"
    np.savez(side, sample_ids=ids, logits=logits)
    model = _model(tmp_path, side)
    ds = dataset_for(model, df, store, targets_only=True)
    row_of = {sid: i for i, sid in enumerate(ids)}
    for i in (0, len(ds) - 1):
        assert torch.equal(
            ds[i]["candidate_logits_aux"], torch.from_numpy(logits[row_of[ds.sample_ids[i]]])
        )
    batch = next(iter(make_loader(ds, batch_size=2, workers=0, seed=0, pin_memory=False)))
    with torch.no_grad():
        a = model(batch)["ray_prob"]
        batch["candidate_logits_aux"] = batch["candidate_logits_aux"] * 0.0
        b = model(batch)["ray_prob"]
    assert not torch.allclose(a, b)  # the logits reorder the ray depths
    # a file missing a sample, and one of the wrong shape, are refused in one line
    np.savez(side, sample_ids=ids[1:], logits=logits[1:])
    with pytest.raises(KitError, match="no auxiliary ray logits for 1 samples"):
        dataset_for(model, df, store, targets_only=True)
    np.savez(side, sample_ids=ids, logits=logits[..., :16])
    with pytest.raises(KitError, match="must be"):
        dataset_for(model, df, store, targets_only=True)


def test_the_side_file_needs_the_flag(tmp_path: Path) -> None:
    path = tmp_path / "m.toml"
    path.write_text('variant = "full_jssr"\n' + VIT + 'aux_ray_logits = "x.npz"\n')
    with pytest.raises(KitError, match="needs use_aux_candidate_logits"):
        load_config(ModelConfig, path)
