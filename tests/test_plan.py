"""`show3d-kit plan`: parameters, FLOPs, estimated memory, store size and H100 hours per variant.

The full architectures (ViT-B/16 at 512x512) are only built on the meta device or with
fake tensors here (no memory); everything that computes runs on shrunk encoders (width
and depth) at the full input size and window."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from show3d_kit.config import to_dict
from show3d_kit.constants import ABLATION_VARIANTS, PAPER_TRAIN_TARGETS
from show3d_kit.fullscale.rehearse import (
    SHRINK,  # width and depth only: input, window, settings at full scale
)
from show3d_kit.planning.memory import measure_in_subprocess
from show3d_kit.planning.plan import (
    TRAIN_CONFIGS,
    PlanRequest,
    Throughput,
    make_plan,
    parameter_counts,
    plan_table,
    resolve_model_config,
)
from show3d_kit.planning.step_cost import estimate_step, meta_model
from show3d_kit.planning.store_size import frames_per_view
from show3d_kit.training.config import load_train_config

REPO = Path(__file__).resolve().parents[1]
VIT_ROWS = tuple(v for v in ABLATION_VARIANTS if v != "official_resnet50")


@pytest.fixture(scope="module")
def shrunk_plan() -> dict:
    vit = make_plan(
        PlanRequest(scale="full", variants=VIT_ROWS, model_overrides=SHRINK, progress=False)
    )
    resnet = make_plan(
        PlanRequest(
            scale="full",
            variants=("official_resnet50",),
            model_overrides={"input_size_px": [64, 64], "official_mlp": [16]},
            progress=False,
        )
    )
    vit["variants"].update(resnet["variants"])
    return vit


def test_full_architectures_on_the_meta_device() -> None:
    for variant in ABLATION_VARIANTS:
        n = parameter_counts(variant, resolve_model_config(variant, "full"))
        assert n["total"] == n["backbone"] + n["head"] and n["head"] > 0
        if variant == "official_resnet50":
            assert 23e6 < n["backbone"] < 24e6  # ResNet-50 without its classifier: 23.5 M
        else:
            assert 80e6 < n["backbone"] < 90e6  # ViT-B/16: 86 M
            assert n["total"] > 80e6


def test_every_number_positive_and_consistent(shrunk_plan: dict) -> None:
    rows = shrunk_plan["variants"]
    assert set(rows) == set(ABLATION_VARIANTS)
    throughput = Throughput()
    for variant, row in rows.items():
        for key in ("params", "flops_per_sample", "peak_memory_bytes", "h100_hours"):
            assert row[key] > 0, (variant, key)
        assert row["params"] == row["params_encoder"] + row["params_head"]
        # backward: about twice the forward (inputs' and weights' gradients)
        assert 1.0 < row["flops_backward_per_sample"] / row["flops_forward_per_sample"] < 3.0
        seconds = row["flops_per_sample"] * row["samples_trained"] / throughput.flops_per_s
        assert row["h100_hours"] == pytest.approx(seconds / 3600)
        assert row["samples_trained"] == (PAPER_TRAIN_TARGETS // 16) * 16 * 8
        assert row["h100_samples_per_s"] == pytest.approx(
            throughput.flops_per_s / row["flops_per_sample"]
        )
        assert row["memory_device"] == "estimate" and row["memory_micro_batch"] == 8
        # AdamW's two float32 moments (and a step counter per parameter tensor)
        assert 8 * row["params"] <= row["optimizer_bytes"] < 8 * row["params"] + 4096
        held = row["model_bytes"] + row["optimizer_bytes"] + row["batch_bytes"]
        assert row["peak_memory_bytes"] > held + 4 * row["params"]  # + gradients, activations
    # the window-7 rows pass 14 images through the encoder, DINO-Direct 2: the encoder
    # dominates even a shrunk model at 512x512, so the FLOPs follow the window (the
    # temporal aggregation adds a little)
    ratio = rows["temporal7"]["flops_per_sample"] / rows["dino_direct"]["flops_per_sample"]
    assert 5.0 < ratio < 10.0
    assert rows["temporal7"]["peak_memory_bytes"] > rows["dino_direct"]["peak_memory_bytes"]
    table = plan_table(shrunk_plan)
    assert len([line for line in table if line.startswith("| ")]) == 1 + 5
    assert "40% model-FLOPs utilisation of 989 TFLOP/s" in "\n".join(table)


def test_attention_is_counted() -> None:
    """CPU flash attention is not in torch's FLOP registry; the plan adds its formula."""
    config = resolve_model_config("dino_direct", "full", SHRINK)
    model = meta_model("dino_direct", config)
    tokens = 1024 + model.backbone.num_prefix_tokens
    flops = estimate_step(model, 1, bf16=False, optimizer=False).flops_per_sample(1)
    # one block at 512x512: 1024 patches + prefix tokens, width 64; QK^T and AV in the
    # forward are 2 x 2 L^2 d per image, two images
    attention_forward = 2 * 2 * 2 * tokens**2 * 64
    linear_forward = 2 * 2 * tokens * 12 * 64**2  # qkv, proj and the 4x MLP
    assert flops["forward"] > attention_forward + linear_forward
    assert flops["total"] == flops["forward"] + flops["backward"]


def test_flops_per_sample_do_not_depend_on_the_micro_batch() -> None:
    config = resolve_model_config("temporal7", "full", SHRINK)
    one = estimate_step(meta_model("temporal7", config), 1, bf16=True, optimizer=False)
    three = estimate_step(meta_model("temporal7", config), 3, bf16=True, optimizer=False)
    assert three.flops_per_sample(3) == one.flops_per_sample(1)
    # the activations grow with the micro-batch; the weights do not
    assert three.model_bytes == one.model_bytes
    assert three.above_model_and_batch_bytes > 2 * one.above_model_and_batch_bytes


def test_bf16_estimate_is_below_float32() -> None:
    config = resolve_model_config("dino_direct", "full", SHRINK)
    f32 = estimate_step(meta_model("dino_direct", config), 2, bf16=False)
    bf16 = estimate_step(meta_model("dino_direct", config), 2, bf16=True)
    assert bf16.peak_bytes < f32.peak_bytes
    assert bf16.optimizer_bytes == f32.optimizer_bytes  # float32 states either way


@pytest.mark.parametrize("variant", ["temporal7", "dino_direct"])
def test_estimate_within_15_percent_of_a_measured_step(variant: str) -> None:
    """The fake-tensor estimate against a real float32 forward + backward on this CPU
    (peak resident set in a fresh process): the bytes above the weights and the batch,
    less one float32 copy of the weights (the gradients), at micro-batch 1."""
    config = resolve_model_config(variant, "full", SHRINK)
    train = load_train_config(TRAIN_CONFIGS["full"], {"micro_batch": 1})
    est = estimate_step(meta_model(variant, config), 1, bf16=False, optimizer=False)
    estimated = est.above_model_and_batch_bytes - est.model_bytes
    measured = measure_in_subprocess(variant, to_dict(config), to_dict(train), "cpu")
    activations = measured["activation_bytes_per_sample"]
    assert activations > 10 * 2**20  # large enough against the measurement's noise
    assert abs(estimated - activations) <= 0.15 * activations, (estimated, activations)


def test_store_projection_counts_window_unions() -> None:
    # rows at frames 30 and 36 of one recording, 0 of another: windows at stride 6,
    # clamped at frame 0
    df = pd.DataFrame(
        {"subject_id": ["a", "a", "b"], "scene_id": ["s", "s", "t"], "frame_index": [30, 36, 0]}
    )
    # 12..48 and 18..54 -> 12, 18, ..., 54 (8); 0 clamped: {0, 6, 12, 18} (4)
    assert frames_per_view(df) == 8 + 4


def test_cli_writes_json_and_refuses_bad_input(tmp_path: Path) -> None:
    out = tmp_path / "plan.json"
    cmd = [sys.executable, "-m", "show3d_kit.cli.main", "plan", "--scale", "full"]
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}
    sets = [f"--set=model.{k}={v}" for k, v in SHRINK.items()]
    done = subprocess.run(
        [
            *cmd,
            "--variant",
            "dino_direct",
            "--mfu",
            "0.5",
            *sets,
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    plan = json.loads(out.read_text())
    row = plan["variants"]["dino_direct"]
    assert row["params"] > 0 and row["flops_per_sample"] > 0 and row["h100_hours"] > 0
    assert plan["assumptions"]["mfu"] == 0.5 and "50% model-FLOPs" in done.stdout
    assert row["peak_memory_bytes"] > 0 and row["memory_device"] == "estimate"
    assert "plan: 100%" in done.stderr  # progress per variant
    bad = subprocess.run(
        [*cmd, "--variant", "nope"], capture_output=True, text=True, env=env, check=False
    )
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "unknown variant" in bad.stderr
    bad = subprocess.run(
        [*cmd, "--mfu", "1.5", "--no-memory"], capture_output=True, text=True, env=env, check=False
    )
    assert bad.returncode == 2 and "--mfu" in bad.stderr
    bad = subprocess.run(
        [*cmd, "--measure-memory", "--no-memory"],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert bad.returncode == 2 and "exclude each other" in bad.stderr


def test_measured_and_no_memory_modes() -> None:
    """--measure-memory: a real step in a fresh process (here on the CPU); --no-memory:
    no memory keys; the FLOPs are the same either way."""
    base = PlanRequest(
        scale="full", variants=("dino_direct",), model_overrides=SHRINK, progress=False
    )
    measured = make_plan(replace(base, memory="measure", device="cpu"))["variants"]["dino_direct"]
    none = make_plan(replace(base, memory="none"))["variants"]["dino_direct"]
    assert measured["memory_device"] == "cpu" and measured["peak_memory_bytes"] > 0
    assert "peak_memory_bytes" not in none
    assert measured["flops_per_sample"] == none["flops_per_sample"] > 0
    with pytest.raises(ValueError, match="memory"):
        replace(base, memory="guess")


def test_the_store_projection_follows_the_scales_store_settings(tmp_path: Path) -> None:
    """``plan --manifest`` projects the store ``make ... SCALE=...`` extracts
    (``pipelines/store.toml``), or the size given; one clear line where that store cannot be
    made from the manifest's videos (never upsampled)."""
    from click.testing import CliRunner

    from show3d_kit.cli.main import cli
    from tests.test_dataset import make_split

    manifest, _, _ = make_split(tmp_path)  # 64x80 videos
    base = ["plan", "--variant", "dino_direct", "--no-memory", "--manifest", str(manifest)]

    def store(*extra: str) -> dict:
        out = tmp_path / "plan.json"
        res = CliRunner().invoke(cli, [*base, *extra, "--json", str(out)])
        assert res.exit_code == 0, res.output
        return json.loads(out.read_text())["store"]

    smoke = store("--scale", "smoke")  # 256 px longest side: the 64x80 frames as they are
    assert smoke["frame_size_px"] == [64, 80] and smoke["bytes_per_frame"] == 64 * 80
    assert store("--scale", "full", "--size", "16x16")["frame_size_px"] == [16, 16]
    assert store("--scale", "full", "--max-side", "20")["frame_size_px"] == [16, 20]
    res = CliRunner().invoke(cli, [*base, "--scale", "full"])  # 512x512 from 64x80: refused
    assert res.exit_code == 2 and "512x512 is larger than the videos' 64x80" in res.output
    res = CliRunner().invoke(cli, [*base, "--size", "16x16", "--max-side", "20"])
    assert res.exit_code == 2 and "give --size or --max-side, not both" in res.output
