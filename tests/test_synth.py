"""The synthetic SHOW3D mirror: layout, videos, determinism, real stereo, truth file."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from show3d_kit.constants import BONES, FINGER_CHAINS, HANDS, NUM_JOINTS, VIEWS
from show3d_kit.data.glb import read_glb
from show3d_kit.data.synth import KINDS, SynthConfig, generate_mirror, load_synth_config
from show3d_kit.data.synth.corrupt import has_target
from show3d_kit.data.synth.headset import intrinsics
from show3d_kit.data.synth.layout import object_pose_doc
from show3d_kit.data.synth.mirror import load_meshes, plan_mirror
from show3d_kit.data.synth.objects import PROCEDURAL_ALIASES, procedural_mesh
from show3d_kit.data.synth.render import (
    LEFT_HAND,
    OBJECT,
    RIGHT_HAND,
    Background,
    TableTexture,
    render_view,
)
from show3d_kit.data.synth.scene import frame_points, make_surfaces
from show3d_kit.geometry.camera import world_to_camera
from tests.shared_paths import OFFICIAL_MESHES

TINY = SynthConfig(
    width_px=64,
    height_px=80,
    frames_per_recording=48,
    train_subjects=1,
    train_recordings=2,
    test_recordings=1,
    objects=("mug", "keyboard"),
    t_column_fraction=0.5,
    synthesized_runs=1.0,
    hand_null_runs=0.5,
    inconsistencies_min_per_kind=1,
    inconsistency_margin_samples=1,
)


@pytest.fixture(scope="module")
def tiny_mirror(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("synth") / "mirror"
    return out, generate_mirror(out, TINY, seed=3, progress=False)


@pytest.fixture(scope="module")
def default_plan():
    """The default mirror's plan (motion and annotations, no rendering): cheap."""
    config = load_synth_config()
    recordings, truth = plan_mirror(config, 0, load_meshes(config.objects, None))
    return config, recordings, truth


def _recordings(root: Path) -> list[tuple[str, str]]:
    return sorted((p.parent.name, p.name) for p in (root / "scenes").glob("*/*"))


def _decode(path: Path) -> np.ndarray:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    return np.stack(frames)


def test_layout_and_documented_keys(tiny_mirror):
    root, summary = tiny_mirror
    recs = _recordings(root)
    assert len(recs) == summary["recordings"] == 3
    for subject, scene in recs:
        sdir = root / "scenes" / subject / scene
        alias = scene.split("_", 1)[0]
        assert alias in TINY.objects and len(scene.rsplit("_", 1)[1]) == 4
        assert len(subject) == 6 and subject[:3].isalpha() and subject[3:].isdigit()
        for view in VIEWS:
            calib = json.loads((sdir / "camera_calibration" / f"{view}.json").read_text())
            assert calib["DistortionModel"] == "PinholePlane"
            assert (calib["ImageSizeX"], calib["ImageSizeY"]) == (64, 80)
            assert {"fx", "fy", "cx", "cy"} <= set(calib)
            by_index = calib["T_WorldFromCamera_by_index"]
            assert sorted(map(int, by_index)) == list(range(48))
            T = np.array(by_index["0"]["T_WorldFromCamera"])
            assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
            assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-5)
            assert isinstance(by_index["0"]["is_synthesized"], bool)
        assert json.loads((sdir / "metadata" / "frame_info.json").read_text()) == {
            "fps": 60,
            "num_frames": 48,
        }
        obj = json.loads(
            (root / "object_pose/v1/scenes" / subject / scene / "object_pose.json").read_text()
        )
        forms = set()
        for entry in obj.values():
            assert np.array(entry["R"]).shape == (3, 3) and 0.0 <= entry["confidence"] <= 1.0
            forms.add(np.array(entry["t"]).shape)
        assert forms in ({(3,)}, {(3, 1)})
        hands = json.loads(
            (root / "hand_pose/v2/scenes" / subject / scene / "hand_pose.json").read_text()
        )
        assert set(map(int, hands)) <= set(range(48))
        for entry in hands.values():
            assert set(entry["hand_poses"]) <= {"0", "1"}
            for pose in entry["hand_poses"].values():
                assert set(pose) == {"confidence", "landmarks_3d_mm"}
                assert pose["landmarks_3d_mm"] is None or np.array(
                    pose["landmarks_3d_mm"]
                ).shape == (NUM_JOINTS, 3)
    for alias in TINY.objects:
        mesh = read_glb(root / "objects" / f"{alias}.glb")
        assert np.allclose(mesh.vertices_mm, procedural_mesh(alias).vertices_mm, atol=1e-3)
    train = [json.loads(line) for line in (root / "train_manifest.jsonl").read_text().splitlines()]
    assert len(train) == 2 and all(
        set(r) == {"object_alias", "scene_id", "subject_id"} for r in train
    )
    assert all(r["object_alias"] == r["scene_id"].split("_", 1)[0] for r in train)
    test = [json.loads(line) for line in (root / "test_manifest.jsonl").read_text().splitlines()]
    assert [r["frame_index"] for r in test] == [0, 12, 24, 36]
    assert all(
        set(r) == {"frame_index", "object_alias", "sample_id", "scene_id", "subject_id"}
        for r in test
    )
    assert test[1]["sample_id"] == f"{test[1]['subject_id']}/{test[1]['scene_id']}:000012"
    assert {r["subject_id"] for r in test}.isdisjoint({r["subject_id"] for r in train})
    truth = json.loads((root / "synth_truth.json").read_text())
    assert truth["seed"] == 3 and truth["config"]["width_px"] == 64
    assert truth["inconsistencies"] == plan_mirror(TINY, 3, load_meshes(TINY.objects, None))[1]
    assert len(truth["inconsistencies"]) >= 2
    train_scenes = {(r["subject_id"], r["scene_id"]) for r in train}
    for row in truth["inconsistencies"]:
        assert set(row) == {"sample_id", "subject_id", "scene_id", "frame_index", "scope", "kind"}
        assert row["frame_index"] % 12 == 0 and (row["subject_id"], row["scene_id"]) in train_scenes
        assert row["scope"] in ((*HANDS,) if KINDS[row["kind"]] == "hand" else ("frame",))
        assert row["sample_id"] == f"{row['subject_id']}/{row['scene_id']}:{row['frame_index']:06d}"


def test_videos_decode_to_frame_count_and_size(tiny_mirror):
    root, _ = tiny_mirror
    for subject, scene in _recordings(root):
        for view in VIEWS:
            frames = _decode(root / "scenes" / subject / scene / f"{view}.mp4")
            assert frames.shape == (48, 80, 64, 3)  # portrait: 80 high, 64 wide
            assert np.abs(frames[..., 0].astype(int) - frames[..., 2]).max() <= 6  # monochrome
            assert frames.std() > 10  # not blank


def test_same_seed_same_mirror_other_seed_differs(tiny_mirror, tmp_path):
    root, _ = tiny_mirror
    again = tmp_path / "again"
    generate_mirror(again, TINY, seed=3, workers=2, progress=False)
    other = tmp_path / "other"
    generate_mirror(other, TINY, seed=4, progress=False)
    names = sorted(p.relative_to(root) for p in root.rglob("*.json*"))
    assert names == sorted(p.relative_to(again) for p in again.rglob("*.json*"))
    for name in names:
        assert (root / name).read_bytes() == (again / name).read_bytes(), name
    for subject, scene in _recordings(root):
        for view in VIEWS:
            a = _decode(root / "scenes" / subject / scene / f"{view}.mp4")
            b = _decode(again / "scenes" / subject / scene / f"{view}.mp4")
            assert np.array_equal(a, b)
    assert _recordings(other) != _recordings(root)
    a = sorted(p.read_bytes() for p in root.rglob("camera_calibration/*.json"))
    b = sorted(p.read_bytes() for p in other.rglob("camera_calibration/*.json"))
    assert a != b


def _render_recording_views(config: SynthConfig, rec, meshes, frames):
    intr = intrinsics(config)
    surf = make_surfaces(
        config, meshes[rec.alias], rec.hands, rec.skin_tone, 5, np.random.default_rng(1)
    )
    bg = Background(intr, TableTexture(np.random.default_rng(2)))
    for f in frames:
        pts = frame_points(surf, rec.truth, f)
        views = [
            render_view(
                pts,
                rec.truth.T_world_from_cam[v, f],
                intr,
                bg.key(rec.truth.T_world_from_cam[v, f]),
            )
            for v in (0, 1)
        ]
        yield f, intr, pts, views


def _project(intr, T, points):
    pc = world_to_camera(T, points)
    u = intr.fx_px * pc[:, 0] / pc[:, 2] + intr.cx_px
    v = intr.fy_px * pc[:, 1] / pc[:, 2] + intr.cy_px
    return np.rint(u).astype(int), np.rint(v).astype(int), pc[:, 2]


def test_stereo_is_real_and_hands_occlude_the_object(default_plan):
    config, recordings, _ = default_plan
    meshes = load_meshes(config.objects, None)
    rng = np.random.default_rng(0)
    diffs, random_diffs, occluded, hand_pixels = [], [], 0, 0
    for rec in recordings[:3]:
        verts = meshes[rec.alias].vertices_mm
        for f, intr, _pts, views in _render_recording_views(config, rec, meshes, range(0, 240, 40)):
            world = verts @ rec.truth.R_obj[f].T + rec.truth.t_obj_mm[f]
            seen, pix = [], []
            for v in (0, 1):
                u, vv, z = _project(intr, rec.truth.T_world_from_cam[v, f], world)
                inside = (
                    (z > 0) & (u >= 0) & (u < intr.width_px) & (vv >= 0) & (vv < intr.height_px)
                )
                uc, vc = np.clip(u, 0, intr.width_px - 1), np.clip(vv, 0, intr.height_px - 1)
                depth = views[v].depth_mm[vc, uc]
                label = views[v].label[vc, uc]
                seen.append(inside & (label == OBJECT) & (np.abs(depth - z) < 6.0))
                pix.append((vc, uc))
                # hands in front: a vertex behind a hand pixel is hidden by a nearer hand surface
                behind_hand = inside & np.isin(label, (LEFT_HAND, RIGHT_HAND)) & (z > depth + 10.0)
                occluded += int(behind_hand.sum())
                hand_pixels += int(np.isin(views[v].label, (LEFT_HAND, RIGHT_HAND)).sum())
            both = seen[0] & seen[1]
            a = views[0].image[pix[0][0][both], pix[0][1][both]].astype(int)
            b = views[1].image[pix[1][0][both], pix[1][1][both]].astype(int)
            diffs.extend(np.abs(a - b))
            ia = views[0].image[views[0].label == OBJECT].astype(int)
            ib = views[1].image[views[1].label == OBJECT].astype(int)
            random_diffs.extend(np.abs(rng.choice(ia, 50) - rng.choice(ib, 50)))
    assert len(diffs) > 200
    assert np.median(diffs) < 0.35 * np.median(random_diffs)
    assert occluded > 0 and hand_pixels > 0


def test_zbuffer_keeps_the_nearest_surface(default_plan):
    config, recordings, _ = default_plan
    meshes = load_meshes(config.objects, None)
    rec = recordings[0]
    for f, intr, pts, views in _render_recording_views(config, rec, meshes, (60, 120)):
        T = rec.truth.T_world_from_cam[0, f]
        P = pts.points_mm.T.astype(np.float64)
        facing = np.einsum("ij,ij->i", pts.normals.T, P - T[:3, 3]) <= 0
        pc = world_to_camera(T, P[facing])
        u = intr.fx_px * pc[:, 0] / pc[:, 2] + intr.cx_px
        v = intr.fy_px * pc[:, 1] / pc[:, 2] + intr.cy_px
        ui, vi = np.floor(u).astype(int), np.floor(v).astype(int)
        ok = (pc[:, 2] > 20) & (ui >= 0) & (ui < intr.width_px) & (vi >= 0) & (vi < intr.height_px)
        # no visible sample is nearer than what its pixel shows (up to the 0.1 mm quantum)
        assert (views[0].depth_mm[vi[ok], ui[ok]] <= pc[ok, 2] + 0.2).mean() > 0.995
        is_hand = np.isin(pts.label[facing][ok], (LEFT_HAND, RIGHT_HAND))
        assert (
            np.isin(
                views[0].label[vi[ok][is_hand], ui[ok][is_hand]], (LEFT_HAND, RIGHT_HAND, OBJECT)
            ).mean()
            > 0.9
        )


def test_truth_file_places_only_sampled_spaced_frames(default_plan):
    config, recordings, truth = default_plan
    by_key = {(r.subject_id, r.scene_id): r for r in recordings}
    counts = {kind: 0 for kind in KINDS}
    margin = config.inconsistency_margin_samples * config.test_stride
    for row in truth:
        assert row["frame_index"] % 12 == 0
        assert row["kind"] in KINDS
        assert row["scope"] in ((*HANDS,) if KINDS[row["kind"]] == "hand" else ("frame",))
        counts[row["kind"]] += 1
        rec = by_key[(row["subject_id"], row["scene_id"])]
        assert not rec.is_test
        f = row["frame_index"]
        assert not rec.ann.messy[max(f - margin, 0) : f + margin + 1].any()
        assert has_target(rec.ann, f).all()
        others = [
            r["frame_index"]
            for r in truth
            if r["scene_id"] == row["scene_id"]
            and r is not row
            and r["subject_id"] == row["subject_id"]
        ]
        assert all(abs(f - g) > margin for g in others)
    assert min(counts.values()) >= config.inconsistencies_min_per_kind
    assert len({(r["subject_id"], r["scene_id"]) for r in truth}) >= 8  # spread over recordings


def test_inconsistencies_have_their_documented_geometry(default_plan):
    _, recordings, truth = default_plan
    by_key = {(r.subject_id, r.scene_id): r for r in recordings}
    for row in truth:
        rec = by_key[(row["subject_id"], row["scene_id"])]
        f, kind = row["frame_index"], row["kind"]
        lm, true = rec.ann.landmarks_mm[:, f], rec.truth.joints_mm[:, f]
        moved = np.linalg.norm(lm - true, axis=-1)  # (2, 21)
        h = HANDS.index(row["scope"]) if row["scope"] in HANDS else None
        if kind == "bone_length":
            assert (
                (moved[h] > 0).sum() == 1 and 30 <= moved[h].max() <= 60 and moved[1 - h].max() == 0
            )
        elif kind == "temporal_jump":
            assert np.allclose(moved[h], moved[h][0]) and 120 <= moved[h][0] <= 250
        elif kind == "hands_swapped":
            assert np.allclose(lm[0], true[1]) and np.allclose(lm[1], true[0])
        elif kind == "hands_coincide":
            assert np.linalg.norm(lm[0] - lm[1], axis=-1).max() < 2.0
        elif kind == "rotation_invalid":
            R = rec.ann.R_obj[f]
            assert np.abs(R.T @ R - np.eye(3)).max() > 0.1
        elif kind == "behind_camera":
            for v in (0, 1):
                pc = world_to_camera(rec.ann.T_world_from_cam[v, f], lm[h])
                assert (pc[:, 2] < 0).all() and np.linalg.norm(pc, axis=1).min() > 1000
        elif kind == "object_far":
            assert 1500 <= np.linalg.norm(rec.ann.t_obj_mm[f] - rec.truth.t_obj_mm[f]) <= 3000


def test_clean_hands_have_plausible_bone_lengths(default_plan):
    _, recordings, truth = default_plan
    bad = {(r["scene_id"], r["frame_index"]) for r in truth}
    for rec in recordings[:6]:
        for h in range(2):
            frames = [f for f in range(rec.truth.n_frames) if (rec.scene_id, f) not in bad]
            lm = rec.ann.landmarks_mm[h, frames]
            bones = np.stack([np.linalg.norm(lm[:, a] - lm[:, b], axis=-1) for a, b in BONES], -1)
            assert bones.min() > 5 and bones.max() < 130
            assert (bones.std(0) / bones.mean(0)).max() < 0.02  # rigid bones
            middle = FINGER_CHAINS[2]
            length = sum(
                np.linalg.norm(lm[:, a] - lm[:, b], axis=-1)
                for a, b in zip(middle[:-1], middle[1:])
            )
            assert 160 < length.mean() < 205  # wrist to middle tip, along the finger


def test_messy_parts_and_field_distribution(default_plan):
    config, recordings, _ = default_plan
    anns = [r.ann for r in recordings]
    assert any(a.t_column for a in anns) and not all(a.t_column for a in anns)
    assert any((~a.hand_present).any() for a in anns)
    assert any(a.landmarks_null.any() for a in anns)
    assert any((a.hand_confidence == 0.5).any() for a in anns)
    assert any((~a.object_present).any() for a in anns)
    assert any((a.object_confidence <= 0.5).any() for a in anns)
    assert any(
        (a.synthesized[0] & ~a.synthesized[1]).any() or (a.synthesized[1] & ~a.synthesized[0]).any()
        for a in anns
    )
    assert any(a.synthesized.any() for a in anns)
    # in a synthesized run the written pose is interpolated, not the true one
    a, rec = next((r.ann, r) for r in recordings if r.ann.synthesized.any())
    v, f = np.argwhere(a.synthesized)[0]
    assert (
        f == 0
        or f == rec.truth.n_frames - 1
        or not np.allclose(a.T_world_from_cam[v, f], rec.truth.T_world_from_cam[v, f])
    )
    # joint-to-object distances (nearest vertex) from contact to ~25 cm
    from scipy.spatial import cKDTree

    meshes = load_meshes(config.objects, None)
    d = []
    for rec in recordings[:8]:
        for f in range(0, rec.truth.n_frames, 12):
            tree = cKDTree(
                meshes[rec.alias].vertices_mm @ rec.truth.R_obj[f].T + rec.truth.t_obj_mm[f]
            )
            d.append(tree.query(rec.truth.joints_mm[:, f].reshape(-1, 3))[0])
    d = np.concatenate(d)
    assert d.min() < 15 and np.percentile(d, 95) > 100 and np.percentile(d, 50) < 150


def test_t_is_written_as_a_column_when_asked(default_plan):
    _, recordings, _ = default_plan
    ann = recordings[0].ann
    for column in (False, True):
        doc = object_pose_doc(dataclasses.replace(ann, t_column=column))
        t = np.array(next(iter(doc.values()))["t"])
        assert t.shape == ((3, 1) if column else (3,))


def test_procedural_objects_have_the_documented_size():
    for alias in PROCEDURAL_ALIASES:
        mesh = procedural_mesh(alias)
        extent = mesh.vertices_mm.max(0) - mesh.vertices_mm.min(0)
        assert 500 <= len(mesh.vertices_mm) <= 4000
        assert 50 <= extent.max() <= 250


def test_cli_writes_and_refuses_to_overwrite(tmp_path):
    from show3d_kit.cli.main import cli

    config = tmp_path / "tiny.toml"
    config.write_text(
        "width_px = 64\nheight_px = 80\nframes_per_recording = 24\ntrain_subjects = 1\n"
        'train_recordings = 1\ntest_recordings = 0\nobjects = ["cansoup"]\n'
    )
    out = tmp_path / "m"
    runner = CliRunner()
    res = runner.invoke(
        cli, ["synth", "--out", str(out), "--seed", "1", "--config", str(config), "--workers", "1"]
    )
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout[res.stdout.index("{") :])
    assert summary["recordings"] == 1 and summary["frames"] == 24
    assert (out / "test_manifest.jsonl").read_text() == ""
    res = runner.invoke(cli, ["synth", "--out", str(out), "--seed", "1", "--config", str(config)])
    assert res.exit_code == 2 and "--force" in res.output
    config.write_text("width_px = 200\n")
    res = runner.invoke(cli, ["synth", "--out", str(tmp_path / "n"), "--config", str(config)])
    assert res.exit_code == 2 and "portrait" in res.output


@pytest.mark.skipif(
    not (OFFICIAL_MESHES / "mug.glb").is_file(), reason="official meshes not available"
)
def test_official_meshes_are_used_and_copied(tmp_path):
    config = dataclasses.replace(
        TINY, objects=("mug",), train_recordings=1, test_recordings=0, frames_per_recording=24
    )
    out = tmp_path / "m"
    generate_mirror(out, config, seed=0, meshes_dir=OFFICIAL_MESHES, progress=False)
    assert (out / "objects" / "mug.glb").read_bytes() == (OFFICIAL_MESHES / "mug.glb").read_bytes()
    ((subject, scene),) = _recordings(out)
    obj = json.loads(
        (out / "object_pose/v1/scenes" / subject / scene / "object_pose.json").read_text()
    )
    mesh = read_glb(OFFICIAL_MESHES / "mug.glb")
    entry = next(iter(obj.values()))
    world = mesh.vertices_mm @ np.array(entry["R"]).T + np.array(entry["t"]).reshape(3)
    assert world[:, 2].min() == pytest.approx(0.0, abs=2.0)  # resting on the table
