"""The D4RT hook as a depth prior (show3d_kit/data/depth_prior.py, show3d_kit/models/jssr/
aux_logits.py): a prior made only from the data moves the ray stage to the true depth, flips
with the sample, travels through both datasets and training, and is refused in one line
when it cannot serve the rows."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.config import load_config
from show3d_kit.constants import NUM_JOINTS
from show3d_kit.data.depth_prior import (
    PRIOR_INDEX,
    DepthPrior,
    index_doc,
    resized_intrinsics,
    write_sample,
)
from show3d_kit.data.label_rule import fields_brute_force
from show3d_kit.data.schema import write_manifest
from show3d_kit.data.synth import load_synth_config
from show3d_kit.data.synth.headset import intrinsics
from show3d_kit.data.synth.mirror import load_meshes, plan_mirror
from show3d_kit.data.synth.prior import noisy_prior, render_depth
from show3d_kit.data.synth.render import TableTexture
from show3d_kit.datasets.feature_dataset import dataset_for
from show3d_kit.datasets.field_dataset import make_loader
from show3d_kit.datasets.flip import flip_batch, flipped_rig
from show3d_kit.errors import KitError
from show3d_kit.geometry.camera import inverse_transform, project, transform_points, world_to_camera
from show3d_kit.models.batch import StereoRig
from show3d_kit.models.jssr.aux_logits import prior_ray_logits, sample_prior
from show3d_kit.models.jssr.epipolar import EpipolarStage, depth_multipliers, ray_candidates
from show3d_kit.models.model_config import ModelConfig
from show3d_kit.models.registry import build_model
from tests.test_dataset import STORE_H, STORE_W, make_rows, make_store
from tests.test_feature_cache import VIT

REPO = Path(__file__).resolve().parents[1]
FRAMES = (30, 90, 150)


@pytest.fixture(scope="module")
def default_frames() -> dict:
    """Three frames of the embedded default mirror's first recording (pipelines/synth.toml,
    seed 0), rendered again with their true depth, their true endpoints (the label rule on
    the true poses) and the rig; no kit model involved."""
    config = load_synth_config()
    meshes = load_meshes(config.objects, None)
    recordings, _ = plan_mirror(config, 0, meshes)
    rec = recordings[0]
    table = TableTexture(np.random.default_rng(np.random.SeedSequence([0, 7])))
    intr = intrinsics(config)
    mesh = meshes[rec.alias]
    out = []
    for f, depth, _ in render_depth(config, rec, list(FRAMES), table, mesh):
        T0, T1 = rec.truth.T_world_from_cam[0, f], rec.truth.T_world_from_cam[1, f]
        joints = rec.truth.joints_mm[:, f]
        field = np.stack(
            [
                fields_brute_force(mesh.vertices_mm, rec.truth.R_obj[f], rec.truth.t_obj_mm[f], j)
                for j in joints
            ]
        )
        T = inverse_transform(T0) @ T1
        T[:3, 3] /= 1000.0
        out.append(
            {
                "frame": f,
                "depth_mm": depth,
                "endpoint_cam0_m": world_to_camera(T0, joints + field) / 1000.0,  # (2, 21, 3)
                "T_cam0_from_cam_m": np.stack([np.eye(4), T]),
            }
        )
    K = np.stack([intr.K, intr.K])
    return {"rec": rec, "size": (intr.width_px, intr.height_px), "K": K, "frames": out}


def _write_prior(root: Path, frames: dict, noise_mm: float, holes: float = 0.0) -> DepthPrior:
    """The frames' true depth + noise, written in the prior format and read back."""
    rec = frames["rec"]
    rng = np.random.default_rng(0)
    for fr in frames["frames"]:
        d, r = np.empty_like(fr["depth_mm"]), np.empty_like(fr["depth_mm"])
        for v in (0, 1):
            d[v], r[v] = noisy_prior(fr["depth_mm"][v], rng, noise_mm, holes, 0.9)
        write_sample(root, rec.subject_id, rec.scene_id, fr["frame"], d, r)
    rows = [(rec.subject_id, rec.scene_id, frames["size"], frames["K"], FRAMES)]
    (root / PRIOR_INDEX).write_text(json.dumps(index_doc(rows, {"tool": "test"})))
    return DepthPrior(root)


def _batch(frames: dict, prior: DepthPrior, fr: dict) -> dict[str, torch.Tensor]:
    rec, (W, H) = frames["rec"], frames["size"]
    maps = prior.maps(rec.subject_id, rec.scene_id, fr["frame"], (W, H))
    return {
        "images": torch.zeros(1, 1, 2, H, W),
        "K_px": torch.tensor(frames["K"], dtype=torch.float32)[None],
        "T_cam0_from_cam_m": torch.tensor(fr["T_cam0_from_cam_m"], dtype=torch.float32)[None],
        "depth_prior_maps": torch.from_numpy(maps)[None],
    }


def test_a_5mm_prior_from_the_true_depth_halves_the_ray_error(default_frames, tmp_path) -> None:
    """f̂ray (the endpoint of the ray softmax) with uninformative features, the ray through
    the true endpoint's pixel and the search centred 20 % off in depth: with a prior made
    from the rendered depth + 5 mm noise its error falls by at least half (measured: by
    2.5x to 7x); with a prior that has no value anywhere it is the same as with none."""
    prior = _write_prior(tmp_path / "p5", default_frames, 5.0)
    (W, H) = default_frames["size"]
    torch.manual_seed(0)
    maps = torch.randn(1, 2, 8, H // 8, W // 8)
    rep = torch.randn(1, 2, NUM_JOINTS, 8)
    zero = torch.zeros(1, 2, NUM_JOINTS, 3)
    torch.manual_seed(1)
    stage = EpipolarStage(8, 16, 0.5, use_aux_logits=True, prior_sigma_mm=10.0)
    with_prior, without = [], []
    for fr in default_frames["frames"]:
        batch = _batch(default_frames, prior, fr)
        rig = StereoRig(batch["K_px"], batch["T_cam0_from_cam_m"], (W, H))
        truth = torch.tensor(fr["endpoint_cam0_m"], dtype=torch.float32)[None]
        uv0, _ = project(batch["K_px"][0, 0], truth)
        empty = batch["depth_prior_maps"].clone()
        empty[:, :, 1] = 0.0  # reliability 0: no value anywhere
        for scale in (0.8, 1.25):
            coarse = truth * torch.tensor([1.0, 1.0, scale])
            errors = []
            for p in (batch["depth_prior_maps"], None, empty):
                with torch.no_grad():
                    _, f_ray, _, _ = stage(rep, coarse, zero, zero, maps, rig, uv0, p)
                errors.append(float((f_ray - 1000.0 * truth).norm(dim=-1).mean()))
            with_prior.append(errors[0])
            without.append(errors[1])
            assert errors[2] == pytest.approx(errors[1], abs=1e-4)
    assert np.mean(with_prior) < 0.5 * np.mean(without)
    assert max(a / b for a, b in zip(with_prior, without)) < 0.5  # on every frame and side


def test_flipped_prior_logits_equal_the_unflipped_ones_mirrored(default_frames, tmp_path) -> None:
    """Paired flipping (datasets/flip.py) of a batch with a prior with holes: the logits of
    the mirrored candidates (``X0' = M T_1^-1 X0``) in the flipped sample equal those of the
    candidates in the sample prepared unflipped; and flipping twice gives the batch back."""
    prior = _write_prior(tmp_path / "p", default_frames, 5.0, holes=0.2)
    mult = depth_multipliers(32, 0.5)
    for fr in default_frames["frames"]:
        batch = _batch(default_frames, prior, fr)
        truth = torch.tensor(fr["endpoint_cam0_m"], dtype=torch.float32)[None]
        uv0, z0 = project(batch["K_px"][0, 0], truth)
        cands = ray_candidates(uv0, 0.9 * z0, batch["K_px"][:, 0], mult)  # (1, 2, 21, 32, 3)
        logits = prior_ray_logits(
            cands, batch["depth_prior_maps"], batch["K_px"], batch["T_cam0_from_cam_m"], 10.0
        )
        _, r_hat, _ = sample_prior(
            batch["depth_prior_maps"],
            cands.reshape(1, -1, 3),
            batch["K_px"],
            batch["T_cam0_from_cam_m"],
        )
        assert (logits != 0).any() and (r_hat == 0).any()  # values and holes both met
        flipped = flip_batch(batch, torch.tensor([True]))
        _, A = flipped_rig(batch["T_cam0_from_cam_m"])
        mirrored = transform_points(A[:, None, None, None], cands)
        logits_flipped = prior_ray_logits(
            mirrored,
            flipped["depth_prior_maps"],
            flipped["K_px"],
            flipped["T_cam0_from_cam_m"],
            10.0,
        )
        torch.testing.assert_close(logits_flipped, logits, atol=2e-3, rtol=1e-4)
        again = flip_batch(flipped, torch.tensor([True]))
        assert torch.equal(again["depth_prior_maps"], batch["depth_prior_maps"])


def _split_with_prior(tmp: Path) -> tuple[Path, Path, object, Path]:
    """A hand-made train manifest (one calibration per recording), its store, and a prior
    for every row made without the kit's model (random depths about the hands', 20 % holes),
    at the store's size with the calibration resized to it."""
    rng = np.random.default_rng(0)
    df = make_rows(rng)
    for _, idx in df.groupby(["subject_id", "scene_id"]).groups.items():
        for cam in ("cam0", "cam1"):
            for k in ("fx_px", "fy_px", "cx_px", "cy_px"):
                df.loc[idx, f"{cam}_{k}"] = df.loc[idx[0], f"{cam}_{k}"]
    manifest = tmp / "train.parquet"
    write_manifest(df, manifest, "train", view_rule="headset0")
    store = make_store(tmp / "store", df, rng)
    prior = tmp / "depth_prior"
    rows = []
    for (subject, scene), group in df.groupby(["subject_id", "scene_id"]):
        first = group.iloc[0]
        K = np.stack(
            [
                resized_intrinsics(
                    np.array(
                        [
                            [first[f"{c}_fx_px"], 0.0, first[f"{c}_cx_px"]],
                            [0.0, first[f"{c}_fy_px"], first[f"{c}_cy_px"]],
                            [0.0, 0.0, 1.0],
                        ]
                    ),
                    (first[f"{c}_width_px"], first[f"{c}_height_px"]),
                    (STORE_W, STORE_H),
                )
                for c in ("cam0", "cam1")
            ]
        )
        frames = [int(f) for f in group["frame_index"]]
        for f in frames:
            depth = rng.normal(400.0, 40.0, size=(2, STORE_H, STORE_W))
            rel = np.where(rng.random((2, STORE_H, STORE_W)) < 0.2, 0.0, 0.8)
            write_sample(prior, subject, scene, f, depth, rel)
        rows.append((subject, scene, (STORE_W, STORE_H), K, frames))
    (prior / PRIOR_INDEX).write_text(json.dumps(index_doc(rows, {"tool": "test"})))
    return manifest, store, df, prior


def _model_config(tmp: Path, prior: Path | None, extra: str = "") -> Path:
    path = tmp / "jssr.toml"
    text = 'variant = "full_jssr"\n' + VIT + "use_aux_candidate_logits = true\n" + extra
    if prior is not None:
        text += f'depth_prior_path = "{prior}"\n'
    path.write_text(text)
    return path


def test_training_with_the_prior_and_flipping_runs(tmp_path: Path) -> None:
    """`show3d-kit train` of full_jssr with the prior and flip_probability 0.5 (the smoke
    protocol): it runs, the prior's scale learns, and both datasets carry the maps."""
    manifest, store, df, prior = _split_with_prior(tmp_path)
    cfg = _model_config(tmp_path, prior)
    args = ["train", "--variant", "full_jssr", "--config", str(REPO / "pipelines/train/smoke.toml")]
    args += ["--model-config", str(cfg), "--train", str(manifest), "--store", str(store)]
    args += ["--out", str(tmp_path / "run"), "--workers", "0"]
    for kv in ("max_steps=3", "global_batch=4", "micro_batch=2", "flip_probability=0.5"):
        args += ["--set", kv]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)["model"]
    assert float(state["epipolar.aux_scale"]) != 1.0  # the prior's term had a gradient
    # the image dataset serves each sample's maps at the model's input size
    torch.manual_seed(0)
    model = build_model("full_jssr", load_config(ModelConfig, cfg)).eval()
    ds = dataset_for(model, df, store, targets_only=True)
    batch = next(iter(make_loader(ds, batch_size=2, workers=0, seed=0, pin_memory=False)))
    assert batch["depth_prior_maps"].shape == (2, 2, 2, STORE_H, STORE_W)
    sample = ds[1]
    subject, scene = ds.recordings[1]
    direct = DepthPrior(prior).maps(subject, scene, int(ds.frame_index[1]), (STORE_W, STORE_H))
    assert torch.equal(sample["depth_prior_maps"], torch.from_numpy(direct))
    assert torch.equal(batch["depth_prior_maps"][1], sample["depth_prior_maps"])
    with torch.no_grad():
        a = model(batch)["ray_prob"]
        batch["depth_prior_maps"][:, :, 1] = 0.0
        b = model(batch)["ray_prob"]
    assert not torch.allclose(a, b)  # the prior reorders the ray depths


def test_the_feature_dataset_carries_the_prior(tmp_path: Path) -> None:
    """The frozen-encoder feature cache (datasets/feature_dataset.py) serves the same maps."""
    from show3d_kit.features.encode import write_features

    manifest, store, df, prior = _split_with_prior(tmp_path)
    enc = tmp_path / "vit.toml"
    enc.write_text(VIT)
    write_features(store, enc, tmp_path / "features", batch_size=8, progress=False)
    frozen = f'encoder = "frozen"\nfeature_store = "{tmp_path / "features"}"\n'
    cfg = _model_config(tmp_path, prior, frozen)
    model = build_model("full_jssr", load_config(ModelConfig, cfg)).eval()
    ds = dataset_for(model, df, store, targets_only=True)
    assert "features" in ds[0] and "images" not in ds[0]
    subject, scene = ds.recordings[0]
    direct = DepthPrior(prior).maps(subject, scene, int(ds.frame_index[0]), (STORE_W, STORE_H))
    assert torch.equal(ds[0]["depth_prior_maps"], torch.from_numpy(direct))


def test_refusals_in_one_line_before_anything_is_written(tmp_path: Path) -> None:
    """The flag on with no prior (train: exit 2, one line, no run folder); a prior that lacks
    a frame of the manifest, whose intrinsics or maps' size do not match its frames."""
    manifest, store, df, prior = _split_with_prior(tmp_path)
    args = ["train", "--variant", "full_jssr", "--config", str(REPO / "pipelines/train/smoke.toml")]
    args += ["--model-config", str(_model_config(tmp_path, None))]
    args += ["--train", str(manifest), "--store", str(store), "--out", str(tmp_path / "run")]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2, res.output
    assert "needs depth_prior_path" in res.output and res.output.count("\n") == 1
    assert not (tmp_path / "run").exists()
    # a missing folder, in the CLI too
    cfg = _model_config(tmp_path, tmp_path / "nowhere")
    res = CliRunner().invoke(cli, [*args[:6], str(cfg), *args[7:]])
    assert res.exit_code == 2 and "not a depth prior" in res.output, res.output
    assert res.output.count("\n") == 1 and not (tmp_path / "run").exists()
    model = build_model("full_jssr", load_config(ModelConfig, _model_config(tmp_path, prior)))
    dataset_for(model, df, store)  # as made, accepted
    index = json.loads((prior / PRIOR_INDEX).read_text())
    key = next(iter(index["recordings"]))
    subject, scene = key.split("/")

    def refused(doc: dict, message: str) -> None:
        (prior / PRIOR_INDEX).write_text(json.dumps(doc))
        with pytest.raises(KitError, match=message) as err:
            dataset_for(model, df, store)
        assert "\n" not in str(err.value)

    bad = json.loads(json.dumps(index))
    frame = bad["recordings"][key]["frames"].pop(0)
    refused(bad, f"has no maps for frame {frame} of {subject}/{scene}")
    bad = json.loads(json.dumps(index))
    bad["recordings"][key]["K_px"]["headset1"][0][2] += 1.0
    refused(bad, "headset1 intrinsics .* are off by 1 px")
    bad = json.loads(json.dumps(index))
    bad["recordings"][key] |= {"width_px": 2 * STORE_W, "height_px": 2 * STORE_H}
    refused(bad, "intrinsics for its 64x80 maps are off")  # the calibration says so first
    bad["recordings"][key]["K_px"] = {
        v: resized_intrinsics(np.array(k), (STORE_W, STORE_H), (64, 80)).tolist()
        for v, k in index["recordings"][key]["K_px"].items()
    }
    refused(bad, r"depth_mm must be float \(2, 80, 64\)")  # the files are 32x40


def _decode(path: Path, frames: list[int]) -> np.ndarray:
    import cv2

    cap, out, f = cv2.VideoCapture(str(path)), [], 0
    while len(out) < len(frames):
        ok, image = cap.read()
        assert ok
        if f in frames:
            out.append(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
        f += 1
    cap.release()
    return np.stack(out)


def test_synth_prior_writes_the_true_depth_with_its_noise_and_holes(tmp_path: Path) -> None:
    """`write_synth_prior` on a tiny mirror and a store decoded from its videos: the noise-free
    prior is the renderer's depth, the 5 mm one differs from it by 5 mm (std), its holes cover
    the fraction asked for; a store of other frames is refused before anything is written."""
    import pandas as pd

    from show3d_kit.data.synth import generate_mirror
    from show3d_kit.data.synth.prior import PriorSpec, write_synth_prior
    from tests.test_synth import TINY

    mirror = tmp_path / "mirror"
    generate_mirror(mirror, TINY, seed=3, progress=False)
    recordings, _ = plan_mirror(TINY, 3, load_meshes(TINY.objects, None))
    rec = recordings[0]
    frames = [0, 12, 24]
    store = tmp_path / "store"
    folder = store / rec.subject_id / rec.scene_id
    folder.mkdir(parents=True)
    meta = {"width_px": 64, "height_px": 80, "source_width_px": 64, "source_height_px": 80}
    (store / "store.json").write_text(json.dumps(meta | {"stride": 12, "window": 1}))
    (folder / "frames.json").write_text(json.dumps(frames))
    for view in ("headset0", "headset1"):
        video = mirror / "scenes" / rec.subject_id / rec.scene_id / f"{view}.mp4"
        np.save(folder / f"{view}.npy", _decode(video, frames))
    rows = pd.DataFrame(
        {"subject_id": rec.subject_id, "scene_id": rec.scene_id, "frame_index": frames}
    )
    specs = [PriorSpec(tmp_path / "exact", 0.0, 0.0, 1.0), PriorSpec(tmp_path / "p5", 5.0, 0.2)]
    write_synth_prior(mirror, [rows], store, specs, progress=False)
    table = TableTexture(np.random.default_rng(np.random.SeedSequence([3, 7])))
    mesh = load_meshes(TINY.objects, None)[rec.alias]
    exact, noisy = DepthPrior(tmp_path / "exact"), DepthPrior(tmp_path / "p5")
    assert noisy.recordings[(rec.subject_id, rec.scene_id)].frames == frozenset(frames)
    diffs, holes = [], []
    for f, depth, _ in render_depth(TINY, rec, frames, table, mesh):
        with np.load(exact.file(rec.subject_id, rec.scene_id, f)) as z:
            np.testing.assert_allclose(z["depth_mm"], depth, rtol=1e-3)  # float16
            assert (z["reliability"] == 1.0).all()
        with np.load(noisy.file(rec.subject_id, rec.scene_id, f)) as z:
            d, r = z["depth_mm"].astype(np.float64), z["reliability"].astype(np.float64)
        holes.append(np.mean(r == 0))
        assert np.isnan(d[r == 0]).all() and np.allclose(r[r > 0], 0.9, atol=1e-3)
        diffs.append((d - depth)[(r > 0) & (depth < 1500)])
    assert np.mean(holes) == pytest.approx(0.2, abs=0.02)
    assert np.std(np.concatenate(diffs)) == pytest.approx(5.0, rel=0.1)
    # the store's frames are not this mirror's: refused, nothing written
    for view in ("headset0", "headset1"):
        np.save(folder / f"{view}.npy", np.full((3, 80, 64), 128, np.uint8))
    with pytest.raises(KitError, match="differs from the store's by"):
        write_synth_prior(mirror, [rows], store, [PriorSpec(tmp_path / "bad", 5.0)], progress=False)
    assert not (tmp_path / "bad").exists()
