"""Bytes per stored frame of each store format, and the official train set's projected store.

Usage: python benchmarks/bench_store_size.py --mirror FULLRES_MIRROR [--frames 24]
           [--noise-sigma 0] [--official /work/shared/show3d-official] [--sizes 512x512,640,0]

Decodes ``--frames`` frames of each view of the mirror's first recordings (render
one at the official size with ``show3d-kit synth --config`` and ``width_px = 1024``,
``height_px = 1280``), stores them at each of ``--sizes`` (``WxH`` exactly, or a longest
side: default the full-scale store of ``pipelines/store.toml``, 512x512; 640, the 512x640
store the kit kept before; 0, native) in every format, and prints bytes/frame, encode and
decode milliseconds per frame. The official projection: the 468 recordings of the train
manifest, each as long as the test manifest's recordings are on average (the train
manifest lists recordings, not frames), sampled at 10 fps (every 6th video frame;
the window neighbours at stride 6 fall on the same frames), both views.
``--noise-sigma`` adds Gaussian grey-level noise to the decoded frames before they
are stored: a stand-in for real sensor noise that a high-bitrate video keeps and the
synthetic mp4v videos smooth away (PNG's size depends on it most).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from show3d_kit.constants import STORE_FORMATS, VIDEO_FPS, VIEWS
from show3d_kit.data.extract import decode_frames
from show3d_kit.data.frame_codec import encode_frame
from show3d_kit.data.frame_store import store_size
from show3d_kit.data.official_mirror import RecordingPaths
from show3d_kit.data.store_settings import load_store_settings, parse_store_size

TRAIN_FPS = 10
#: The full-scale store's frame size (``pipelines/store.toml``), as ``--sizes`` writes it.
FULL_STORE_SIZE = load_store_settings("full").size_text
TEST_FPS = 5


def official_frames_per_view(official: Path) -> tuple[int, float]:
    """(train recordings, projected stored frames per view) from the official manifests."""
    train = [json.loads(line) for line in (official / "train_manifest_202607.jsonl").open()]
    test = [json.loads(line) for line in (official / "test_manifest_5fps_202607.jsonl").open()]
    per_rec = Counter((r["subject_id"], r["scene_id"]) for r in test)
    mean_test = sum(per_rec.values()) / len(per_rec)
    return len(train), len(train) * mean_test * TRAIN_FPS / TEST_FPS


def sample_frames(mirror: Path, n: int, size_px: tuple[int, int] | None) -> np.ndarray:
    """``n`` frames per view spread over the mirror's recordings' first seconds (10 fps grid)."""
    recs = sorted(p for p in (mirror / "scenes").glob("*/*") if p.is_dir())
    per = max(1, n // len(recs))
    out = []
    for rec in recs:
        paths = RecordingPaths(mirror, rec.parent.name, rec.name)
        for view in VIEWS:
            cap = cv2.VideoCapture(str(paths.video(view)))
            native = (
                int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
                int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            )
            cap.release()
            wanted = [VIDEO_FPS // TRAIN_FPS * k for k in range(per)]
            out.append(decode_frames(paths.video(view), wanted, size_px or native))
    return np.concatenate(out)


def measure(frames: np.ndarray, fmt: str) -> tuple[float, float, float, str]:
    """(bytes/frame, encode ms/frame, decode ms/frame, fidelity against the frames)."""
    if fmt == "npy":
        return float(frames[0].size), 0.0, 0.0, "exact"
    t0 = time.perf_counter()
    bufs = [encode_frame(f, fmt) for f in frames]
    t1 = time.perf_counter()
    back = np.stack([cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_GRAYSCALE) for b in bufs])
    t2 = time.perf_counter()
    diff = back.astype(np.float64) - frames
    mse = float(np.mean(diff**2))
    psnr = "inf" if mse == 0 else f"{10 * np.log10(255.0**2 / mse):.1f} dB"
    fidelity = "exact" if mse == 0 else f"PSNR {psnr}, max |diff| {int(np.abs(diff).max())}"
    n = len(frames)
    return (
        float(np.mean([len(b) for b in bufs])),
        1e3 * (t1 - t0) / n,
        1e3 * (t2 - t1) / n,
        fidelity,
    )


def png_levels(frames: np.ndarray) -> None:
    """Bytes/frame and encode ms of PNG at each zlib level (the store uses PNG_COMPRESSION)."""
    for level in (1, 3, 6, 9):
        t0 = time.perf_counter()
        sizes = [
            len(cv2.imencode(".png", f, [cv2.IMWRITE_PNG_COMPRESSION, level])[1]) for f in frames
        ]
        ms = 1e3 * (time.perf_counter() - t0) / len(frames)
        print(f"  png level {level}: {np.mean(sizes):10,.0f} bytes/frame, encode {ms:6.2f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--mirror", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--official", type=Path, default=Path("/work/shared/show3d-official"))
    ap.add_argument("--noise-sigma", type=float, default=0.0)
    ap.add_argument("--sizes", default=f"{FULL_STORE_SIZE},640,0")
    args = ap.parse_args()
    n_train, frames_per_view = official_frames_per_view(args.official)
    print(f"extra noise: sigma {args.noise_sigma} grey levels")
    print(
        f"official train set: {n_train} recordings x {frames_per_view / n_train:.1f} frames "
        f"(10 fps, mean test-recording length) = {frames_per_view:,.0f} frames per view, 2 views"
    )
    print(f"{'store':>8} {'size':>9} {'format':>6} {'bytes/frame':>12} {'ratio':>6} "
          f"{'enc ms':>7} {'dec ms':>7} {'official GB':>12}")  # fmt: skip
    native = sample_frames(args.mirror, 1, None).shape[1:][::-1]
    for label in args.sizes.split(","):
        max_side, size_px = parse_store_size(label)
        size = store_size(native[0], native[1], max_side or None, size_px)
        frames = sample_frames(args.mirror, args.frames, size)
        if args.noise_sigma > 0:
            noise = np.random.default_rng(0).normal(0.0, args.noise_sigma, frames.shape)
            frames = np.clip(frames + noise, 0, 255).round().astype(np.uint8)
        for fmt in STORE_FORMATS:
            b, enc, dec, fidelity = measure(frames, fmt)
            gb = b * frames_per_view * len(VIEWS) / 1e9
            print(
                f"{label if label != '0' else 'native':>8} {size[0]}x{size[1]:<4} {fmt:>6} {b:12,.0f} "
                f"{b / frames[0].size:6.3f} {enc:7.2f} {dec:7.2f} {gb:12.1f}  {fidelity}"
            )
        if label == FULL_STORE_SIZE:
            png_levels(frames)


if __name__ == "__main__":
    main()
