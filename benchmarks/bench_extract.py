"""Extraction throughput against decode-only throughput of the same videos.

Usage: python benchmarks/bench_extract.py --manifest raw.parquet [--root MIRROR] [--max-side 256]

Decode-only: every video of the manifest's recordings read sequentially with
OpenCV up to the last frame extract needs, nothing kept. Extract: the real
stage into a temporary store (decode, grayscale, resize, write). Prints frames
per second of both and the ratio extract / decode-only (goal: at least 0.8x).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import cv2

from show3d_kit.constants import VIEWS
from show3d_kit.data.extract import extract
from show3d_kit.data.frame_store import FRAMES_FILE
from show3d_kit.data.mirror import RecordingPaths
from show3d_kit.data.schema import read_manifest


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--manifest", type=Path, required=True)
    ap.add_argument("--root", type=Path)
    ap.add_argument("--max-side", type=int, default=256)
    args = ap.parse_args()
    df = read_manifest(args.manifest, ("raw", "clean", "train", "eval"))
    root = Path(args.root or df.attrs["mirror_root"])

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        extract(
            args.manifest, Path(tmp) / "store", root=root, max_side=args.max_side, progress=False
        )
        t_extract = time.perf_counter() - t0
        last = {}
        for folder in (Path(tmp) / "store").glob("*/*"):
            last[(folder.parent.name, folder.name)] = max(
                json.loads((folder / FRAMES_FILE).read_text())
            )

    decoded = 0
    t0 = time.perf_counter()
    for (subject, scene), last_frame in sorted(last.items()):
        for view in VIEWS:
            cap = cv2.VideoCapture(str(RecordingPaths(root, subject, scene).video(view)))
            for _ in range(last_frame + 1):
                ok, _frame = cap.read()
                if not ok:
                    break
                decoded += 1
            cap.release()
    t_decode = time.perf_counter() - t0

    print(f"video frames decoded  {decoded}")
    print(f"decode only           {decoded / t_decode:,.0f} frames/s ({t_decode:.2f} s)")
    print(f"extract               {decoded / t_extract:,.0f} frames/s ({t_extract:.2f} s)")
    print(f"throughput ratio      {t_decode / t_extract:.2f}x (goal >= 0.8x)")


if __name__ == "__main__":
    main()
