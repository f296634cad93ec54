"""Extract: the frames each manifest row needs, from the videos into the frame store.

For every row, the target frame and its temporal neighbours (``window`` frames at
``stride``, clamped to the recording's calibrated frames) in both views. Each
video is decoded once, sequentially from its start (``grab`` for frames not
needed, ``retrieve`` for the rest), never by per-frame seeking, and stops after
the last needed frame. A recording already complete in the store is skipped
(resumable); ``shard=(i, n)`` takes every n-th recording so a cluster can split
the work; ``workers`` decodes recordings in parallel processes.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from tqdm import tqdm

from show3d_kit.atomic import atomic_path, write_text_atomic
from show3d_kit.constants import TEMPORAL_WINDOW, VIEWS
from show3d_kit.data.frame_store import FRAMES_FILE, STORE_META, StoreMeta, window_frames
from show3d_kit.data.mirror import RecordingPaths, read_calibration
from show3d_kit.data.schema import read_manifest
from show3d_kit.errors import KitError
from show3d_kit.ownership import claim_folder

DEFAULT_STRIDE = 6
DEFAULT_MAX_SIDE = 256


def store_size(width_px: int, height_px: int, max_side: int | None) -> tuple[int, int]:
    """The stored size: the native size scaled so its longer side is at most ``max_side``."""
    if not max_side or max(width_px, height_px) <= max_side:
        return width_px, height_px
    s = max_side / max(width_px, height_px)
    return max(1, round(width_px * s)), max(1, round(height_px * s))


def decode_frames(video: Path, wanted: list[int], size_px: tuple[int, int]) -> np.ndarray:
    """Decode ``wanted`` (sorted, unique) frames of ``video`` in one sequential pass: ``(n, H, W)`` uint8."""
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise KitError("video cannot be opened", path=video)
    out = np.empty((len(wanted), size_px[1], size_px[0]), dtype=np.uint8)
    try:
        pos = 0
        for i, f in enumerate(wanted):
            while pos < f:
                if not cap.grab():
                    raise KitError(
                        f"frame index {f} is past the end of the video ({pos} frames)", path=video
                    )
                pos += 1
            ok, frame = cap.read()
            if not ok:
                raise KitError(
                    f"frame index {f} is past the end of the video ({pos} frames)", path=video
                )
            pos += 1
            gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            if gray.shape[1] != size_px[0] or gray.shape[0] != size_px[1]:
                gray = cv2.resize(gray, size_px, interpolation=cv2.INTER_AREA)
            out[i] = gray
    finally:
        cap.release()
    return out


@dataclass(frozen=True)
class _Job:
    root: str
    store: str
    subject_id: str
    scene_id: str
    frames: tuple[int, ...]
    size_px: tuple[int, int]


def _extract_recording(job: _Job) -> int:
    paths = RecordingPaths(Path(job.root), job.subject_id, job.scene_id)
    folder = Path(job.store) / job.subject_id / job.scene_id
    folder.mkdir(parents=True, exist_ok=True)
    wanted = list(job.frames)
    for view in VIEWS:
        video = paths.video(view)
        if not video.is_file():
            raise KitError("video not found", path=video)
        frames = decode_frames(video, wanted, job.size_px)
        with atomic_path(folder / f"{view}.npy") as tmp:
            with open(tmp, "wb") as f:
                np.save(f, frames)
    write_text_atomic(folder / FRAMES_FILE, json.dumps(wanted))
    return len(wanted)


def _needed_frames(
    df: pd.DataFrame, root: Path, window: int, stride: int
) -> dict[tuple[str, str], tuple[int, ...]]:
    needed: dict[tuple[str, str], tuple[int, ...]] = {}
    for (subject, scene), group in df.groupby(["subject_id", "scene_id"], sort=True):
        calib = read_calibration(RecordingPaths(root, subject, scene).calibration(VIEWS[0]))
        lo, hi = min(calib.frames), max(calib.frames)
        frames: set[int] = set()
        for f in group["frame_index"].to_numpy():
            frames.update(min(max(g, lo), hi) for g in window_frames(int(f), window, stride))
        needed[(subject, scene)] = tuple(sorted(frames))
    return needed


def _complete(folder: Path, frames: tuple[int, ...]) -> bool:
    marker = folder / FRAMES_FILE
    if not marker.is_file() or not all((folder / f"{v}.npy").is_file() for v in VIEWS):
        return False
    try:
        return set(frames) <= set(json.loads(marker.read_text()))
    except json.JSONDecodeError:
        return False


def parse_shard(text: str) -> tuple[int, int]:
    """``"i/n"`` with ``0 <= i < n``."""
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise KitError(f"--shard {text!r}: expected i/n, e.g. 0/4") from None
    if not (n >= 1 and 0 <= i < n):
        raise KitError(f"--shard {text!r}: expected 0 <= i < n")
    return i, n


def extract(
    manifest: str | Path,
    store: str | Path,
    *,
    root: str | Path | None = None,
    window: int = TEMPORAL_WINDOW,
    stride: int = DEFAULT_STRIDE,
    max_side: int | None = DEFAULT_MAX_SIDE,
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    progress: bool = True,
) -> dict[str, int]:
    """Extract every frame that ``manifest``'s rows need into ``store``; returns counts."""
    df = read_manifest(manifest, ("raw", "clean", "train", "eval"))
    root = Path(root or df.attrs.get("mirror_root") or "")
    if not (root / "scenes").is_dir():
        raise KitError("mirror not found (pass --root MIRROR)", path=root)
    store = Path(store)
    first = df.iloc[0]
    src = (int(first["cam0_width_px"]), int(first["cam0_height_px"]))
    for cam in ("cam0", "cam1"):
        sizes = set(zip(df[f"{cam}_width_px"], df[f"{cam}_height_px"]))
        if len(sizes) != 1:
            raise KitError(
                f"recordings of several image sizes {sorted(sizes)} cannot share one store",
                path=manifest,
            )
    size = store_size(*src, max_side)
    meta = StoreMeta(size[0], size[1], src[0], src[1], stride, window)
    if (store / STORE_META).is_file():
        existing = StoreMeta.read(store)
        if existing != meta:
            raise KitError(
                f"store was made with {asdict(existing)}, not {asdict(meta)}", path=store
            )
    else:
        claim_folder(store, "extract")  # never a folder the kit did not make
        write_text_atomic(store / STORE_META, json.dumps(asdict(meta), indent=1))

    needed = _needed_frames(df, root, window, stride)
    keys = sorted(needed)[shard[0] :: shard[1]]
    todo = [k for k in keys if not _complete(store / k[0] / k[1], needed[k])]
    jobs = [_Job(str(root), str(store), s, sc, needed[(s, sc)], size) for s, sc in todo]
    done_frames = 0
    bar = tqdm(total=len(jobs), desc="extract", unit="rec", disable=not progress)
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=min(workers, os.cpu_count() or 1)) as pool:
            for n in pool.map(_extract_recording, jobs):
                done_frames += n
                bar.update()
    else:
        for job in jobs:
            done_frames += _extract_recording(job)
            bar.update()
    bar.close()
    return {
        "recordings": len(keys),
        "extracted": len(jobs),
        "skipped": len(keys) - len(jobs),
        "frames_per_view": done_frames,
    }
