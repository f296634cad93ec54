"""show3d-kit compare: paired ΔADE with a BCa bootstrap CI over groups and a sign-flip p-value."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.constants import make_sample_id
from show3d_kit.evaluation.compare import bootstrap, compare
from show3d_kit.evaluation.paired_stats import (
    SAMPLED_FLIPS,
    PairedSums,
    bootstrap_counts,
    sign_flip_p_value,
)
from show3d_kit.evaluation.reference_labels import write_labels
from show3d_kit.submission.predfile import write_predictions
from tests.test_evaluate import HANDS, make_frames, make_manifest


@pytest.fixture()
def pair(tmp_path: Path) -> dict:
    rng = np.random.default_rng(5)
    frames = make_frames(n_scenes=6, per_scene=8)
    n = len(frames)
    ids = np.asarray([make_sample_id(*f) for f in frames])
    gt = {h: rng.normal(0, 50, (n, 21, 3)) for h in HANDS}
    has = {h: rng.random(n) < 0.85 for h in HANDS}
    pred = {h: gt[h] + rng.normal(0, 15, (n, 21, 3)) for h in HANDS}
    mask = {h: rng.random(n) < 0.9 for h in HANDS}
    manifest = tmp_path / "eval.parquet"
    make_manifest(manifest, frames, gt, has)
    labels = tmp_path / "labels.jsonl"
    write_labels(manifest, labels)
    a = tmp_path / "a.npz"
    write_predictions(a, ids, pred, mask, {"made_by": "test"})
    offset = np.array([4.0, -3.0, 2.5])
    mask_b = {h: mask[h] & (rng.random(n) < 0.9) for h in HANDS}  # B predicts fewer targets
    b = tmp_path / "b.npz"
    write_predictions(b, ids, {h: pred[h] + offset for h in HANDS}, mask_b, {"made_by": "test"})
    return dict(
        tmp=tmp_path, ids=ids, gt=gt, has=has, pred=pred, mask=mask, mask_b=mask_b,
        offset=offset, manifest=manifest, labels=labels, a=a, b=b,
    )  # fmt: skip


def _exact_delta(p: dict) -> tuple[dict[str, float], float]:
    """ΔADE computed directly: per hand, over the targets both predict, all joints pooled."""
    out = {}
    for h in HANDS:
        common = p["has"][h] & p["mask"][h] & p["mask_b"][h]
        ea = np.linalg.norm(p["pred"][h][common] - p["gt"][h][common], axis=-1)
        eb = np.linalg.norm(p["pred"][h][common] + p["offset"] - p["gt"][h][common], axis=-1)
        out[h] = float(eb.mean() - ea.mean())
    return out, float(np.mean(list(out.values())))


def test_a_against_itself_is_exactly_zero(pair: dict) -> None:
    r = compare(pair["a"], pair["a"], pair["manifest"], n_boot=500)
    assert r["delta_mean_ade_mm"] == 0.0
    assert r["ci95_mean_ade_mm"] == [0.0, 0.0]
    for f in r["fields"].values():
        assert f["delta_ade_mm"] == 0.0 and f["ci95_ade_mm"] == [0.0, 0.0]
    assert r["p_value"] == 1.0 and r["ci_method"] == "BCa"
    assert r["permutation"] == {
        "test": "sign-flip over groups, two-sided",
        "flips": 2 ** r["groups"],
        "exact": True,
    }
    assert all(f["p_value"] == 1.0 for f in r["fields"].values())


def test_offset_matches_exact_difference_and_lies_in_its_interval(pair: dict) -> None:
    per_hand, mean = _exact_delta(pair)
    for labels in (pair["manifest"], pair["labels"]):
        r = compare(pair["a"], pair["b"], labels, n_boot=2000, seed=1)
        assert abs(r["delta_mean_ade_mm"] - mean) < 1e-6
        lo, hi = r["ci95_mean_ade_mm"]
        assert lo <= r["delta_mean_ade_mm"] <= hi and lo < hi
        for h, key in zip(HANDS, ("left_to_object", "right_to_object")):
            f = r["fields"][key]
            assert abs(f["delta_ade_mm"] - per_hand[h]) < 1e-6
            assert f["ci95_ade_mm"][0] <= f["delta_ade_mm"] <= f["ci95_ade_mm"][1]
    # an offset of ~5.6 mm on 15 mm noise makes B worse in every one of the 6 clips: the
    # smallest two-sided p of 2^6 exact flips, 2 / 64
    assert r["delta_mean_ade_mm"] > 0
    by_clip = compare(pair["a"], pair["b"], pair["manifest"], n_boot=500, seed=1)
    assert by_clip["p_value"] == pytest.approx(2 / 64)


def test_groups_and_reproducibility(pair: dict) -> None:
    by_clip = compare(pair["a"], pair["b"], pair["manifest"], n_boot=300, seed=7)
    assert by_clip["by"] == "clip" and by_clip["groups"] == 6  # the parquet carries clip ids
    by_rec = compare(pair["a"], pair["b"], pair["labels"], n_boot=300, seed=7)
    assert by_rec["by"] == "recording" and by_rec["groups"] == 6
    by_subject = compare(pair["a"], pair["b"], pair["labels"], by="subject", n_boot=300)
    assert by_subject["groups"] == 2
    again = compare(pair["a"], pair["b"], pair["manifest"], n_boot=300, seed=7)
    assert again["ci95_mean_ade_mm"] == by_clip["ci95_mean_ade_mm"]
    other = compare(pair["a"], pair["b"], pair["manifest"], n_boot=300, seed=8)
    assert other["ci95_mean_ade_mm"] != by_clip["ci95_mean_ade_mm"]


def _sums(w_left: np.ndarray, joints: float = 21.0) -> PairedSums:
    """Paired sums whose per-group ΔADE term is ``w_left`` (left hand only; right empty)."""
    g = len(w_left)
    nj = {"left": np.full(g, joints), "right": np.zeros(g)}
    a = {"left": np.full(g, 30.0 * joints), "right": np.zeros(g)}
    b = {"left": a["left"] + w_left * joints * g, "right": np.zeros(g)}
    return PairedSums(np.arange(g).astype(str), a, b, nj)


def test_sign_flip_p_value_is_exact_up_to_16_groups_and_sampled_beyond() -> None:
    w = np.array([1.0, 2.0, -0.5, 3.0])  # per-group terms; T(1) = 5.5
    p, flips, exact = sign_flip_p_value(_sums(w), ("left", "right"), seed=0)
    brute = [
        abs(sum(s * x for s, x in zip(signs, w))) for signs in itertools.product((1, -1), repeat=4)
    ]
    assert exact and flips == 16
    assert p == pytest.approx(sum(t >= 5.5 - 1e-12 for t in brute) / 16)
    assert p == pytest.approx(4 / 16)  # ±T(1), and ±T with the -0.5 group flipped (6.5)
    p_all, flips, exact = sign_flip_p_value(_sums(np.ones(16)), ("left",), seed=0)
    assert exact and flips == 2**16 and p_all == pytest.approx(2 / 2**16)
    p_many, flips, exact = sign_flip_p_value(_sums(np.ones(17)), ("left",), seed=3)
    assert (
        not exact and flips == SAMPLED_FLIPS and p_many == pytest.approx(1 / (1 + flips), abs=1e-4)
    )
    p_zero, _, _ = sign_flip_p_value(_sums(np.zeros(17)), ("left",), seed=3)
    assert p_zero == 1.0


def test_bca_interval_holds_the_estimate_and_its_degenerate_case() -> None:
    rng = np.random.default_rng(2)
    w = rng.normal(1.0, 2.0, 10)
    r = bootstrap(_sums(w), 2000, seed=0)
    lo, hi = r["ci95_mean_ade_mm"]
    assert lo < r["delta_mean_ade_mm"] < hi
    assert r["delta_mean_ade_mm"] == pytest.approx(w.sum())
    pct = bootstrap(_sums(w), 2000, seed=0, method="percentile")["ci95_mean_ade_mm"]
    assert pct != [lo, hi]  # BCa moves the percentile interval
    same = bootstrap(_sums(np.full(10, 0.25)), 500, seed=0)  # every group the same Δ
    assert same["ci95_mean_ade_mm"] == [pytest.approx(2.5), pytest.approx(2.5)]
    one = bootstrap(_sums(np.array([0.5])), 500, seed=0)  # one group: no interval over groups
    assert one["ci95_mean_ade_mm"] is None and one["delta_mean_ade_mm"] == pytest.approx(0.5)
    assert one["p_value"] == 1.0  # both flips of one group are as extreme


def test_bootstrap_counts_draw_every_group_count() -> None:
    c = bootstrap_counts(7, 4000, seed=0)
    assert c.shape == (4000, 7) and (c.sum(axis=1) == 7).all()
    assert np.allclose(c.mean(axis=0), 1.0, atol=0.06)


def test_cli_json_keys(pair: dict) -> None:
    out = pair["tmp"] / "cmp.json"
    args = ["compare", str(pair["a"]), str(pair["b"]), "--labels", str(pair["labels"])]
    r = CliRunner().invoke(cli, [*args, "--n-boot", "200", "--json", str(out)])
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    for key in ("delta_mean_ade_mm", "ci95_mean_ade_mm", "p_value", "groups", "n_boot"):
        assert key in doc
    assert "p_b_better" not in doc and "p = " in r.output and "better in" not in r.output
    assert set(doc["fields"]) == {"left_to_object", "right_to_object"}
    assert set(doc["fields"]["left_to_object"]) >= {"delta_ade_mm", "ci95_ade_mm"}
    assert doc["n_boot"] == 200


def _one_line_failure(args: list[str], *needles: str) -> None:
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2, r.output
    lines = [x for x in r.output.strip().splitlines() if x]
    assert len(lines) == 1 and "Traceback" not in r.output, r.output
    for needle in needles:
        assert needle in lines[0], r.output


def test_bad_input_is_one_line(pair: dict) -> None:
    few = pair["tmp"] / "few.npz"
    keep = slice(0, 30)
    write_predictions(
        few,
        pair["ids"][keep],
        {h: pair["pred"][h][keep] for h in HANDS},
        {h: pair["mask"][h][keep] for h in HANDS},
        {"made_by": "test"},
    )
    base = ["compare", str(pair["a"])]
    _one_line_failure([*base, str(few), "--labels", str(pair["labels"])], "different frames")
    _one_line_failure(
        [*base, str(pair["b"]), "--labels", str(pair["labels"]), "--by", "clip"], "no clip ids"
    )
    _one_line_failure(
        [*base, str(pair["b"]), "--labels", str(pair["labels"]), "--n-boot", "0"], "--n-boot"
    )
