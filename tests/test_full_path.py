"""The full-scale path in CI: `make rehearse-full`'s chain with the encoders shrunk.

Everything but the encoders' and heads' width and depth is at full scale: the full
configs (pipelines/variants/<V>.full.toml, pipelines/train/full_1gpu.toml,
finetune_full.toml), 512x512 inputs, window 7, the full-scale store settings, weights
files passed with ``--set model.weights``; micro-batch 1 and 2 optimizer steps on a
tiny mirror (two 8-frame training recordings at 512x640, one test recording; stored
squeezed to the 512x512 input, as 1024x1280 frames are). The rehearsal
itself (real ViT-B/16 and ResNet-50) is ``make rehearse-full``, outside the tests."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from show3d_kit.constants import ABLATION_VARIANTS, TEMPORAL_WINDOW
from show3d_kit.data.frame_store import FRAMES_FILE, FrameStore
from show3d_kit.data.store_settings import load_store_settings
from show3d_kit.fullscale.rehearse import SHRINK, rehearse, stages
from show3d_kit.planning.store_size import store_projection

#: 512x640: the smallest portrait frames of the official aspect that cover the full-scale
#: store's 512x512 (never upsampled); 8 frames a recording, sparse splats: quick to render.
pytestmark = pytest.mark.slow  # 21 processes; about 20 min on this shared machine today

TINY_MIRROR = """
width_px = 512
height_px = 640
samples_per_px = 0.25
frames_per_recording = 8
test_stride = 4
train_subjects = 1
train_recordings = 2
test_recordings = 1
objects = ["mug"]
synthesized_runs = 0.0
object_missing_runs = 0.0
object_low_confidence_runs = 0.0
hand_missing_runs = 0.0
hand_null_runs = 0.0
hand_low_confidence_runs = 0.0
inconsistency_rate = 0.0
inconsistencies_min_per_kind = 0
"""


@pytest.fixture(scope="module")
def rehearsal(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("full_path")
    config = tmp / "synth_tiny.toml"
    config.write_text(TINY_MIRROR)
    run = tmp / "run"
    status = rehearse(run, global_batch=1, shrink=True, resume=False, synth_config=config)
    assert status == 0, (run / "rehearse.md").read_text()
    return run


def test_every_stage_passes_and_the_submission_validates(rehearsal: Path) -> None:
    record = json.loads((rehearsal / "rehearse.json").read_text())
    names = [s["name"] for s in record["stages"]]
    assert names == [n for n, _ in stages(rehearsal, global_batch=1, shrink=True)]
    assert all(s["returncode"] == 0 and s["max_rss_bytes"] > 0 for s in record["stages"])
    with zipfile.ZipFile(rehearsal / "submission.zip") as z:
        assert "predictions.jsonl" in z.namelist()
    validate = (rehearsal / "logs" / "validate.log").read_text()
    assert "error" not in validate.lower()


def test_runs_used_the_full_configs_changed_only_as_stated(rehearsal: Path) -> None:
    for variant in ABLATION_VARIANTS:
        info = json.loads((rehearsal / "runs" / variant / "run.json").read_text())
        assert info["status"] == "stopped" and info["steps_done"] == 2
        assert info["train_config_path"].endswith("pipelines/train/full_1gpu.toml")
        assert info["model_config_path"].endswith(f"pipelines/variants/{variant}.full.toml")
        train, model = info["train_config"], info["model_config"]
        assert (train["epochs"], train["lr_backbone"], train["lr_head"]) == (8, 1e-5, 1e-4)
        assert (train["micro_batch"], train["max_steps"], train["device"]) == (1, 2, "cpu")
        assert Path(model["weights"]).is_file()
        if variant == "official_resnet50":
            assert model["input_size_px"] == [224, 224] and model["backbone"] == "resnet50"
            continue
        assert model["input_size_px"] == [512, 512]
        assert model["backbone"] == "vit_base_patch16_dinov3"
        assert {k: model[k] for k in SHRINK} == SHRINK
    expert = json.loads((rehearsal / "experts" / "full_jssr" / "mug" / "run.json").read_text())
    assert expert["train_config_path"].endswith("pipelines/train/finetune_full.toml")
    assert expert["steps_done"] == 1 and expert["train_config"]["lr_backbone"] == 5e-6


def test_store_at_full_scale_settings_and_plan_projection(rehearsal: Path) -> None:
    store = rehearsal / "store"
    meta = json.loads((store / "store.json").read_text())
    settings = load_store_settings("full")
    assert settings.size_px == (512, 512)  # the models' input: the loader resizes nothing
    assert (meta["width_px"], meta["height_px"]) == (512, 512)  # 512x640 squeezed
    assert (meta["source_width_px"], meta["source_height_px"]) == (512, 640)
    train_scenes = _train_scenes(rehearsal)
    train_frames = 0
    assert meta["format"] == "jpeg"  # the full-scale store: compact (the Makefile's SCALE=full)
    frame_store = FrameStore(store)
    for frames in store.glob(f"*/*/{FRAMES_FILE}"):
        subject, scene = frames.parent.parent.name, frames.parent.name
        stored = json.loads(frames.read_text())
        image = frame_store.get(subject, scene, "headset1", stored[-1])
        assert image.dtype == np.uint8 and image.shape == (512, 512)
        if scene in train_scenes:
            train_frames += len(stored)
    projection = store_projection(rehearsal / "raw.parquet", None, settings.size_px)
    # the projection leaves out the clamp at the recording's end: at most 3 frames high each
    high = (TEMPORAL_WINDOW // 2) * projection["recordings"]
    assert train_frames <= projection["frames_per_view"] <= train_frames + high
    assert projection["size_bytes"] == projection["frames_per_view"] * 2 * 512 * 512


def _train_scenes(run: Path) -> set[str]:
    from show3d_kit.data.schema import read_manifest

    return set(read_manifest(run / "raw.parquet", ("raw",))["scene_id"].astype(str))
