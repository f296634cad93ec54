"""Paired comparison of two prediction files with a bootstrap over groups (``show3d-kit compare``).

ΔADE = ADE(B) − ADE(A) in mm, per field and for the mean over the two fields,
on the targets *both* files score: per hand, the labelled targets that A and B
both predict. Both files are first scored by :func:`show3d_kit.evaluation.evaluate.score`
(same matching rules: a frame outside the labels is an error unless the
manifest knows it), and the per-joint errors come from
:func:`show3d_kit.evaluation.metrics.joint_errors_mm`, summed per group by
:func:`show3d_kit.evaluation.metrics.field_sums`: the ADE of a resample is the
official formula (error sum / joint count) on its groups' sums.

The 95 % interval is the BCa interval (``scipy.stats.bootstrap``, ``n_boot``
resamples, paired over the groups: recordings, clips or subjects): each resample's ADE is
the pooled formula on its groups' (error sum, joint count). BCa corrects the percentile
interval's bias and skew, which matter with few groups (10 held-out clips); where every
resample gives the same value (``compare A A``) the interval is ``[Δ, Δ]``.
``p_value`` is the two-sided sign-flip permutation test over groups
(:func:`show3d_kit.evaluation.paired_stats.sign_flip_p_value`): exact (all ``2^G`` flips) up to ``EXACT_FLIPS_MAX_GROUPS`` = 16
groups, else ``SAMPLED_FLIPS`` = 20,000 random flips seeded by ``seed``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from show3d_kit.constants import FIELD_KEYS, HANDS
from show3d_kit.errors import KitError
from show3d_kit.evaluation.evaluate import score
from show3d_kit.evaluation.metrics import field_sums, joint_errors_mm
from show3d_kit.evaluation.paired_stats import (
    CI_LEVEL,
    CI_METHODS,
    PairedSums,
    bca_interval,
    bootstrap_counts,
    nanmean_rows,
    percentile_interval,
    pooled_ade,
    sign_flip_p_value,
)
from show3d_kit.evaluation.reference_labels import LabelSet, read_labels
from show3d_kit.submission.predfile import Predictions

#: What a bootstrap resample draws.
GROUPINGS: tuple[str, ...] = ("recording", "clip", "subject")
DEFAULT_N_BOOT = 2000


def clip_ids_of(labels_path: str | Path, sample_ids: np.ndarray) -> np.ndarray | None:
    """The ``clip_id`` of each label row when the labels are a split parquet that has them."""
    path = Path(labels_path)
    if path.suffix.lower() != ".parquet":
        return None
    import pyarrow.parquet as pq

    if "clip_id" not in pq.read_schema(path).names:
        return None
    table = pq.read_table(path, columns=["sample_id", "clip_id"]).to_pandas()
    clip_of = pd.Series(
        table["clip_id"].astype(str).to_numpy(), index=table["sample_id"].astype(str)
    )
    return clip_of.reindex(sample_ids.astype(str)).to_numpy().astype(str)


def group_names(
    labels: LabelSet, by: str | None, clip_ids: np.ndarray | None
) -> tuple[str, np.ndarray]:
    """``(grouping, name of each label row)``; ``by=None``: clips when the labels carry them, else recordings."""
    if by is None:
        by = "clip" if clip_ids is not None else "recording"
    if by not in GROUPINGS:
        raise KitError(f"--by {by!r}: expected one of {', '.join(GROUPINGS)}")
    if by == "clip":
        if clip_ids is None:
            raise KitError(
                "--by clip: these labels carry no clip ids (use a split's train/eval parquet, or --by recording)",
                path=labels.path,
            )
        return by, clip_ids
    if by == "subject":
        return by, labels.subject_ids.astype(str)
    return by, np.char.add(
        np.char.add(labels.subject_ids.astype(str), "/"), labels.scene_ids.astype(str)
    )


def check_same_frames(a: Predictions, b: Predictions, name_a: str, name_b: str) -> None:
    """A and B must hold the same frames (in any order)."""
    only_a = np.setdiff1d(a.sample_ids, b.sample_ids)
    only_b = np.setdiff1d(b.sample_ids, a.sample_ids)
    if only_a.size or only_b.size:
        example = str(only_a[0]) if only_a.size else str(only_b[0])
        raise KitError(
            f"{name_a} and {name_b} hold different frames: {only_a.size} only in A, {only_b.size} only in B "
            f"(e.g. {example!r}); compare predictions of the same manifest"
        )


def _aligned(preds: Predictions, labels: LabelSet, hand: str) -> tuple[np.ndarray, np.ndarray]:
    """``(field (N,21,3), predicted (N,))`` of ``preds`` on the label rows (NaN / False where absent)."""
    rows = pd.Index(preds.sample_ids).get_indexer(labels.sample_ids)
    have = rows >= 0
    field = np.full((len(labels), *preds.field(hand).shape[1:]), np.nan)
    mask = np.zeros(len(labels), dtype=bool)
    field[have] = preds.field(hand)[rows[have]]
    mask[have] = preds.predicted(hand)[rows[have]]
    return field, mask


def predicted_targets(preds: Predictions, labels: LabelSet, hand: str) -> np.ndarray:
    """``(N_labels,)`` bool: the label rows where ``hand`` has a target that ``preds`` predicts."""
    return labels.has_target[hand] & _aligned(preds, labels, hand)[1]


def group_error_sums(
    preds: Predictions,
    labels: LabelSet,
    hand: str,
    codes: np.ndarray,
    num_groups: int,
    on: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``(error sum mm, joint count)`` per group, each ``(num_groups,)``, of ``hand`` over the
    label rows ``on`` (predicted targets; ``codes``: each label row's group). The one source of
    the group sums of a paired bootstrap: :func:`paired_sums` here, and the leaderboard's
    stored sums (show3d_kit/leaderboard/), which give the same numbers for the same targets."""
    field, _ = _aligned(preds, labels, hand)
    errors = joint_errors_mm(field[on], labels.fields_mm[hand][on])
    sums = field_sums(errors, codes[on], None, num_groups)
    return sums.error_sum_mm, sums.num_joints.astype(np.float64)


def paired_sums(a: Predictions, b: Predictions, labels: LabelSet, names: np.ndarray) -> PairedSums:
    """Error sums of A and B per group (``names`` per label row) on the targets both predict."""
    groups, codes = np.unique(names.astype(str), return_inverse=True)
    sa: dict[str, np.ndarray] = {}
    sb: dict[str, np.ndarray] = {}
    nj: dict[str, np.ndarray] = {}
    for hand in HANDS:
        common = predicted_targets(a, labels, hand) & predicted_targets(b, labels, hand)
        sa[hand], nj[hand] = group_error_sums(a, labels, hand, codes, len(groups), common)
        sb[hand], _ = group_error_sums(b, labels, hand, codes, len(groups), common)
    return PairedSums(groups, sa, sb, nj)


def bootstrap(sums: PairedSums, n_boot: int, seed: int, method: str = "BCa") -> dict[str, Any]:
    """Point estimates, intervals (``method``: "BCa", the default, or "percentile") and the
    sign-flip ``p_value`` of ΔADE from the group sums."""
    if n_boot < 1:
        raise KitError(f"--n-boot must be at least 1, got {n_boot}")
    if method not in CI_METHODS:
        raise KitError(f"interval method {method!r}: expected one of {', '.join(CI_METHODS)}")
    counts = bootstrap_counts(len(sums.groups), n_boot, seed) if method == "percentile" else None
    fields: dict[str, Any] = {}
    point_deltas, draw_deltas, ade_a, ade_b = [], [], [], []
    for hand in HANDS:
        joints = sums.num_joints[hand]
        a_hat = pooled_ade(np.array([sums.error_sum_a_mm[hand].sum()]), np.array([joints.sum()]))[0]
        b_hat = pooled_ade(np.array([sums.error_sum_b_mm[hand].sum()]), np.array([joints.sum()]))[0]
        delta = b_hat - a_hat
        ci = None
        if counts is not None:
            boot_joints = counts @ joints
            draws = pooled_ade(counts @ sums.error_sum_b_mm[hand], boot_joints) - pooled_ade(
                counts @ sums.error_sum_a_mm[hand], boot_joints
            )
            draw_deltas.append(draws)
            ci = percentile_interval(draws) if np.isfinite(delta) else None
        elif np.isfinite(delta):
            ci = bca_interval(sums, (hand,), n_boot, seed)
        p_hand, _, _ = sign_flip_p_value(sums, (hand,), seed)
        point_deltas.append(np.array([delta]))
        ade_a.append(np.array([a_hat]))
        ade_b.append(np.array([b_hat]))
        fields[FIELD_KEYS[hand]] = {
            "delta_ade_mm": None if not np.isfinite(delta) else float(delta),
            "ci95_ade_mm": ci,
            "p_value": p_hand if np.isfinite(delta) else None,
            "ade_a_mm": None if not np.isfinite(a_hat) else float(a_hat),
            "ade_b_mm": None if not np.isfinite(b_hat) else float(b_hat),
            "num_common_targets": int(joints.sum() // 21),
        }
    mean_delta = float(nanmean_rows(point_deltas)[0])
    if not np.isfinite(mean_delta):
        raise KitError(
            "A and B score no common target (no hand predicted by both on a labelled frame)"
        )
    if counts is not None:
        mean_ci = percentile_interval(nanmean_rows(draw_deltas))
    else:
        mean_ci = bca_interval(sums, HANDS, n_boot, seed)
    p, flips, exact = sign_flip_p_value(sums, HANDS, seed)
    return {
        "delta_mean_ade_mm": mean_delta,
        "ci95_mean_ade_mm": mean_ci,
        "ci_method": method,
        "p_value": p,
        "permutation": {"test": "sign-flip over groups, two-sided", "flips": flips, "exact": exact},
        "mean_ade_a_mm": float(nanmean_rows(ade_a)[0]),
        "mean_ade_b_mm": float(nanmean_rows(ade_b)[0]),
        "fields": fields,
    }


def compare_predictions(
    a: Predictions,
    b: Predictions,
    labels: LabelSet,
    *,
    by: str | None = None,
    clip_ids: np.ndarray | None = None,
    n_boot: int = DEFAULT_N_BOOT,
    seed: int = 0,
    known_ids: np.ndarray | None = None,
    names: tuple[str, str] = ("A", "B"),
) -> dict[str, Any]:
    """The paired comparison of loaded predictions (the keys: ``docs/science.md``, "compare")."""
    if n_boot < 1:
        raise KitError(f"--n-boot must be at least 1, got {n_boot}")
    check_same_frames(a, b, names[0], names[1])
    grouping, group_of_row = group_names(labels, by, clip_ids)
    # The official matching rules (and their errors) for each file.
    score(a, labels, by=(), known_ids=known_ids, pred_name=names[0])
    score(b, labels, by=(), known_ids=known_ids, pred_name=names[1])
    sums = paired_sums(a, b, labels, group_of_row)
    result = bootstrap(sums, n_boot, seed)
    used = np.zeros(len(sums.groups), dtype=bool)
    for hand in HANDS:
        used |= sums.num_joints[hand] > 0
    return {
        "a": names[0],
        "b": names[1],
        "labels": labels.path,
        "by": grouping,
        "groups": int(used.sum()),
        "n_boot": int(n_boot),
        "seed": int(seed),
        "ci_level": CI_LEVEL,
        **result,
    }


def compare(
    path_a: str | Path,
    path_b: str | Path,
    labels_path: str | Path,
    *,
    manifest: str | Path | None = None,
    by: str | None = None,
    n_boot: int = DEFAULT_N_BOOT,
    seed: int = 0,
) -> dict[str, Any]:
    """:func:`compare_predictions` of two files (anything ``evaluate`` reads)."""
    from show3d_kit.submission.frames import read_frame_list
    from show3d_kit.submission.readers import read_any_predictions

    if n_boot < 1:
        raise KitError(f"--n-boot must be at least 1, got {n_boot}")
    if by is not None and by not in GROUPINGS:
        raise KitError(f"--by {by!r}: expected one of {', '.join(GROUPINGS)}")
    labels = read_labels(labels_path)
    clips = clip_ids_of(labels_path, labels.sample_ids)
    known = labels.sample_ids
    if manifest is not None:
        known = np.concatenate([known, read_frame_list(manifest).sample_ids])
    return compare_predictions(
        read_any_predictions(path_a),
        read_any_predictions(path_b),
        labels,
        by=by,
        clip_ids=clips,
        n_boot=n_boot,
        seed=seed,
        known_ids=known,
        names=(str(path_a), str(path_b)),
    )


def _f(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:+.{digits}f}"


def _ci(ci: list[float] | None) -> str:
    return "-" if ci is None else f"[{ci[0]:+.3f}, {ci[1]:+.3f}]"


def format_comparison(result: dict[str, Any]) -> str:
    """A few lines for the terminal."""
    lines = [
        f"A: {result['a']}",
        f"B: {result['b']}",
        f"ΔADE = ADE(B) - ADE(A), mm; 95 % {result['ci_method']} CI by bootstrap over "
        f"{result['groups']} {result['by']}s ({result['n_boot']} draws, seed {result['seed']})",
        "",
        f"{'field':<18}{'ADE A':>9}{'ADE B':>9}{'ΔADE':>9}  95 % CI",
    ]
    for key, f in result["fields"].items():
        a = "-" if f["ade_a_mm"] is None else f"{f['ade_a_mm']:.3f}"
        b = "-" if f["ade_b_mm"] is None else f"{f['ade_b_mm']:.3f}"
        lines.append(f"{key:<18}{a:>9}{b:>9}{_f(f['delta_ade_mm']):>9}  {_ci(f['ci95_ade_mm'])}")
    lines.append(
        f"{'mean':<18}{result['mean_ade_a_mm']:>9.3f}{result['mean_ade_b_mm']:>9.3f}"
        f"{_f(result['delta_mean_ade_mm']):>9}  {_ci(result['ci95_mean_ade_mm'])}"
    )
    p = result["p_value"]
    perm = result["permutation"]
    how = "exact" if perm["exact"] else "sampled"
    lines += [
        "",
        f"p = {'-' if p is None else f'{p:.4f}'} (two-sided sign-flip test over the "
        f"{result['groups']} {result['by']}s, {perm['flips']} flips, {how})",
    ]
    return "\n".join(lines) + "\n"
