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
from show3d_kit.experiments import finetune as ft  # noqa: E402
from show3d_kit.experiments.finetune import object_targets  # noqa: E402
from show3d_kit.inference.predict import predict as predict_request  # noqa: E402
from show3d_kit.training.checkpoint import load_checkpoint  # noqa: E402
from show3d_kit.training.loop import train as train_request  # noqa: E402
from show3d_kit.training.requests import (  # noqa: E402
    FinetuneRequest,
    PredictRequest,
    TrainRequest,
)

REPO = Path(__file__).resolve().parents[1]


def train(*args, **kw) -> Path:
    return train_request(TrainRequest(*args, **kw))


def predict(*args, **kw) -> Path:
    return predict_request(PredictRequest(*args, **kw))


def finetune(base, alias, manifest, store, out, **kw) -> Path:
    """One expert: ``base`` continued on ``alias``'s rows into ``out``."""
    return ft.finetune(FinetuneRequest(base, manifest, store, out, object_alias=alias, **kw))


def finetune_all(base, manifest, store, out, *, min_targets: int, **kw) -> dict[str, Path]:
    return ft.finetune_all(FinetuneRequest(base, manifest, store, out, **kw), min_targets)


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

    manifest, store, df, ckpt, tmp = base
    counts = object_targets(manifest)
    threshold = sorted(counts.values())[-1]
    experts = finetune_all(
        ckpt, manifest, store, tmp / "experts", min_targets=threshold, overrides=dict(TINY)
    )
    assert set(experts) == {a for a, n in counts.items() if n >= threshold}
    # the base and the experts stop at max_steps: unfinished runs, refused unless allowed
    with pytest.raises(KitError, match="unfinished run .*--allow-incomplete"):
        predict(ckpt, manifest, store, tmp / "plain.npz")
    plain = read_predictions(
        predict(ckpt, manifest, store, tmp / "plain.npz", allow_incomplete=True)
    )
    routed = read_predictions(
        predict(
            ckpt,
            manifest,
            store,
            tmp / "routed.npz",
            experts=tmp / "experts",
            allow_incomplete=True,
        )
    )
    used = routed.metadata["checkpoints"]
    assert set(used) == {str(ckpt)} | {str(p) for p in experts.values()}
    assert all(len(u["sha256"]) == 64 for u in used.values())
    base_sha = routed.metadata["checkpoint_sha256"]
    assert all(used[str(p)]["base_checkpoint_sha256"] == base_sha for p in experts.values())
    assert list(plain.sample_ids) == list(routed.sample_ids)
    alias_of = dict(zip(df["sample_id"], df["object_alias"]))
    is_expert = np.array([alias_of[s] in experts for s in plain.sample_ids])
    same = np.all(plain.left_to_object_mm == routed.left_to_object_mm, axis=(1, 2))
    assert same[~is_expert].all() and not same[is_expert].all()


def test_unknown_object_is_one_clear_error(base):
    manifest, store, _, ckpt, tmp = base
    with pytest.raises(KitError, match="no training rows of object 'nosuchthing'"):
        finetune(ckpt, "nosuchthing", manifest, store, tmp / "x", overrides=dict(TINY))


def test_stale_experts_are_refused_or_redone(base):
    """An expert is reused only for its own base; predict refuses an expert of another base."""

    manifest, store, df, ckpt, tmp = base
    alias = max(object_targets(manifest), key=object_targets(manifest).get)
    out = tmp / "expert_stale"
    first = finetune(ckpt, alias, manifest, store, out, overrides=dict(TINY))
    other = train(
        "dino_direct",
        REPO / "pipelines/train/smoke.toml",
        manifest,
        store,
        tmp / "other_base",
        overrides=dict(TINY, seed=7),
    )
    # the same folder, another base: refused with the difference in one line, redone with force
    with pytest.raises(KitError, match="base_checkpoint_sha256: .* pass --force") as err:
        finetune(other, alias, manifest, store, out, overrides=dict(TINY))
    assert "\n" not in str(err.value)
    # other settings: refused too
    with pytest.raises(KitError, match="train_config.lr_head"):
        finetune(ckpt, alias, manifest, store, out, overrides=dict(TINY, lr_head=1e-5))
    experts = tmp / "experts_of_first"
    experts.mkdir()
    (experts / f"{alias}.pt").write_bytes(first.read_bytes())
    with pytest.raises(KitError, match="fine-tuned from another checkpoint"):
        predict(other, manifest, store, tmp / "bad.npz", experts=experts, allow_incomplete=True)
    redone = finetune(other, alias, manifest, store, out, overrides=dict(TINY), force=True)
    payload = load_checkpoint(redone)
    from show3d_kit.provenance import file_sha256

    assert payload["provenance"]["base_checkpoint_sha256"] == file_sha256(other)
    assert len((out / "log.jsonl").read_text().splitlines()) == 2


def test_scale_picks_the_finetune_settings() -> None:
    from show3d_kit.experiments.finetune import finetune_config
    from show3d_kit.training.config import load_train_config

    assert finetune_config("smoke").name == "finetune_smoke.toml"
    assert finetune_config("full").name == "finetune_full.toml"
    full = load_train_config(finetune_config("full"))
    assert full.lr_backbone == 5e-6 and full.device == "cuda"
    with pytest.raises(KitError, match="unknown scale"):
        finetune_config("huge")
