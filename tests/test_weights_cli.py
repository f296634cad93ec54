"""Backbone weights reach every training command (`--backbone-weights PATH`, or the config
key itself: `--set model.weights=PATH`), a
full-scale config is refused without them, and variant names come from the registry."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import torch
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.models.encoders.backbones import encoder_of
from show3d_kit.models.registry import VARIANTS, load_variant_config
from tests.test_dataset import make_split

REPO = Path(__file__).resolve().parents[1]
SMOKE_TRAIN = str(REPO / "pipelines/train/smoke.toml")
STEP = ["--set", "max_steps=1", "--set", "global_batch=2", "--set", "micro_batch=2"]


def kit(*args: str):
    return CliRunner().invoke(cli, list(args))


def one_line_error(res, *needles: str) -> None:
    assert res.exit_code == 2, res.output
    assert res.output.count("\n") == 1 and "Traceback" not in res.output, res.output
    for needle in needles:
        assert needle in res.output, (needle, res.output)


def test_unknown_variant_lists_the_five_from_the_registry() -> None:
    for args in (
        ["train", "--variant", "nonsense", "--config", "c", "--train", "t", "--store", "s"],
        ["train-all", "--variant", "nonsense", "--train", "t", "--eval", "e", "--store", "s"],
    ):
        one_line_error(kit(*args, "--out", "o"), "unknown variant 'nonsense'", ", ".join(VARIANTS))
    res = kit("train", "--help")
    assert "[" + "|".join(VARIANTS) + "]" in res.output


def test_full_scale_without_weights_is_refused_before_any_data(tmp_path: Path) -> None:
    absent = ["--train", str(tmp_path / "no.parquet"), "--store", str(tmp_path / "no_store")]
    full = str(REPO / "pipelines/variants/dino_direct.full.toml")
    res = kit(
        "train", "--variant", "dino_direct", "--config", SMOKE_TRAIN, "--model-config", full,
        *absent, "--out", str(tmp_path / "run"),
    )  # fmt: skip
    one_line_error(res, "dino_direct.full.toml", "names no backbone weights", "--allow-random-init")
    dino = tmp_path / "dino.safetensors"
    dino.write_bytes(b"")
    res = kit(
        "train-all", "--scale", "full", "--eval", str(tmp_path / "e.parquet"), *absent,
        "--out", str(tmp_path / "res"), "--backbone-weights", str(dino),
    )  # fmt: skip
    one_line_error(res, "official_resnet50.full.toml", "names no backbone weights")
    res = kit(
        "train-all", "--scale", "full", "--eval", str(tmp_path / "e.parquet"), *absent,
        "--out", str(tmp_path / "res"), "--set", f"model.weights={tmp_path / 'absent.pth'}",
        "--resnet-weights", str(dino),
    )  # fmt: skip
    one_line_error(res, "absent.pth", "not found")
    assert not (tmp_path / "res").exists() and not (tmp_path / "run").exists()


def test_weights_reach_train_and_finetune(tmp_path: Path) -> None:
    from safetensors.torch import save_file

    manifest, store, df = make_split(tmp_path)
    data = ["--train", str(manifest), "--store", str(store), "--workers", "0"]
    cfg = load_variant_config("dino_direct", "smoke")
    good, narrow = tmp_path / "good.safetensors", tmp_path / "narrow.safetensors"
    save_file(dict(encoder_of(cfg).net.state_dict()), str(good))
    save_file(dict(encoder_of(replace(cfg, backbone_embed_dim=32)).net.state_dict()), str(narrow))
    base = ["train", "--variant", "dino_direct", "--config", SMOKE_TRAIN, *data, *STEP]
    res = kit(*base, "--out", str(tmp_path / "bad"), "--set", f"model.weights={narrow}")
    one_line_error(
        res, "narrow.safetensors", "refused", "shape mismatch", "--allow-partial-weights"
    )
    res = kit(*base, "--out", str(tmp_path / "run"), "--backbone-weights", str(good))
    assert res.exit_code == 0, res.output
    payload = torch.load(tmp_path / "run" / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert payload["model_config"]["weights"] == str(good)
    good.rename(tmp_path / "moved.safetensors")  # predict reads the encoder from the checkpoint
    res = kit(
        "predict", "--checkpoint", str(tmp_path / "run" / "checkpoint.pt"), "--manifest",
        str(manifest), "--store", str(store), "--out", str(tmp_path / "p.npz"),
        "--allow-incomplete",  # max_steps=1 stops the run early
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    (tmp_path / "moved.safetensors").rename(good)
    alias = str(df["object_alias"].iloc[0])
    finetune = [
        "finetune", "--base", str(tmp_path / "run" / "checkpoint.pt"), "--object", alias,
        "--config", SMOKE_TRAIN, *data, *STEP,
    ]  # fmt: skip
    res = kit(*finetune, "--out", str(tmp_path / "ft_bad"), "--set", f"model.weights={narrow}")
    one_line_error(res, "narrow.safetensors", "refused")
    res = kit(*finetune, "--out", str(tmp_path / "ft"))
    assert res.exit_code == 0, res.output
