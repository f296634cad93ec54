"""Benchmark: the bootstrap of ``show3d-kit compare`` (group sums and a multinomial count
matrix) against a straightforward per-resample loop over resampled target indices.

A synthetic paired problem: ``--targets`` hands with 21 joint errors for A and B, in
``--groups`` groups (clips). Both methods draw ``--n-boot`` resamples of the groups; the loop
recomputes each resample's ADE from its targets' errors. Checks that the two agree on the
interval computed from the same group draws (to 1e-9 mm), and prints the times and the ratio.

    .venv/bin/python benchmarks/bench_compare.py [--targets N] [--groups G] [--n-boot B]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from show3d_kit.evaluation.compare import PairedSums, bootstrap, bootstrap_counts
from show3d_kit.evaluation.metrics import field_sums


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--targets", type=int, default=12_000)
    ap.add_argument("--groups", type=int, default=60)
    ap.add_argument("--n-boot", type=int, default=2000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    group = rng.integers(0, args.groups, args.targets)
    err_a = np.abs(rng.normal(30, 10, (args.targets, 21)))
    err_b = err_a + rng.normal(-1, 3, (args.targets, 21))

    t = time.perf_counter()
    sa, sb = (
        field_sums(err_a, group, None, args.groups),
        field_sums(err_b, group, None, args.groups),
    )
    sums = PairedSums(
        np.arange(args.groups).astype(str),
        {"left": sa.error_sum_mm, "right": sa.error_sum_mm},
        {"left": sb.error_sum_mm, "right": sb.error_sum_mm},
        {"left": sa.num_joints.astype(float), "right": sa.num_joints.astype(float)},
    )
    fast = bootstrap(sums, args.n_boot, seed=0, method="percentile")  # the count-matrix draws
    t_fast = time.perf_counter() - t

    t = time.perf_counter()
    counts = bootstrap_counts(args.groups, args.n_boot, seed=0).astype(int)
    members = [np.flatnonzero(group == g) for g in range(args.groups)]
    deltas = np.empty(args.n_boot)
    for i, row in enumerate(counts):
        idx = np.concatenate([np.tile(members[g], c) for g, c in enumerate(row) if c])
        deltas[i] = err_b[idx].mean() - err_a[idx].mean()
    lo, hi = np.quantile(deltas, [0.025, 0.975])
    t_loop = time.perf_counter() - t

    ci = fast["fields"]["left_to_object"]["ci95_ade_mm"]
    assert abs(ci[0] - lo) < 1e-9 and abs(ci[1] - hi) < 1e-9, (ci, lo, hi)
    print(
        f"{args.targets} targets, {args.groups} groups, {args.n_boot} resamples: "
        f"compare's bootstrap {t_fast * 1000:.1f} ms (both fields), per-resample loop {t_loop * 1000:.1f} ms "
        f"(one field); ratio {t_loop / t_fast:.1f}x; intervals agree: [{lo:+.4f}, {hi:+.4f}] mm"
    )


if __name__ == "__main__":
    main()
