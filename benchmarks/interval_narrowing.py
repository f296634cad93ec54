"""How much a paired interval narrows with twice the eval clips, measured on one table's runs.

Usage: python benchmarks/interval_narrowing.py --out OUT/science --labels OUT/science/split/eval.parquet
           A:B [A:B ...] [--halves 20] [--n-boot 2000]

For each pair (prediction stems under ``OUT/predictions/``, e.g.
``twoview_endpoints_mean:full_jssr_mean``), the paired per-clip error sums of
``show3d-kit compare`` (:func:`show3d_kit.evaluation.compare.paired_sums`), then the BCa
95 % interval of ΔADE = ADE(B) − ADE(A) over every clip, and over ``--halves`` random
halves of the clips (the same sums: what the same runs would have given on half the eval
split); printed: both widths and their ratio (all clips / half). With clips alike the
ratio is about 1/√2 = 0.71 (issue 23: the science split went from 10 to 20 eval clips).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import numpy as np

from show3d_kit.evaluation.compare import clip_ids_of, group_names, paired_sums
from show3d_kit.evaluation.paired_stats import PairedSums, bca_interval
from show3d_kit.evaluation.reference_labels import read_labels
from show3d_kit.submission.readers import read_any_predictions


def subset(sums: PairedSums, keep: np.ndarray) -> PairedSums:
    """The paired sums of the groups ``keep`` only."""
    return PairedSums(
        sums.groups[keep],
        {h: v[keep] for h, v in sums.error_sum_a_mm.items()},
        {h: v[keep] for h, v in sums.error_sum_b_mm.items()},
        {h: v[keep] for h, v in sums.num_joints.items()},
    )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("pairs", nargs="+", help="A:B, prediction stems under OUT/predictions/")
    ap.add_argument("--out", type=Path, required=True, help="the science table's folder")
    ap.add_argument("--labels", type=Path, required=True, help="its eval split")
    ap.add_argument("--halves", type=int, default=20)
    ap.add_argument("--n-boot", type=int, default=2000)
    args = ap.parse_args()
    labels = read_labels(args.labels)
    _, names = group_names(labels, None, clip_ids_of(args.labels, labels.sample_ids))
    rng = np.random.default_rng(0)
    for pair in args.pairs:
        a, b = pair.split(":")
        sums = paired_sums(
            read_any_predictions(args.out / "predictions" / f"{a}.npz"),
            read_any_predictions(args.out / "predictions" / f"{b}.npz"),
            labels,
            names,
        )
        hands = tuple(sums.num_joints)
        groups = len(sums.groups)
        lo, hi = bca_interval(sums, hands, args.n_boot, 0) or (np.nan, np.nan)
        widths = []
        for _ in range(args.halves):
            keep = np.sort(rng.choice(groups, groups // 2, replace=False))
            ci = bca_interval(subset(sums, keep), hands, args.n_boot, 0)
            if ci is not None:
                widths.append(ci[1] - ci[0])
        half = statistics.median(widths)
        print(
            f"{b} - {a}: {groups} clips [{lo:+.2f}, {hi:+.2f}], width {hi - lo:.2f} mm;"
            f" {groups // 2} clips: median width {half:.2f} mm"
            f" (p10-p90 {np.percentile(widths, 10):.2f}-{np.percentile(widths, 90):.2f},"
            f" {len(widths)} halves); ratio {(hi - lo) / half:.2f}"
        )


if __name__ == "__main__":
    main()
