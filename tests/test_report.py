"""The report: index.html links, the plotted numbers, overlay pixels, bad input.

Inputs are hand-made: an eval manifest of two recordings whose hands are laid
out on a grid in front of camera 0, a tiny frame store, prediction files with
crafted per-joint errors, and an ablation.csv.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.constants import HANDS, JOINT_NAMES, NUM_JOINTS, make_sample_id
from show3d_kit.data.frame_store import FrameStore
from show3d_kit.data.schema import write_manifest
from show3d_kit.errors import KitError
from show3d_kit.machine import cpu_model
from show3d_kit.report.inputs import read_eval
from show3d_kit.report.overlays import GT_BGR, PRED_BGR, camera_of, draw_overlay
from show3d_kit.report.report import choose_frames, make_report
from show3d_kit.submission.predfile import write_predictions
from tests.handmade_mirror import random_rotation
from tests.manifest_rows import camera_columns, frame_columns, hand_columns
from tests.test_dataset import NATIVE_H, NATIVE_W, STORE_H, STORE_W
from tests.test_dataset import make_store as make_dataset_store

FRAMES_PER_REC = 4


def grid_joints_cam(hand: int) -> np.ndarray:
    """21 joints on a 6-wide grid 20 mm apart at 400 mm depth; the right hand below the left."""
    j = np.arange(NUM_JOINTS)
    return np.stack(
        [-50.0 + 20.0 * (j % 6), -70.0 + 20.0 * (j // 6) + 90.0 * hand, np.full(NUM_JOINTS, 400.0)],
        -1,
    )


def make_rows(rng: np.random.Generator) -> pd.DataFrame:
    rows = []
    for r in range(2):
        subject, scene = f"SUB{r:03d}", f"obj{r}_1"
        for k in range(FRAMES_PER_REC):
            frame = 6 * k
            T0 = np.eye(4)
            T0[:3, :3] = random_rotation(rng)
            T0[:3, 3] = rng.normal(scale=300.0, size=3)
            rel = np.eye(4)
            rel[:3, 3] = [60.0, 0.0, 0.0]
            T1 = T0 @ rel
            row = frame_columns(subject, scene, frame, with_clip=True)
            for cam, T in (("cam0", T0), ("cam1", T1)):
                row |= camera_columns(
                    cam,
                    fx_px=50.0,
                    fy_px=50.0,
                    cx_px=31.5,
                    cy_px=39.5,
                    width_px=NATIVE_W,
                    height_px=NATIVE_H,
                    T_world_from_cam_mm=T,
                )
            for h, hand in enumerate(HANDS):
                joints_world = grid_joints_cam(h) @ T0[:3, :3].T + T0[:3, 3]
                no_target = (r, k, h) == (1, 3, 1)  # one right hand without a target
                row |= hand_columns(
                    hand,
                    confidence=0.9,
                    landmarks_world_mm=joints_world,
                    to_object_mm=None if no_target else rng.normal(scale=25.0, size=63),
                )
            rows.append(row)
    return pd.DataFrame(rows)


def make_store(root: Path, df: pd.DataFrame, rng: np.random.Generator) -> Path:
    """The dataset tests' store builder, with frames kept below 200 grey levels."""
    return make_dataset_store(root, df, rng, high=200)


def crafted_prediction(df: pd.DataFrame, rng: np.random.Generator) -> tuple[dict, dict, np.ndarray]:
    """Fields = truth + an error of known length per (row, hand, joint); one target left unpredicted."""
    n = len(df)
    mags = rng.uniform(1.0, 40.0, size=(n, 2, NUM_JOINTS))
    fields, masks = {}, {}
    for h, hand in enumerate(HANDS):
        f = np.zeros((n, NUM_JOINTS, 3))
        m = np.ones(n, dtype=bool)
        for i, v in enumerate(df[f"{hand}_to_object_mm"]):
            d = rng.normal(size=(NUM_JOINTS, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            gt = np.zeros((NUM_JOINTS, 3)) if v is None else np.asarray(v).reshape(NUM_JOINTS, 3)
            f[i] = gt + mags[i, h, :, None] * d
        fields[hand] = f
        masks[hand] = m
    masks["left"][2] = False  # a target that was not predicted: excluded from every number
    return fields, masks, mags


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    rng = np.random.default_rng(0)
    df = make_rows(rng)
    eval_path = tmp / "eval.parquet"
    write_manifest(df, eval_path, "eval", view_rule="headset0")
    store = make_store(tmp / "store", df, rng)
    results = tmp / "results"
    (results / "full_jssr").mkdir(parents=True)
    (results / "dino_direct").mkdir(parents=True)
    fields, masks, mags = crafted_prediction(df, rng)
    ids = df["sample_id"].to_numpy()
    write_predictions(
        results / "full_jssr" / "predictions.npz", ids, fields, masks, {"variant": "full_jssr"}
    )
    zeros = {h: np.zeros((len(df), NUM_JOINTS, 3)) for h in HANDS}
    ones = {h: np.ones(len(df), dtype=bool) for h in HANDS}
    write_predictions(
        results / "dino_direct" / "predictions.npz", ids, zeros, ones, {"made_by": "dino_direct"}
    )
    np.savez(results / "history.npz", loss=np.arange(3.0))  # an npz that is not a prediction file
    pd.DataFrame(
        {
            "method": ["DINO-Direct", "+ Full JSSR"],
            "key": ["dino_direct", "full_jssr"],
            "left_ade_mm": [30.0, 20.0],
            "right_ade_mm": [31.0, 21.0],
            "mean_ade_mm": [30.5, 20.5],
            "acc10_percent": [10.0, 20.0],
        }
    ).to_csv(results / "ablation.csv", index=False)
    (results / "ablation.md").write_text("| Method | Left |\n|---|---|\n")
    logs = {v: write_log(results / "runs" / v, rng) for v in ("dino_direct", "full_jssr")}
    out = tmp / "report"
    index = make_report(results, eval_path, store, out, frames=3, seed=1)
    return {
        "tmp": tmp,
        "df": df,
        "eval": eval_path,
        "store": store,
        "results": results,
        "out": out,
        "index": index,
        "masks": masks,
        "mags": mags,
        "fields": fields,
        "logs": logs,
    }


def write_log(run_dir: Path, rng: np.random.Generator, steps: int = 6) -> list[dict]:
    """A run's log.jsonl as training/loop.py writes it, cut mid-line at the end (a killed run)."""
    run_dir.mkdir(parents=True)
    lines = [
        {
            "step": s,
            "epoch": 1,
            "loss": float(10 - s + rng.random()),
            "field_ade_mm": 50.0 / s,
            "grad_norm": float(1 + rng.random()),
            "lr_backbone": 1e-5 * s,
            "lr_head": 1e-4 * s,
            "step_time_s": 0.5,
            "samples_per_s": float(30 + s),
            "data_wait_s": 0.1,
            "data_wait_share": 0.2,
            "peak_memory_bytes": 2**30,
        }  # fmt: skip
        for s in range(1, steps + 1)
    ]
    text = "".join(json.dumps(x) + "\n" for x in lines) + '{"step": 7, "loss'
    (run_dir / "log.jsonl").write_text(text)
    return lines


def test_index_references_every_plot_and_image(setup) -> None:
    out: Path = setup["out"]
    assert setup["index"] == out / "index.html"
    page = setup["index"].read_text()
    refs = set(re.findall(r'(?:src|href)="([^"]+)"', page))
    for ref in refs:
        assert (out / ref).is_file(), ref
    pngs = {p.relative_to(out).as_posix() for p in out.rglob("*.png")}
    assert {"error_cdf.png", "ade_per_joint.png", "ade_per_object.png"} <= pngs
    assert "curves.html" in refs  # the page of training curves
    curve_refs = set(re.findall(r'(?:src|href)="([^"]+)"', (out / "curves.html").read_text()))
    for ref in curve_refs:
        assert (out / ref).is_file(), ref
    assert {"curves/dino_direct.png", "curves/full_jssr.png"} <= curve_refs
    assert pngs <= refs | curve_refs
    overlays = json.loads((out / "overlays.json").read_text())
    assert len(overlays) == 3 * 2  # 3 frames x 2 variants
    assert {e["variant"] for e in overlays} == {"full_jssr", "dino_direct"}
    assert "history.npz" in page  # listed as skipped, not a variant
    assert "+ Full JSSR: ablation.csv says Mean ADE 20.500 mm" in page  # the cross-check note
    assert not any(p.name.startswith(".report") for p in out.parent.iterdir())  # no temporary left


def _hand_per_joint(setup) -> np.ndarray:
    df, masks, mags = setup["df"], setup["masks"], setup["mags"]
    take = []
    for h, hand in enumerate(HANDS):
        has = df[f"{hand}_to_object_mm"].map(lambda v: v is not None).to_numpy()
        take.append(mags[has & masks[hand], h])
    return np.concatenate(take).mean(axis=0)


def test_plotted_per_joint_ade_is_the_hand_computation(setup) -> None:
    data = json.loads((setup["out"] / "ade_per_joint.json").read_text())
    assert data["joints"] == list(JOINT_NAMES)
    got = np.array(data["variants"]["full_jssr"]["both_mm"])
    np.testing.assert_allclose(got, _hand_per_joint(setup), rtol=1e-9)
    # zeros: the error is the label's length
    df = setup["df"]
    gts = [
        np.asarray(v).reshape(NUM_JOINTS, 3)
        for h in HANDS
        for v in df[f"{h}_to_object_mm"]
        if v is not None
    ]
    np.testing.assert_allclose(
        data["variants"]["dino_direct"]["both_mm"],
        np.linalg.norm(np.stack(gts), axis=-1).mean(axis=0),
        rtol=1e-9,
    )


def test_per_object_and_recomputed_table(setup) -> None:
    df, masks, mags = setup["df"], setup["masks"], setup["mags"]
    data = json.loads((setup["out"] / "ade_per_object.json").read_text())
    assert data["objects"] == ["obj0", "obj1"]
    for k, obj in enumerate(data["objects"]):
        errs = []
        for h, hand in enumerate(HANDS):
            has = df[f"{hand}_to_object_mm"].map(lambda v: v is not None).to_numpy()
            errs.append(mags[has & masks[hand] & (df["object_alias"] == obj).to_numpy(), h])
        assert data["variants"]["full_jssr"]["ade_mm"][k] == pytest.approx(
            np.concatenate(errs).mean()
        )
    table = pd.read_csv(setup["out"] / "recomputed.csv")
    row = table[table["Method"] == "+ Full JSSR"].iloc[0]
    has_left = df["left_to_object_mm"].map(lambda v: v is not None).to_numpy() & masks["left"]
    assert row["Left"] == pytest.approx(mags[has_left, 0].mean())
    assert row["Recall left"] == pytest.approx(7 / 8)
    assert list(table["Method"]) == ["DINO-Direct", "+ Full JSSR"]  # the paper's row order
    cdf = json.loads((setup["out"] / "error_cdf.json").read_text())["variants"]["full_jssr"]
    assert cdf["num_joints"] == (7 + 7) * NUM_JOINTS
    assert cdf["within_mm"]["10"] == pytest.approx(np.mean(_pooled_mags(setup) <= 10.0))


def _pooled_mags(setup) -> np.ndarray:
    df, masks, mags = setup["df"], setup["masks"], setup["mags"]
    out = []
    for h, hand in enumerate(HANDS):
        has = df[f"{hand}_to_object_mm"].map(lambda v: v is not None).to_numpy()
        out.append(mags[has & masks[hand], h].reshape(-1))
    return np.concatenate(out)


def _project_by_hand(
    row: pd.Series, cam: str, points_world: np.ndarray, width: int, height: int
) -> np.ndarray:
    T = np.asarray(row[f"{cam}_T_world_from_cam_mm"]).reshape(4, 4)
    pc = (points_world - T[:3, 3]) @ T[:3, :3]
    sx, sy = width / row[f"{cam}_width_px"], height / row[f"{cam}_height_px"]
    u = row[f"{cam}_fx_px"] * sx * pc[:, 0] / pc[:, 2] + (row[f"{cam}_cx_px"] + 0.5) * sx - 0.5
    v = row[f"{cam}_fy_px"] * sy * pc[:, 1] / pc[:, 2] + (row[f"{cam}_cy_px"] + 0.5) * sy - 0.5
    return np.stack([u, v], -1)


def test_overlay_puts_true_joint_and_endpoint_at_their_projection(setup) -> None:
    df = setup["df"]
    row = df.iloc[0]
    store = FrameStore(setup["store"])
    images = [
        store.get(row["subject_id"], row["scene_id"], v, int(row["frame_index"]))
        for v in ("headset0", "headset1")
    ]
    joints = {h: np.asarray(row[f"{h}_landmarks_world_mm"]).reshape(NUM_JOINTS, 3) for h in HANDS}
    gt = {h: np.asarray(row[f"{h}_to_object_mm"]).reshape(NUM_JOINTS, 3) for h in HANDS}
    pred = {h: setup["fields"][h][0] for h in HANDS}
    ov = draw_overlay(
        images,
        [camera_of(row, c) for c in ("cam0", "cam1")],
        joints,
        gt,
        pred,
        view_names=["headset0", "headset1"],
        header=["a", "b"],
    )
    w, h = STORE_W * ov.scale, STORE_H * ov.scale
    checked_ends = 0
    for view, cam in enumerate(("cam0", "cam1")):
        x0, y0 = ov.origins_px[view]
        all_joints = np.concatenate([_project_by_hand(row, cam, joints[hd], w, h) for hd in HANDS])
        for hand in HANDS:
            uv = _project_by_hand(row, cam, joints[hand], w, h)
            assert (
                (uv > 10) & (uv < [w - 10, h - 10])
            ).all()  # the layout keeps joints on the image
            panel = ov.image_bgr[y0 : y0 + h, x0 : x0 + w]
            _, blobs = cv2.connectedComponents(
                (panel == GT_BGR).all(axis=-1).astype(np.uint8), connectivity=4
            )
            for (u, v), (pu, pv) in zip(np.rint(uv).astype(int), uv):
                assert tuple(panel[v, u]) == GT_BGR
                # the green disc (inside its black ring) is centred on the projection
                ys, xs = np.nonzero(blobs == blobs[v, u])
                assert 20 < len(xs) < 400
                assert abs(xs.mean() - pu) < 0.3 and abs(ys.mean() - pv) < 0.3
            ends = _project_by_hand(row, cam, joints[hand] + gt[hand], w, h)
            far = np.linalg.norm(ends[:, None] - all_joints[None], axis=-1).min(axis=1) > 14
            inside = ((ends > 2) & (ends < [w - 2, h - 2])).all(axis=1)
            for u, v in np.rint(ends[far & inside]).astype(int):
                assert tuple(ov.image_bgr[y0 + v, x0 + u]) == GT_BGR
                checked_ends += 1
    assert checked_ends > 5
    assert (ov.image_bgr == PRED_BGR).all(axis=-1).sum() > 50  # predictions are drawn


def test_a_squeezed_store_is_drawn_at_the_videos_aspect(setup) -> None:
    """A store of another aspect (the full-scale one: 1024x1280 videos at 512x512) is shown
    unsqueezed, and the joints still land on their projection."""
    from show3d_kit.report.overlays import panel_size

    df = setup["df"]
    row = df.iloc[0]
    store = FrameStore(setup["store"])
    side = STORE_W  # a square store of the portrait frames
    images = [
        cv2.resize(
            store.get(row["subject_id"], row["scene_id"], v, int(row["frame_index"])),
            (side, side),
            interpolation=cv2.INTER_AREA,
        )
        for v in ("headset0", "headset1")
    ]
    cams = [camera_of(row, c) for c in ("cam0", "cam1")]
    joints = {h: np.asarray(row[f"{h}_landmarks_world_mm"]).reshape(NUM_JOINTS, 3) for h in HANDS}
    ov = draw_overlay(images, cams, joints, {}, {}, view_names=["headset0", "headset1"])
    w, h = panel_size(side, side, cams[0], ov.scale)
    assert h == side * ov.scale and w == round(h * cams[0].width_px / cams[0].height_px)
    assert (ov.cameras[0].width_px, ov.cameras[0].height_px) == (w, h)
    x0, y0 = ov.origins_px[0]
    for hand in HANDS:
        uv = np.rint(_project_by_hand(row, "cam0", joints[hand], w, h)).astype(int)
        for u, v in uv:
            assert tuple(ov.image_bgr[y0 + v, x0 + u]) == GT_BGR
    # a store that kept the aspect up to rounding keeps its own size
    assert panel_size(205, 256, cams[0], 3) == (615, 768)


def test_generated_overlay_is_upscaled_side_by_side(setup) -> None:
    entry = json.loads((setup["out"] / "overlays.json").read_text())[0]
    img = cv2.imread(str(setup["out"] / entry["file"]))
    scale = entry["scale"]
    assert scale * max(STORE_W, STORE_H) >= 720
    assert img.shape[1] >= 2 * STORE_W * scale and img.shape[0] > STORE_H * scale


def test_frames_are_seeded_and_fully_labelled(setup) -> None:
    ev = read_eval(setup["eval"])
    store = FrameStore(setup["store"])
    a = choose_frames(ev, store, 3, seed=5)
    assert a == choose_frames(ev, store, 3, seed=5)
    assert len({(ev.df["subject_id"][i]) for i in a[:2]}) == 2  # one per recording first
    assert all(
        ev.has_target["left"][i] and ev.has_target["right"][i] for i in choose_frames(ev, store, 99)
    )
    assert len(choose_frames(ev, store, 99)) == 2 * FRAMES_PER_REC - 1


def test_bad_inputs_are_one_clear_error(setup, tmp_path: Path) -> None:
    s = setup
    with pytest.raises(KitError, match="results folder not found"):
        make_report(tmp_path / "nope", s["eval"], s["store"], tmp_path / "r")
    other = tmp_path / "other.npz"
    ids = np.array([make_sample_id("SUB000", "obj0_1", 0), make_sample_id("ZZZ", "obj9_1", 6)])
    z = {h: np.zeros((2, NUM_JOINTS, 3)) for h in HANDS}
    write_predictions(other, ids, z, {h: np.ones(2, dtype=bool) for h in HANDS}, {"variant": "x"})
    with pytest.raises(
        KitError,
        match=r"1 of 2 predicted samples are not in the evaluation manifest.*'ZZZ/obj9_1:000006'",
    ):
        make_report(s["results"], s["eval"], s["store"], tmp_path / "r", {"x": other})
    with pytest.raises(KitError, match="would replace the results folder"):
        make_report(s["results"], s["eval"], s["store"], s["results"])
    assert not (tmp_path / "r").exists()
    result = CliRunner().invoke(
        cli,
        [
            "report",
            "--results",
            str(s["results"]),
            "--eval",
            str(s["eval"]),
            "--store",
            str(s["store"]),
            "--out",
            str(tmp_path / "r"),
            "--pred",
            f"x={other}",
        ],
    )
    assert result.exit_code == 2
    lines = (
        result.stderr.strip().splitlines()
        if hasattr(result, "stderr")
        else result.output.strip().splitlines()
    )
    assert len(lines) == 1 and lines[0].startswith("error:") and "ZZZ/obj9_1:000006" in lines[0]


def test_cli_writes_the_report(setup, tmp_path: Path) -> None:
    s = setup
    out = tmp_path / "cli_report"
    result = CliRunner().invoke(
        cli,
        [
            "report",
            "--results",
            str(s["results"]),
            "--eval",
            str(s["eval"]),
            "--store",
            str(s["store"]),
            "--out",
            str(out),
            "--frames",
            "1",
            "--pred",
            f"mine={s['results'] / 'full_jssr' / 'predictions.npz'}",
        ],
    )
    assert result.exit_code == 0, result.output
    html = (out / "index.html").read_text(encoding="utf-8")
    # the page names the machine and commit it was written on (provenance.py)
    assert "this page" in html and cpu_model() in html and "Commit " in html
    assert {e["variant"] for e in json.loads((out / "overlays.json").read_text())} == {
        "full_jssr",
        "dino_direct",
        "mine",
    }


def test_discovered_predictions_of_another_set_are_skipped(setup, tmp_path: Path) -> None:
    s = setup
    results = tmp_path / "results"
    (results / "test_set").mkdir(parents=True)
    (results / "ablation.csv").write_text((s["results"] / "ablation.csv").read_text())
    ids = np.array([make_sample_id("ZZZ", "obj9_1", 6)])
    z = {h: np.zeros((1, NUM_JOINTS, 3)) for h in HANDS}
    write_predictions(
        results / "test_set" / "predictions.npz",
        ids,
        z,
        {h: np.ones(1, dtype=bool) for h in HANDS},
        {"variant": "full_jssr"},
    )
    with pytest.raises(KitError, match="no prediction file of the evaluation manifest's samples"):
        make_report(results, s["eval"], s["store"], tmp_path / "r")
    good = s["results"] / "full_jssr" / "predictions.npz"
    index = make_report(results, s["eval"], s["store"], tmp_path / "r", {"mine": good}, frames=0)
    page = index.read_text()
    assert "shares no sample with the evaluation manifest" in page
    assert not list((tmp_path / "r" / "overlays").glob("*.png"))
    with pytest.raises(KitError, match="columns missing: acc10_percent"):
        (results / "ablation.csv").write_text(
            "method,left_ade_mm,right_ade_mm,mean_ade_mm\nA,1,2,3\n"
        )
        make_report(results, s["eval"], s["store"], tmp_path / "r", {"mine": good})


def test_training_curves_draw_each_runs_log(setup) -> None:
    """The numbers drawn are the log's (the line cut by a kill is left out), per panel."""
    for variant, lines in setup["logs"].items():
        drawn = json.loads((setup["out"] / "curves" / f"{variant}.json").read_text())
        assert drawn["run"] == variant and drawn["steps"] == [x["step"] for x in lines]
        assert set(drawn["loss"]) == {"loss", "field_ade_mm"}
        assert drawn["loss"]["loss"] == [x["loss"] for x in lines]
        assert drawn["learning_rate"] == {
            "backbone": [x["lr_backbone"] for x in lines],
            "head": [x["lr_head"] for x in lines],
        }
        assert drawn["grad_norm"]["grad_norm"] == [x["grad_norm"] for x in lines]
        assert drawn["throughput"]["samples_per_s"] == [x["samples_per_s"] for x in lines]
    doc = json.loads((setup["out"] / "report.json").read_text())
    assert doc["curves"] == ["dino_direct", "full_jssr"]


def test_plot_labels_are_the_table_row_names() -> None:
    """Legends name variants and baselines as the ablation table does; other names stay."""
    from show3d_kit.evaluation.baselines import BASELINE_ROW_NAMES, baseline_variant
    from show3d_kit.report.plots import label_of

    assert label_of("full_jssr") == "+ Full JSSR"
    assert label_of(baseline_variant("zeros")) == BASELINE_ROW_NAMES["zeros"] == "Zeros (reference)"
    assert label_of("baseline_train_mean") == "Training mean (reference)"
    assert label_of("expert_ensemble") == "expert_ensemble"


def test_the_docs_name_the_ablation_columns_the_code_reads() -> None:
    """docs/report.md's column list of ablation.csv is what read_ablation_table requires,
    and train-all writes every one of them (training.ablation.CSV_COLUMNS)."""
    from show3d_kit.experiments.ablation import CSV_COLUMNS
    from show3d_kit.report.inputs import CSV_TO_DISPLAY

    docs = (Path(__file__).resolve().parents[1] / "docs" / "report.md").read_text()
    found = re.search(r"`RESULTS_DIR/ablation\.csv` \(required; the columns read: `([^`]+)`", docs)
    assert found, "docs/report.md no longer lists ablation.csv's columns"
    listed = tuple(c.strip() for c in found.group(1).split(","))
    assert listed == tuple(CSV_TO_DISPLAY)
    assert set(listed) <= set(CSV_COLUMNS)


def test_the_report_folder_gets_the_umask_mode(setup, tmp_path: Path) -> None:
    import os

    s = setup
    old = os.umask(0o077)
    try:
        make_report(s["results"], s["eval"], s["store"], tmp_path / "rep", frames=0)
    finally:
        os.umask(old)
    assert (tmp_path / "rep").stat().st_mode & 0o777 == 0o700  # was 0755 whatever the umask
