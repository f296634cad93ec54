"""Benchmark: package 20,042 frames of the official test manifest; ratio against a json.dumps-per-line baseline.

Random predictions for every frame of test_manifest_5fps_202607.jsonl, written
as a .npz; times the kit's ``package`` (checks, repr numbers, deflate, report)
and a straightforward packager (json.dumps of each row's .tolist(), zipfile
with default deflate), and checks both zips hold the same rows.

    .venv/bin/python benchmarks/bench_package.py
"""

from __future__ import annotations

import json
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

from show3d_kit.submission.frames import read_frame_list
from show3d_kit.submission.jsonl import parse_rows
from show3d_kit.submission.package import package
from show3d_kit.submission.predfile import read_predictions, write_predictions

TEST_MANIFEST = (
    Path(__file__).resolve().parents[2]
    / "shared"
    / "show3d-official"
    / "test_manifest_5fps_202607.jsonl"
)


def straightforward(pred: Path, out: Path) -> None:
    p = read_predictions(pred)
    lines = []
    for i, sid in enumerate(p.sample_ids.tolist()):
        lines.append(
            json.dumps(
                {
                    "sample_id": sid,
                    "left_to_object": p.left_to_object_mm[i].tolist(),
                    "right_to_object": p.right_to_object_mm[i].tolist(),
                }
            )
        )
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("predictions.jsonl", "\n".join(lines) + "\n")


def main() -> None:
    ids = read_frame_list(TEST_MANIFEST).sample_ids
    rng = np.random.default_rng(0)
    n = len(ids)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_predictions(
            tmp / "p.npz",
            ids,
            {h: rng.normal(0, 60, (n, 21, 3)) for h in ("left", "right")},
            {h: np.ones(n, bool) for h in ("left", "right")},
            {"made_by": "bench"},
        )
        t = time.perf_counter()
        package(tmp / "p.npz", TEST_MANIFEST, tmp / "kit.zip")
        t_kit = time.perf_counter() - t
        t = time.perf_counter()
        straightforward(tmp / "p.npz", tmp / "base.zip")
        t_base = time.perf_counter() - t
        with zipfile.ZipFile(tmp / "kit.zip") as a, zipfile.ZipFile(tmp / "base.zip") as b:
            ra, rb = (
                parse_rows(a.read("predictions.jsonl"), "kit"),
                parse_rows(b.read("predictions.jsonl"), "base"),
            )
        assert ra.sample_ids.tolist() == rb.sample_ids.tolist()
        assert all(np.array_equal(ra.fields_mm[h], rb.fields_mm[h]) for h in ("left", "right"))
        print(
            f"{n} frames; kit package: {t_kit:.2f} s (goal < 5 s); json.dumps-per-line baseline: {t_base:.2f} s; "
            f"ratio {t_base / t_kit:.2f}x; zip {Path(tmp / 'kit.zip').stat().st_size / 1e6:.1f} MB"
        )


if __name__ == "__main__":
    main()
