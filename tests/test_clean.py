"""Tests of ``show3d-kit clean`` and ``clean-score`` on small hand-made manifests.

The manifest built here follows the label rule exactly (each field vector ends on
the nearest vertex of a posed sphere-like mesh), with smoothly moving hands of
human bone lengths in front of a stereo headset; each test corrupts one thing
and checks that exactly that is rejected.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from scipy.spatial import cKDTree

from show3d_kit.clean import CleanConfig, clean_manifest, load_clean_config, score_rejected
from show3d_kit.clean.arrays import frame_arrays
from show3d_kit.clean.clean import decide, run_checks
from show3d_kit.constants import FINGER_CHAINS, HANDS, NUM_JOINTS
from show3d_kit.data.schema import read_manifest, write_manifest
from show3d_kit.errors import KitError
from tests.manifest_rows import frame_columns, hand_columns, official_camera

FPS_STEP = 6  # 10 fps sampling of the 60 fps video


def sphere_mesh(radius_mm: float = 60.0, n: int = 600) -> np.ndarray:
    """A Fibonacci sphere: vertices (n, 3) in the object frame, mm."""
    k = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * k / n)
    theta = np.pi * (1 + 5**0.5) * k
    return radius_mm * np.stack(
        [np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1
    )


MESH = sphere_mesh()


def hand_template(mirror: float) -> np.ndarray:
    """21 joints of a human-sized open hand (wrist at the origin), mm; ``mirror`` -1 for the left."""
    pts = np.zeros((NUM_JOINTS, 3))
    angles = np.deg2rad([-50.0, -15.0, 0.0, 15.0, 30.0])
    lengths = [
        (40.0, 32.0, 28.0),
        (70.0, 40.0, 25.0, 20.0),
        (72.0, 44.0, 28.0, 22.0),
        (68.0, 40.0, 26.0, 21.0),
        (62.0, 32.0, 20.0, 19.0),
    ]
    for chain, angle, bones in zip(FINGER_CHAINS, angles, lengths):
        d = np.array([np.sin(angle) * mirror, -np.cos(angle), 0.0])
        pos = np.zeros(3)
        for joint, length in zip(chain[1:], bones):
            pos = pos + d * length
            pts[joint] = pos
    pts[20] = 0.5 * pts[11]
    return pts


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def nearest_field(landmarks: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The label rule: joint to the nearest vertex of the posed mesh."""
    verts = MESH @ R.T + t
    _, idx = cKDTree(verts).query(landmarks)
    return verts[idx] - landmarks


def cam_T(x_mm: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = x_mm
    return T


def make_rows(subject: str, scene: str, n_frames: int, seed: int = 0) -> list[dict]:
    """One recording: hands and object moving slowly in front of the headset (+z)."""
    rng = np.random.default_rng(seed)
    rows = []
    templates = {"left": hand_template(-1.0), "right": hand_template(1.0)}
    phase = rng.uniform(0, 2 * np.pi)
    for k in range(n_frames):
        f = k * FPS_STEP
        s = f / 60.0
        R = rot_z(0.3 * np.sin(0.5 * s + phase))
        t = np.array([0.0, 30.0 * np.sin(0.7 * s), 420.0])
        row = frame_columns(
            subject, scene, f, R_world_from_object=R, t_world_mm=t, object_confidence=0.9
        )
        for cam, x in (("cam0", -30.0), ("cam1", 30.0)):
            row |= official_camera(cam, T_world_from_cam_mm=cam_T(x))
        for hand, sign in (("left", -1.0), ("right", 1.0)):
            base = np.array(
                [sign * 110.0 + 20.0 * np.sin(s + phase), 80.0 + 15.0 * np.cos(0.8 * s), 380.0]
            )
            lm = templates[hand] @ rot_z(0.1 * np.sin(s)).T + base
            row |= hand_columns(
                hand, confidence=0.95, landmarks_world_mm=lm, to_object_mm=nearest_field(lm, R, t)
            )
        rows.append(row)
    return rows


def make_df(n_recordings: int = 2, n_frames: int = 30) -> pd.DataFrame:
    rows = []
    for r in range(n_recordings):
        rows += make_rows(f"SUB{r:03d}", f"ball{r % 2}_play_{r:04x}", n_frames, seed=r)
    return pd.DataFrame(rows)


def get(df: pd.DataFrame, i: int, col: str, shape=(21, 3)) -> np.ndarray:
    return np.asarray(df.at[i, col], dtype=float).reshape(shape).copy()


def put(df: pd.DataFrame, i: int, col: str, value: np.ndarray) -> None:
    df.at[i, col] = np.asarray(value, dtype=float).reshape(-1)


def relabel(df: pd.DataFrame, i: int) -> None:
    """Recompute row ``i``'s labels from its (possibly edited) landmarks and pose."""
    R = get(df, i, "object_R_world_from_object", (3, 3))
    t = get(df, i, "object_t_world_mm", (3,))
    for hand in HANDS:
        put(
            df,
            i,
            f"{hand}_to_object_mm",
            nearest_field(get(df, i, f"{hand}_landmarks_world_mm"), R, t),
        )


def rejections(
    df: pd.DataFrame, config: CleanConfig | None = None
) -> dict[tuple[int, str], list[str]]:
    """``{(row, scope): base reason codes}`` of the default checks."""
    arr = frame_arrays(df)
    out = {}
    for i, scope, reasons, values in decide(arr, run_checks(arr, config or CleanConfig())):
        assert len(values) == len(reasons)
        out[(i, scope)] = sorted({r.split(":", 1)[-1] for r in reasons})
    return out


@pytest.fixture(scope="module")
def base_df() -> pd.DataFrame:
    return make_df()


def test_clean_rows_pass(base_df: pd.DataFrame) -> None:
    assert rejections(base_df) == {}


MID = 15  # a frame in the middle of recording 0


def _jump(df: pd.DataFrame) -> None:
    put(
        df,
        MID,
        "right_landmarks_world_mm",
        get(df, MID, "right_landmarks_world_mm") + [0.0, 0.0, 250.0],
    )
    relabel(df, MID)


def _bone(df: pd.DataFrame) -> None:
    lm = get(df, MID, "left_landmarks_world_mm")
    lm[1] += (lm[1] - lm[10]) * 1.0  # index tip: distal bone twice as long
    put(df, MID, "left_landmarks_world_mm", lm)
    relabel(df, MID)


def _swap(df: pd.DataFrame) -> None:
    for col in ("landmarks_world_mm", "to_object_mm"):
        left, right = df.at[MID, f"left_{col}"], df.at[MID, f"right_{col}"]
        df.at[MID, f"left_{col}"], df.at[MID, f"right_{col}"] = right, left


def _coincide(df: pd.DataFrame) -> None:
    put(df, MID, "right_landmarks_world_mm", get(df, MID, "left_landmarks_world_mm") + 1.0)
    relabel(df, MID)


def _rotation(df: pd.DataFrame) -> None:
    put(
        df,
        MID,
        "object_R_world_from_object",
        get(df, MID, "object_R_world_from_object", (3, 3)) * 1.2,
    )


def _behind(df: pd.DataFrame) -> None:
    put(
        df,
        MID,
        "left_landmarks_world_mm",
        get(df, MID, "left_landmarks_world_mm") * [1.0, 1.0, -1.0],
    )
    relabel(df, MID)


def _far_hand(df: pd.DataFrame) -> None:
    put(
        df,
        MID,
        "left_landmarks_world_mm",
        get(df, MID, "left_landmarks_world_mm") + [0.0, 0.0, 1500.0],
    )


def _outside(df: pd.DataFrame) -> None:
    put(
        df,
        MID,
        "left_landmarks_world_mm",
        get(df, MID, "left_landmarks_world_mm") + [900.0, 0.0, -250.0],
    )


def _object_far(df: pd.DataFrame) -> None:
    put(df, MID, "object_t_world_mm", get(df, MID, "object_t_world_mm", (3,)) + [0.0, 0.0, 2000.0])
    relabel(df, MID)


def _object_jump(df: pd.DataFrame) -> None:
    put(df, MID, "object_t_world_mm", get(df, MID, "object_t_world_mm", (3,)) + [0.0, 300.0, 0.0])
    relabel(df, MID)


def _field(df: pd.DataFrame) -> None:
    put(df, MID, "right_to_object_mm", get(df, MID, "right_to_object_mm") * 80.0)


def _not_nearest(df: pd.DataFrame) -> None:
    lm = get(df, MID, "left_landmarks_world_mm")
    f = get(df, MID, "left_to_object_mm")
    f[0] = (lm[4] + f[4]) - lm[0]  # the thumb tip points at the pinky tip's vertex
    put(df, MID, "left_to_object_mm", f)


def _off_object(df: pd.DataFrame) -> None:
    put(df, MID, "right_to_object_mm", get(df, MID, "right_to_object_mm") + [0.0, 250.0, 0.0])


def _nan_landmarks(df: pd.DataFrame) -> None:
    lm = get(df, MID, "left_landmarks_world_mm")
    lm[3, 1] = np.nan
    put(df, MID, "left_landmarks_world_mm", lm)


def _nan_label(df: pd.DataFrame) -> None:
    f = get(df, MID, "right_to_object_mm")
    f[7, 2] = np.inf
    put(df, MID, "right_to_object_mm", f)


def _degenerate(df: pd.DataFrame) -> None:
    lm = get(df, MID, "right_landmarks_world_mm")
    put(df, MID, "right_landmarks_world_mm", np.repeat(lm[5:6], 21, axis=0))
    relabel(df, MID)


def _nan_pose(df: pd.DataFrame) -> None:
    put(df, MID, "object_t_world_mm", [np.nan, 0.0, 400.0])


def _intrinsics(df: pd.DataFrame) -> None:
    df.at[MID, "cam1_fy_px"] = 0.0


def _camera_pose(df: pd.DataFrame) -> None:
    T = get(df, MID, "cam0_T_world_from_cam_mm", (4, 4))
    T[:3, :3] *= 0.5
    put(df, MID, "cam0_T_world_from_cam_mm", T)


def _confidence(df: pd.DataFrame) -> None:
    df.at[MID, "left_confidence"] = 0.4


def _object_confidence(df: pd.DataFrame) -> None:
    df.at[MID, "object_confidence"] = 0.5


def _untracked(df: pd.DataFrame) -> None:
    df.at[MID, "is_untracked"] = True


def _joint_swing(df: pd.DataFrame) -> None:
    """The index finger beyond its proximal joint bent 90 degrees sideways: every bone keeps its length."""
    lm = get(df, MID, "left_landmarks_world_mm")
    axis = lm[9] - lm[8]
    axis = np.cross(axis, np.cross(axis, lm[11] - lm[5]))
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + K + K @ K  # Rodrigues, 90 degrees
    lm[[9, 10, 1]] = (lm[[9, 10, 1]] - lm[8]) @ R.T + lm[8]
    put(df, MID, "left_landmarks_world_mm", lm)
    relabel(df, MID)


CASES = [
    (_jump, "right", "temporal_jump"),
    (_bone, "left", "bone_length"),
    (_joint_swing, "left", "joint_jump"),
    (_swap, "frame", "hands_swapped"),
    (_coincide, "frame", "hands_coincide"),
    (_rotation, "frame", "rotation_invalid"),
    (_behind, "left", "behind_camera"),
    (_far_hand, "left", "hand_far"),
    (_outside, "left", "outside_image"),
    (_object_far, "frame", "object_far"),
    (_object_jump, "frame", "object_jump"),
    (_field, "right", "field_magnitude"),
    (_not_nearest, "left", "label_not_nearest"),
    (_off_object, "right", "endpoint_off_object"),
    (_nan_landmarks, "left", "non_finite_landmarks"),
    (_nan_label, "right", "non_finite_label"),
    (_degenerate, "right", "degenerate_landmarks"),
    (_nan_pose, "frame", "non_finite_pose"),
    (_intrinsics, "frame", "bad_intrinsics_cam1"),
    (_camera_pose, "frame", "bad_camera_pose_cam0"),
    (_confidence, "left", "label_rule_hand_confidence"),
    (_object_confidence, "frame", "label_rule_object"),
    (_untracked, "frame", "label_rule_untracked"),
]


@pytest.mark.parametrize("corrupt,scope,reason", CASES, ids=[c[2] for c in CASES])
def test_each_check_catches_its_bad_row(
    base_df: pd.DataFrame, corrupt, scope: str, reason: str
) -> None:
    df = base_df.copy()
    corrupt(df)
    got = rejections(df)
    assert (MID, scope) in got, got
    assert reason in got[(MID, scope)]
    # only that row is rejected (a temporal outlier does not drag its neighbours along)
    assert set(got) == {(MID, scope)}, got


def test_bone_range_over_a_whole_recording(base_df: pd.DataFrame) -> None:
    """A hand scaled x3 in every frame: the recording median agrees, the human range does not."""
    df = base_df.copy()
    rec0 = df.index[df["subject_id"] == "SUB000"]
    for i in rec0:
        lm = get(df, i, "right_landmarks_world_mm")
        put(df, i, "right_landmarks_world_mm", (lm - lm[5]) * 3.0 + lm[5])
        relabel(df, i)
    got = rejections(df)
    assert set(got) == {(int(i), "right") for i in rec0}
    assert all("bone_length_range" in r and "bone_length" not in r for r in got.values())


def test_hand_without_target_is_never_rejected(base_df: pd.DataFrame) -> None:
    df = base_df.copy()
    _jump(df)
    df.at[MID, "right_to_object_mm"] = None
    assert rejections(df) == {}


def test_thresholds_come_from_the_config(base_df: pd.DataFrame) -> None:
    df = base_df.copy()
    _jump(df)  # 250 mm in 0.1 s: 2.5 m/s
    loose = CleanConfig(temporal=type(CleanConfig().temporal)(max_hand_speed_m_s=10.0))
    assert rejections(df, loose) == {}


def write_raw(df: pd.DataFrame, path: Path) -> Path:
    write_manifest(df, path, "raw", view_rule="headset0")
    return path


def test_clean_manifest_outputs(tmp_path: Path, base_df: pd.DataFrame) -> None:
    df = base_df.copy()
    _jump(df)  # hand
    MID2 = MID + 5
    put(
        df,
        MID2,
        "object_R_world_from_object",
        get(df, MID2, "object_R_world_from_object", (3, 3)) * 1.3,
    )  # frame
    raw = write_raw(df, tmp_path / "raw.parquet")
    summary = clean_manifest(
        raw,
        tmp_path / "clean.parquet",
        tmp_path / "rejected.parquet",
        CleanConfig(),
        summary_path=tmp_path / "summary.json",
        progress=False,
    )
    clean = read_manifest(tmp_path / "clean.parquet", "clean")
    rej = read_manifest(tmp_path / "rejected.parquet", "rejected")
    assert clean.attrs["view_rule"] == "headset0"
    assert len(clean) == len(df) - 1 and df.at[MID2, "sample_id"] not in set(clean["sample_id"])
    row = clean.set_index("sample_id").loc[df.at[MID, "sample_id"]]
    assert row["right_to_object_mm"] is None and row["left_to_object_mm"] is not None
    assert sorted(zip(rej["sample_id"], rej["reject_scope"])) == sorted(
        [(df.at[MID, "sample_id"], "right"), (df.at[MID2, "sample_id"], "frame")]
    )
    for reasons, values in zip(rej["reject_reasons"], rej["reject_values"]):
        assert len(reasons) == len(values) > 0
    frame_row = rej[rej["reject_scope"] == "frame"].iloc[0]
    k = list(frame_row["reject_reasons"]).index("rotation_invalid")
    assert frame_row["reject_values"][k] > 0.1
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["targets_in"] == 2 * len(df)
    assert on_disk["targets_rejected"] == 1 + 2 and on_disk["targets_kept"] == 2 * len(df) - 3
    assert (
        summary["by_reason"]["rotation_invalid"] == 1 and summary["by_reason"]["temporal_jump"] == 1
    )
    assert summary["by_subject"]["SUB000"]["rejected_targets"] == 3


def test_exact_vertex_check_with_meshes(tmp_path: Path, base_df: pd.DataFrame) -> None:
    from show3d_kit.data.glb import write_glb

    meshes = tmp_path / "objects"
    meshes.mkdir()
    faces = np.array([[0, 1, 2]])
    for alias in ("ball0", "ball1"):
        write_glb(meshes / f"{alias}.glb", MESH.astype(np.float32), faces)
    df = base_df.copy()
    f = get(df, MID, "left_to_object_mm")
    off_mm = 0.01 * np.linalg.norm(f[2])
    f[2] *= 0.99  # the endpoint moved towards its joint, off its vertex: only the meshes show it
    put(df, MID, "left_to_object_mm", f)
    raw = write_raw(df, tmp_path / "raw.parquet")
    # the mesh-free nearest-endpoint check may see it too: loosen it to see the exact one alone
    cfg = CleanConfig(labels=dataclasses.replace(CleanConfig().labels, nearest_tolerance_mm=5.0))
    clean_manifest(raw, tmp_path / "c.parquet", tmp_path / "r.parquet", cfg, progress=False)
    assert len(read_manifest(tmp_path / "r.parquet", "rejected")) == 0
    clean_manifest(
        raw, tmp_path / "c.parquet", tmp_path / "r.parquet", cfg, meshes_dir=meshes, progress=False
    )
    rej = read_manifest(tmp_path / "r.parquet", "rejected")
    assert list(zip(rej["sample_id"], rej["reject_scope"])) == [(df.at[MID, "sample_id"], "left")]
    assert list(rej["reject_reasons"][0]) == ["endpoint_not_vertex"]
    assert rej["reject_values"][0][0] == pytest.approx(off_mm, abs=1e-3)
    (meshes / "ball1.glb").unlink()
    with pytest.raises(KitError, match="ball1"):
        clean_manifest(
            raw,
            tmp_path / "c.parquet",
            tmp_path / "r.parquet",
            cfg,
            meshes_dir=meshes,
            progress=False,
        )


def test_score_against_truth(tmp_path: Path, base_df: pd.DataFrame) -> None:
    df = base_df.copy()
    _jump(df)
    _rotation_at = MID + 6
    put(
        df,
        _rotation_at,
        "object_R_world_from_object",
        get(df, _rotation_at, "object_R_world_from_object", (3, 3)) * 1.3,
    )
    raw = write_raw(df, tmp_path / "raw.parquet")
    clean_manifest(
        raw, tmp_path / "c.parquet", tmp_path / "r.parquet", CleanConfig(), progress=False
    )
    sid = df["sample_id"]
    truth = {
        "inconsistencies": [
            {
                "sample_id": sid[MID],
                "subject_id": "SUB000",
                "scene_id": "x",
                "frame_index": 0,
                "scope": "right",
                "kind": "temporal_jump",
            },
            {
                "sample_id": sid[_rotation_at],
                "subject_id": "SUB000",
                "scene_id": "x",
                "frame_index": 0,
                "scope": "frame",
                "kind": "rotation_invalid",
            },
            {
                "sample_id": sid[3],
                "subject_id": "SUB000",
                "scene_id": "x",
                "frame_index": 0,
                "scope": "left",
                "kind": "bone_length",
            },
            {
                "sample_id": "NOPE/none:000000",
                "subject_id": "NOPE",
                "scene_id": "none",
                "frame_index": 0,
                "scope": "left",
                "kind": "bone_length",
            },
        ]
    }
    (tmp_path / "truth.json").write_text(json.dumps(truth))
    s = score_rejected(tmp_path / "r.parquet", tmp_path / "truth.json", raw)
    assert s.precision == 1.0 and s.rejected_rows == 2
    assert s.truth_entries == 3 and s.found_entries == 2 and s.not_in_raw == 1
    assert s.recall == pytest.approx(2 / 3)
    assert (
        s.per_kind["bone_length"]["recall"] == 0.0 and s.per_kind["temporal_jump"]["recall"] == 1.0
    )
    s_all = score_rejected(tmp_path / "r.parquet", tmp_path / "truth.json")
    assert s_all.truth_entries == 4
    # a wrong scope on the same frame does not match
    truth["inconsistencies"][0]["scope"] = "left"
    (tmp_path / "truth.json").write_text(json.dumps(truth))
    s2 = score_rejected(tmp_path / "r.parquet", tmp_path / "truth.json", raw)
    assert s2.precision == 0.5 and s2.per_kind["temporal_jump"]["recall"] == 0.0


def test_bad_input_is_one_kit_error(tmp_path: Path, base_df: pd.DataFrame) -> None:
    raw = write_raw(base_df, tmp_path / "raw.parquet")
    clean_manifest(
        raw, tmp_path / "c.parquet", tmp_path / "r.parquet", CleanConfig(), progress=False
    )
    with pytest.raises(KitError, match="expected one of raw"):
        clean_manifest(
            tmp_path / "c.parquet",
            tmp_path / "c2.parquet",
            tmp_path / "r2.parquet",
            CleanConfig(),
            progress=False,
        )
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[temporal]\nmax_hand_sped_m_s = 3.0\n")
    with pytest.raises(KitError, match="max_hand_sped_m_s"):
        load_clean_config(cfg)
    (tmp_path / "t.json").write_text('{"nope": []}')
    with pytest.raises(KitError, match="inconsistencies"):
        score_rejected(tmp_path / "r.parquet", tmp_path / "t.json")


@pytest.mark.parametrize(
    "table,line,message",
    [
        ("temporal", "fps = 0", r"\[temporal\] fps = 0.0: allowed range is \(0, inf\)"),
        ("temporal", "fps = nan", r"temporal.fps: expected a finite number, got nan"),
        (
            "temporal",
            "max_hand_speed_m_s = -1.0",
            r"max_hand_speed_m_s = -1.0: allowed range is \[0, inf\)",
        ),
        ("temporal", "max_gap_frames = 0", r"max_gap_frames = 0: allowed range is \[1, inf\)"),
        (
            "bones",
            "min_length_mm = -inf",
            r"bones.min_length_mm: expected a finite number, got -inf",
        ),
        ("labels", "extent_quantile = 1.5", r"extent_quantile = 1.5: allowed range is \[0, 1\]"),
        (
            "cameras",
            "max_hand_distance_mm = nan",
            r"cameras.max_hand_distance_mm: expected a finite number, got nan",
        ),
    ],
)
def test_config_refuses_thresholds_out_of_range(
    tmp_path: Path, table: str, line: str, message: str
) -> None:
    cfg = tmp_path / "clean.toml"
    cfg.write_text(f"[{table}]\n{line}\n")
    with pytest.raises(KitError, match=message) as err:
        load_clean_config(cfg)
    assert str(cfg) in str(err.value)


def test_config_accepts_the_edges_of_its_ranges(tmp_path: Path) -> None:
    cfg = tmp_path / "clean.toml"
    cfg.write_text(
        "[temporal]\nfps = 0.5\nmax_gap_frames = 1\n[labels]\nextent_quantile = 1.0\n"
        "[hand_pair]\ncoincide_mm = 0.0\n"
    )
    got = load_clean_config(cfg)
    assert (got.temporal.fps, got.temporal.max_gap_frames) == (0.5, 1)
    assert (got.labels.extent_quantile, got.hand_pair.coincide_mm) == (1.0, 0.0)


def test_cli_clean_and_score(tmp_path: Path, base_df: pd.DataFrame) -> None:
    from show3d_kit.cli.main import cli

    df = base_df.copy()
    _jump(df)
    raw = write_raw(df, tmp_path / "raw.parquet")
    runner = CliRunner()
    res = runner.invoke(
        cli,
        [
            "clean",
            str(raw),
            "--out",
            str(tmp_path / "c.parquet"),
            "--out-rejected",
            str(tmp_path / "r.parquet"),
            "--config",
            "pipelines/clean.toml",
            "--summary",
            str(tmp_path / "s.json"),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "temporal_jump" in res.output and (tmp_path / "s.json").is_file()
    (tmp_path / "truth.json").write_text(
        json.dumps(
            {
                "inconsistencies": [
                    {
                        "sample_id": df.at[MID, "sample_id"],
                        "subject_id": "SUB000",
                        "scene_id": "x",
                        "frame_index": 90,
                        "scope": "right",
                        "kind": "temporal_jump",
                    }
                ]
            }
        )
    )
    res = runner.invoke(
        cli,
        [
            "clean-score",
            "--rejected",
            str(tmp_path / "r.parquet"),
            "--truth",
            str(tmp_path / "truth.json"),
            "--raw",
            str(raw),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "precision 1.0000" in res.output and "recall    1.0000" in res.output
    res = runner.invoke(
        cli,
        [
            "clean",
            str(tmp_path / "c.parquet"),
            "--out",
            str(tmp_path / "x.parquet"),
            "--out-rejected",
            str(tmp_path / "y.parquet"),
        ],
    )
    assert res.exit_code == 2 and "error:" in res.output and "Traceback" not in res.output


@pytest.mark.slow
@pytest.mark.train
def test_end_to_end_on_a_small_synthetic_mirror(tmp_path: Path) -> None:
    """synth -> ingest -> clean -> clean-score: precision and recall >= 0.95."""
    from show3d_kit.data.ingest import ingest
    from show3d_kit.data.synth import mirror as synth
    from show3d_kit.data.synth.config import SynthConfig

    config = SynthConfig(
        width_px=16,
        height_px=20,
        frames_per_recording=240,
        train_recordings=12,
        test_recordings=0,
        inconsistency_rate=0.05,
    )
    mirror = tmp_path / "mirror"
    synth.generate_mirror(mirror, config, 1, progress=False)
    ingest(
        mirror, mirror / "train_manifest.jsonl", tmp_path / "raw.parquet", fps=10.0, progress=False
    )
    summary = clean_manifest(
        tmp_path / "raw.parquet",
        tmp_path / "clean.parquet",
        tmp_path / "rejected.parquet",
        load_clean_config("pipelines/clean.toml"),
        progress=False,
    )
    score = score_rejected(
        tmp_path / "rejected.parquet", mirror / "synth_truth.json", tmp_path / "raw.parquet"
    )
    assert score.truth_entries >= 14 and len(score.per_kind) == 7
    assert score.precision >= 0.95 and score.recall >= 0.95, score
    assert summary["targets_kept"] + summary["targets_rejected"] == summary["targets_in"]
