"""Golden tests of the official metrics (FORMAT.md "Metrics"), numbers worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from show3d_kit.evaluation.evaluate import score
from show3d_kit.evaluation.metrics import field_metrics, joint_errors_mm, temporal_acc_sums
from show3d_kit.evaluation.reference_labels import LabelSet
from show3d_kit.submission.predfile import make_predictions

SCENE = "mug_drinking_ab12"
IDS = [f"ABC001/{SCENE}:{f:06d}" for f in (0, 12, 24)]


def golden_set() -> tuple:
    """Three frames whose errors are 3-4-5 style triangles.

    frame 0  left:  gt 0; pred joint0 (3,4,0)->5, joint1 (6,8,0)->10, joint2 (0,30,40)->50,
                    joint3 (60,80,0)->100, joint4 (0,0,120)->120, 16 joints exact -> 0
             right: gt 10 everywhere; pred gt + (0,0,20) -> 20 on all 21 joints
    frame 12 left:  gt (1,2,3) everywhere; pred == gt -> 0
             right: NO target; prediction 1e6 (must be ignored)
    frame 24 left:  target, NOT predicted (lowers recall)
             right: gt 0; pred (30,40,0) -> 50 on all 21 joints
    """
    n = 3
    gt = {h: np.zeros((n, 21, 3)) for h in ("left", "right")}
    pr = {h: np.zeros((n, 21, 3)) for h in ("left", "right")}
    pr["left"][0, 0] = (3, 4, 0)
    pr["left"][0, 1] = (6, 8, 0)
    pr["left"][0, 2] = (0, 30, 40)
    pr["left"][0, 3] = (60, 80, 0)
    pr["left"][0, 4] = (0, 0, 120)
    gt["right"][0] = 10.0
    pr["right"][0] = 10.0
    pr["right"][0, :, 2] += 20.0
    gt["left"][1] = (1, 2, 3)
    pr["left"][1] = (1, 2, 3)
    pr["right"][1] = 1e6
    gt["left"][2] = 7.0
    pr["right"][2] = (30, 40, 0)
    has = {"left": np.array([True, True, True]), "right": np.array([True, False, True])}
    predicted = {"left": np.array([True, True, False]), "right": np.array([True, True, True])}
    labels = LabelSet(
        sample_ids=np.asarray(IDS),
        subject_ids=np.asarray(["ABC001"] * 3),
        scene_ids=np.asarray([SCENE] * 3),
        frame_index=np.asarray([0, 12, 24]),
        object_alias=np.asarray(["mug"] * 3),
        fields_mm={h: np.where(has[h][:, None, None], gt[h], np.nan) for h in gt},
        has_target=has,
        path="golden",
        source_kind="jsonl",
    )
    preds = make_predictions(IDS, pr, predicted, {"made_by": "test"})
    return preds, labels


# Hand-computed golden numbers (see golden_set's docstring):
# left:  predicted targets 2 of 3 -> recall 2/3; 42 joints; error sum 5+10+50+100+120 = 285
#        ade = 285/42; joints <= 10: 18 (frame 0: 5, 10, 16 zeros) + 21 (frame 12) = 39 -> 39/42
#        <= 50: 19 + 21 = 40 -> 40/42; <= 100: 20 + 21 = 41 -> 41/42
# right: 2 targets (frames 0, 24), both predicted -> recall 1; 42 joints, sum 21*20 + 21*50 = 1470
#        ade = 35; acc@10 = 0; acc@50 = 1 (50 <= 50); acc@100 = 1
# mean_ade = (285/42 + 35)/2; mean_recall = (2/3 + 1)/2; paper Acc@10 = 39/84 = 46.43 %
GOLDEN = {
    "left_to_object": {
        "ade_mm": 285 / 42,
        "acc@10mm": 39 / 42,
        "acc@50mm": 40 / 42,
        "acc@100mm": 41 / 42,
        "recall": 2 / 3,
        "num_targets": 3,
        "num_predicted": 2,
    },
    "right_to_object": {
        "ade_mm": 35.0,
        "acc@10mm": 0.0,
        "acc@50mm": 1.0,
        "acc@100mm": 1.0,
        "recall": 1.0,
        "num_targets": 2,
        "num_predicted": 2,
    },
}


def test_golden_fields() -> None:
    preds, labels = golden_set()
    res = score(preds, labels, by=())
    for key, expect in GOLDEN.items():
        for name, value in expect.items():
            assert res["fields"][key][name] == pytest.approx(value, abs=1e-12), (key, name)
    assert res["mean_ade_mm"] == pytest.approx((285 / 42 + 35) / 2)
    assert res["mean_recall"] == pytest.approx((2 / 3 + 1) / 2)
    assert res["paper"]["left_ade_mm"] == pytest.approx(6.785714285714286)
    assert res["paper"]["mean_ade_mm"] == pytest.approx(20.892857142857142)
    assert res["paper"]["acc@10_percent"] == pytest.approx(100 * 39 / 84)


def test_ground_truth_gives_zero() -> None:
    _, labels = golden_set()
    fields = {h: np.nan_to_num(labels.fields_mm[h]) for h in ("left", "right")}
    preds = make_predictions(
        labels.sample_ids, fields, {h: np.ones(3, bool) for h in fields}, {"made_by": "gt"}
    )
    res = score(preds, labels, by=("object", "subject", "joint"))
    for f in res["fields"].values():
        assert f["ade_mm"] == 0.0 and f["recall"] == 1.0 and f["acc@10mm"] == 1.0
    assert res["by_object"]["mug"]["mean_ade_mm"] == 0.0
    assert res["by_joint"]["wrist"]["left_to_object"]["ade_mm"] == 0.0


def test_missing_hand_lowers_recall_only() -> None:
    preds, labels = golden_set()
    full = score(preds, labels, by=())
    mask = {"left": preds.left_predicted.copy(), "right": preds.right_predicted.copy()}
    fields = {"left": np.nan_to_num(preds.left_to_object_mm), "right": preds.right_to_object_mm}
    # Drop the right hand of frame 24: recall 1/2, ADE over the remaining target only (frame 0: 20).
    mask["right"][2] = False
    res = score(make_predictions(IDS, fields, mask, {"made_by": "t"}), labels, by=())
    assert res["fields"]["right_to_object"]["recall"] == pytest.approx(0.5)
    assert res["fields"]["right_to_object"]["ade_mm"] == pytest.approx(20.0)
    # Left untouched.
    assert res["fields"]["left_to_object"] == full["fields"]["left_to_object"]


def test_missing_hand_with_equal_errors_leaves_ade_alone() -> None:
    preds, labels = golden_set()
    # Frame 24's right error set to 20 like frame 0's: dropping it halves recall, ADE stays 20.
    same = preds.right_to_object_mm.copy()
    same[2] = (12, 16, 0)
    mask_r = preds.right_predicted.copy()
    left = np.nan_to_num(preds.left_to_object_mm)
    both = score(
        make_predictions(
            IDS,
            {"left": left, "right": same},
            {"left": preds.left_predicted, "right": mask_r},
            {"made_by": "t"},
        ),
        labels,
        by=(),
    )
    mask_r[2] = False
    one = score(
        make_predictions(
            IDS,
            {"left": left, "right": same},
            {"left": preds.left_predicted, "right": mask_r},
            {"made_by": "t"},
        ),
        labels,
        by=(),
    )
    assert both["fields"]["right_to_object"]["ade_mm"] == pytest.approx(20.0)
    assert one["fields"]["right_to_object"]["ade_mm"] == pytest.approx(20.0)
    assert one["fields"]["right_to_object"]["recall"] == pytest.approx(0.5)
    mask = {"left": preds.left_predicted.copy(), "right": preds.right_predicted.copy()}
    fields = {"left": np.nan_to_num(preds.left_to_object_mm), "right": preds.right_to_object_mm}
    base = score(make_predictions(IDS, fields, mask, {"made_by": "t"}), labels, by=())
    mask["left"][1] = False  # an exact frame (0 error) drops: ADE moves, recall drops
    res = score(make_predictions(IDS, fields, mask, {"made_by": "t"}), labels, by=())
    assert res["fields"]["left_to_object"]["recall"] == pytest.approx(1 / 3)
    assert res["fields"]["left_to_object"]["ade_mm"] == pytest.approx(285 / 21)
    assert base["fields"]["left_to_object"]["ade_mm"] == pytest.approx(285 / 42)


def test_hand_without_target_is_ignored() -> None:
    preds, labels = golden_set()
    fields = {
        "left": np.nan_to_num(preds.left_to_object_mm),
        "right": preds.right_to_object_mm.copy(),
    }
    mask = {"left": preds.left_predicted, "right": preds.right_predicted.copy()}
    a = score(make_predictions(IDS, fields, mask, {"made_by": "t"}), labels, by=())
    fields["right"][1] = -123.0
    b = score(make_predictions(IDS, fields, mask, {"made_by": "t"}), labels, by=())
    mask["right"][1] = False
    c = score(make_predictions(IDS, fields, mask, {"made_by": "t"}), labels, by=())
    assert a["fields"] == b["fields"] == c["fields"]


def test_field_metrics_empty() -> None:
    m = field_metrics(np.zeros((0, 21)), 5)
    assert m["ade_mm"] is None and m["recall"] == 0.0
    m = field_metrics(np.zeros((0, 21)), 0)
    assert m["ade_mm"] is None and m["recall"] is None


def test_joint_errors_3_4_5() -> None:
    e = joint_errors_mm(np.array([[[3.0, 4.0, 0.0]]]), np.zeros((1, 1, 3)))
    assert e.tolist() == [[5.0]]


def test_temporal_acc_golden() -> None:
    # Frames 0, 12, 24, 48 of one scene (60 fps: step 12 = 0.2 s); z = 0, 0, 8, 8 mm on every joint.
    # Triple (0, 12, 24): (8 - 0 + 0) / 0.2^2 = 200 mm/s^2 = 0.2 m/s^2. Triple (12, 24, 48) has
    # unequal steps and is skipped. A second scene with 2 frames adds nothing.
    rec = np.array(["s/a"] * 4 + ["s/b"] * 2)
    frames = np.array([0, 12, 24, 48, 0, 12])
    field = np.zeros((6, 21, 3))
    field[2:4, :, 2] = 8.0
    field[4:, :, 0] = 1e3
    total, count = temporal_acc_sums(rec, frames, field, np.ones(6, bool))
    assert count == 21
    assert total / count == pytest.approx(0.2)
    # Row order does not matter.
    perm = np.array([3, 5, 0, 2, 4, 1])
    t2, c2 = temporal_acc_sums(rec[perm], frames[perm], field[perm], np.ones(6, bool))
    assert (t2, c2) == pytest.approx((total, count))
