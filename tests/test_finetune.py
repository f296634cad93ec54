"""Object-specific fine-tuning: the expert starts from the base weights, sees only its
object's rows, and `predict --experts` routes each object's samples to it."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_dataset import make_split  # noqa: E402

from show3d_kit.data.schema import read_manifest  # noqa: E402
from show3d_kit.errors import KitError  # noqa: E402
from show3d_kit.training.checkpoint import load_checkpoint  # noqa: E402
from show3d_kit.training.finetune import finetune, finetune_all, object_targets  # noqa: E402
from show3d_kit.training.loop import train  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TINY = {
    "epochs": 1,
    "global_batch": 2,
    "micro_batch": 2,
    "max_steps": 2,
    "workers": 0,
    "progress": False,
    "checkpoint_every_steps": 100,
}


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ft")
    manifest, store, df = make_split(tmp)
    ckpt = train(
        "dino_direct",
        REPO / "pipelines/train/smoke.toml",
        manifest,
        store,
        tmp / "base",
        overrides=dict(TINY),
    )
    return manifest, store, df, ckpt, tmp


def test_expert_starts_from_the_base_and_sees_only_its_object(base):
    manifest, store, df, ckpt, tmp = base
    counts = object_targets(manifest)
    alias = max(counts, key=counts.get)
    out = tmp / "expert_lr0"
    path = finetune(
        ckpt, alias, manifest, store, out, overrides=dict(TINY, lr_backbone=0.0, lr_head=0.0)
    )
    seen = read_manifest(out / "train_object.parquet", "train")
    assert set(seen["object_alias"]) == {alias}
    assert len(seen) == int((df["object_alias"] == alias).sum())
    base_state, expert = load_checkpoint(ckpt)["model"], load_checkpoint(path)
    assert expert["variant"] == "dino_direct"
    for k, v in base_state.items():  # learning rate 0: the expert is exactly the base
        assert torch.equal(v, expert["model"][k]), k
    # with a learning rate the expert moves away from the base
    moved = finetune(ckpt, alias, manifest, store, tmp / "expert", overrides=dict(TINY))
    assert any(
        not torch.equal(v, load_checkpoint(moved)["model"][k]) for k, v in base_state.items()
    )
    # a complete expert is kept as it is
    before = (tmp / "expert" / "checkpoint.pt").stat().st_mtime_ns
    finetune(ckpt, alias, manifest, store, tmp / "expert", overrides=dict(TINY))
    assert (tmp / "expert" / "checkpoint.pt").stat().st_mtime_ns == before


def test_finetune_all_respects_min_targets_and_predict_routes(base):
    from show3d_kit.submission.predfile import read_predictions
    from show3d_kit.training.predict import predict

    manifest, store, df, ckpt, tmp = base
    counts = object_targets(manifest)
    threshold = sorted(counts.values())[-1]
    experts = finetune_all(
        ckpt, manifest, store, tmp / "experts", min_targets=threshold, overrides=dict(TINY)
    )
    assert set(experts) == {a for a, n in counts.items() if n >= threshold}
    plain = read_predictions(predict(ckpt, manifest, store, tmp / "plain.npz"))
    routed = read_predictions(
        predict(ckpt, manifest, store, tmp / "routed.npz", experts=tmp / "experts")
    )
    assert list(plain.sample_ids) == list(routed.sample_ids)
    alias_of = dict(zip(df["sample_id"], df["object_alias"]))
    is_expert = np.array([alias_of[s] in experts for s in plain.sample_ids])
    same = np.all(plain.left_to_object_mm == routed.left_to_object_mm, axis=(1, 2))
    assert same[~is_expert].all() and not same[is_expert].all()


def test_unknown_object_is_one_clear_error(base):
    manifest, store, _, ckpt, tmp = base
    with pytest.raises(KitError, match="no training rows of object 'nosuchthing'"):
        finetune(ckpt, "nosuchthing", manifest, store, tmp / "x", overrides=dict(TINY))
