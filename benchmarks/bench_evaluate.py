"""Benchmark: evaluate 20,042 frames (predictions.jsonl vs labels.jsonl) against a straightforward evaluator.

Generates the files in a temporary folder: the sample ids of the official test
manifest, random fields (numbers written by ``repr``, full float64 precision, as
``labels`` and ``package`` write them), about 80 % of hands with a target and
95 % predicted. Runs the kit's ``evaluate`` (bulk parse) and a plain per-line
``json.loads`` + numpy loop on the same files, checks they agree to 1e-6, and
prints the times and the ratio. Also times .npz + parquet-free labels paths.

    .venv/bin/python benchmarks/bench_evaluate.py [--frames N] [--repeat R]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from show3d_kit.evaluation.evaluate import evaluate
from show3d_kit.submission.frames import read_frame_list
from show3d_kit.submission.jsonl import write_rows
from show3d_kit.submission.predfile import write_predictions

TEST_MANIFEST = (
    Path(__file__).resolve().parents[2]
    / "shared"
    / "show3d-official"
    / "test_manifest_5fps_202607.jsonl"
)
KEYS = ("left_to_object", "right_to_object")


def straightforward(pred_path: Path, labels_path: Path) -> dict:
    """The baseline: json.loads a line at a time, numpy per frame."""
    labels = {}
    with open(labels_path) as fh:
        for line in fh:
            d = json.loads(line)
            labels[d["sample_id"]] = {
                k: None if d.get(k) is None else np.asarray(d[k], dtype=np.float64) for k in KEYS
            }
    sums = {
        k: [0.0, 0, 0, 0, 0, 0, 0] for k in KEYS
    }  # err, joints, <=10, <=50, <=100, predicted, targets
    for k in KEYS:
        sums[k][6] = sum(1 for v in labels.values() if v[k] is not None)
    with open(pred_path) as fh:
        for line in fh:
            d = json.loads(line)
            lab = labels[d["sample_id"]]
            for k in KEYS:
                if lab[k] is None or d.get(k) is None:
                    continue
                p = np.asarray(d[k], dtype=np.float64)
                if p.shape != (21, 3) or not np.isfinite(p).all():
                    raise ValueError("bad field")
                e = np.linalg.norm(p - lab[k], axis=1)
                s = sums[k]
                s[0] += e.sum()
                s[1] += e.size
                s[2] += int((e <= 10).sum())
                s[3] += int((e <= 50).sum())
                s[4] += int((e <= 100).sum())
                s[5] += 1
    return {
        k: {
            "ade_mm": s[0] / s[1],
            "acc@10mm": s[2] / s[1],
            "acc@50mm": s[3] / s[1],
            "acc@100mm": s[4] / s[1],
            "recall": s[5] / s[6],
        }
        for k, s in sums.items()
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=0, help="use the first N frames (0: all 20,042)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    ids = read_frame_list(TEST_MANIFEST).sample_ids
    if args.frames:
        ids = ids[: args.frames]
    n = len(ids)
    rng = np.random.default_rng(0)
    gt = {h: rng.normal(0, 80, (n, 21, 3)) for h in ("left", "right")}
    has = {h: rng.random(n) < 0.8 for h in gt}
    pred = {h: gt[h] + rng.normal(0, 30, (n, 21, 3)) for h in gt}
    mask = {h: rng.random(n) < 0.95 for h in gt}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        keep = has["left"] | has["right"]
        write_rows(
            tmp / "labels.jsonl",
            ids[keep],
            {h: gt[h][keep] for h in gt},
            {h: has[h][keep] for h in gt},
        )
        write_rows(
            tmp / "predictions.jsonl",
            ids[keep],
            {h: pred[h][keep] for h in gt},
            {h: mask[h][keep] for h in gt},
        )
        write_predictions(
            tmp / "p.npz",
            ids[keep],
            {h: pred[h][keep] for h in gt},
            {h: mask[h][keep] for h in gt},
            {"made_by": "bench"},
        )
        mb = sum((tmp / f).stat().st_size for f in ("labels.jsonl", "predictions.jsonl")) / 1e6
        print(f"{int(keep.sum())} frames, {mb:.1f} MB of JSON lines")

        def best(fn) -> tuple[float, object]:
            times, out = [], None
            for _ in range(args.repeat):
                t = time.perf_counter()
                out = fn()
                times.append(time.perf_counter() - t)
            return min(times), out

        t_kit, res = best(lambda: evaluate(tmp / "predictions.jsonl", tmp / "labels.jsonl", by=()))
        t_base, ref = best(lambda: straightforward(tmp / "predictions.jsonl", tmp / "labels.jsonl"))
        t_full, _ = best(lambda: evaluate(tmp / "predictions.jsonl", tmp / "labels.jsonl"))
        t_npz, res_npz = best(lambda: evaluate(tmp / "p.npz", tmp / "labels.jsonl", by=()))
        worst = max(abs(res["fields"][k][m] - v) for k, d in ref.items() for m, v in d.items())
        worst_npz = max(
            abs(res_npz["fields"][k][m] - v) for k, d in ref.items() for m, v in d.items()
        )
        assert worst < 1e-6 and worst_npz < 1e-6, (worst, worst_npz)
        print(f"straightforward json.loads + numpy loop: {t_base:.3f} s")
        print(
            f"kit evaluate (jsonl vs jsonl, no breakdowns): {t_kit:.3f} s  -> ratio {t_base / t_kit:.1f}x"
        )
        print(
            f"kit evaluate (jsonl vs jsonl, with breakdowns + ACC): {t_full:.3f} s -> ratio {t_base / t_full:.1f}x"
        )
        print(f"kit evaluate (npz vs jsonl): {t_npz:.3f} s")
        print(f"largest metric difference: {worst:.2e} (jsonl), {worst_npz:.2e} (npz)")


if __name__ == "__main__":
    main()
