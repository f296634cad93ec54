"""Extraction throughput against decode-only throughput of the same videos.

Usage: python benchmarks/bench_extract.py --manifest raw.parquet [--root MIRROR] [--max-side 256]
           [--repeats 3]

Decode-only: every video of the manifest's recordings read sequentially with
OpenCV up to the last frame extract needs, nothing kept. Extract: the real
stage into a temporary store (decode, grayscale, resize, write). Prints frames
per second of both and the ratio extract / decode-only (goal: at least 0.8x).

Then OpenCV against PyAV on the frames extract keeps (the same frames of the same
videos, in ``--repeats`` rounds side by side; the median of the per-round ratios): OpenCV's ``grab``/``read`` with
``BGR2GRAY`` (extract's :func:`decode_frames`, the official starter kit's way),
PyAV's ``to_ndarray(format="gray")`` (the Y plane through swscale), PyAV's raw Y
plane (no conversion at all), and PyAV to BGR then ``BGR2GRAY`` (OpenCV's pixels);
PyAV's frame indices are checked against the timestamps. Prints frames/s, the ratio to OpenCV and the largest pixel difference.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import av
import cv2
import numpy as np

from show3d_kit.constants import VIEWS
from show3d_kit.data.extract import ExtractRequest, decode_frames, extract
from show3d_kit.data.frame_store import FRAMES_FILE, store_size
from show3d_kit.data.official_mirror import RecordingPaths
from show3d_kit.data.schema import read_manifest


def _y_plane(frame: av.VideoFrame) -> np.ndarray:
    """The luma plane as stored (limited range for most videos), without swscale."""
    plane = frame.planes[0]
    rows = np.frombuffer(plane, np.uint8).reshape(plane.height, plane.line_size)
    return rows[:, : frame.width]


def decode_pyav(video: Path, wanted: list[int], size_px: tuple[int, int], how: str) -> np.ndarray:
    """``wanted`` frames by PyAV in one pass: ``how`` is "gray" (swscale to gray),
    "plane" (the raw Y plane) or "bgr" (BGR then OpenCV's BGR2GRAY)."""
    out = np.empty((len(wanted), size_px[1], size_px[0]), dtype=np.uint8)
    with av.open(str(video)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        fps = float(stream.average_rate)
        i = 0
        for pos, frame in enumerate(container.decode(stream)):
            if frame.time is not None and round(frame.time * fps) != pos:
                raise RuntimeError(f"{video}: decoded frame {pos} has timestamp {frame.time}")
            if pos != wanted[i]:
                continue
            if how == "gray":
                img = frame.to_ndarray(format="gray")
            elif how == "plane":
                img = np.ascontiguousarray(_y_plane(frame))
            else:
                img = cv2.cvtColor(frame.to_ndarray(format="bgr24"), cv2.COLOR_BGR2GRAY)
            if img.shape != (size_px[1], size_px[0]):
                img = cv2.resize(img, size_px, interpolation=cv2.INTER_AREA)
            out[i] = img
            i += 1
            if i == len(wanted):
                break
    return out


def compare_backends(
    videos: list[tuple[Path, list[int]]], size_px: tuple[int, int], repeats: int
) -> None:
    """OpenCV against PyAV on the same frames: best-of-``repeats`` frames/s and pixel differences."""
    backends = {
        "opencv grab/read + BGR2GRAY": lambda v, w: decode_frames(v, w, size_px),
        "pyav to_ndarray(gray)": lambda v, w: decode_pyav(v, w, size_px, "gray"),
        "pyav raw Y plane": lambda v, w: decode_pyav(v, w, size_px, "plane"),
        "pyav bgr24 + BGR2GRAY": lambda v, w: decode_pyav(v, w, size_px, "bgr"),
    }
    times: dict[str, list[float]] = {name: [] for name in backends}
    cpu: dict[str, list[float]] = {name: [] for name in backends}
    frames: dict[str, list[np.ndarray]] = {}
    for _ in range(repeats):  # rounds: every backend once, side by side
        for name, fn in backends.items():
            t0, c0 = time.perf_counter(), time.process_time()
            frames[name] = [fn(v, w) for v, w in videos]
            times[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    n = sum(len(w) for _, w in videos)
    ref_name = next(iter(backends))
    ref = np.concatenate(frames[ref_name])
    print(f"backends on the {n} kept frames, {size_px[0]}x{size_px[1]}, {repeats} rounds:")
    for name in backends:
        diff = np.abs(np.concatenate(frames[name]).astype(int) - ref)
        ratios = np.array(times[ref_name]) / np.array(times[name])
        print(
            f"  {name:28s} {n / min(times[name]):8,.0f} frames/s (best)  speed vs opencv: median "
            f"{np.median(ratios):5.2f}x [{ratios.min():.2f}-{ratios.max():.2f}]  "
            f"max |diff| {diff.max()} (mean {diff.mean():.3f})  CPU "
            f"{1e3 * np.median(cpu[name]) / n:.2f} ms/frame (all threads)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--manifest", type=Path, required=True)
    ap.add_argument("--root", type=Path)
    ap.add_argument("--max-side", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    df = read_manifest(args.manifest, ("raw", "clean", "train", "eval"))
    root = Path(args.root or df.attrs["mirror_root"])

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        extract(
            ExtractRequest(args.manifest, Path(tmp) / "store", root=root, max_side=args.max_side),
            progress=False,
        )
        t_extract = time.perf_counter() - t0
        kept = {}
        for folder in (Path(tmp) / "store").glob("*/*"):
            kept[(folder.parent.name, folder.name)] = json.loads((folder / FRAMES_FILE).read_text())
        last = {k: max(v) for k, v in kept.items()}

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
    first = df.iloc[0]
    size = store_size(
        int(first["cam0_width_px"]), int(first["cam0_height_px"]), args.max_side or None
    )
    videos = [
        (RecordingPaths(root, s, sc).video(v), sorted(frames))
        for (s, sc), frames in sorted(kept.items())
        for v in VIEWS
    ]
    compare_backends(videos, size, args.repeats)


if __name__ == "__main__":
    main()
