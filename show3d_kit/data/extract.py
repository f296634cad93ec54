"""Extract: the frames each manifest row needs, from the videos into the frame store.

For every row, the target frame and its temporal neighbours (``window`` frames at
``stride``, clamped to the recording's calibrated frames) in both views. Each
video is decoded once, sequentially from its start (``grab`` for frames not
needed, ``retrieve`` for the rest), never by per-frame seeking, and stops after
the last needed frame. A recording already complete and consistent in the store
is skipped (resumable); one whose views disagree with its ``frames.json`` is redone.
``shard=(i, n)`` takes every n-th recording so a cluster can split the work;
``workers`` decodes recordings in parallel processes.

A recording is written whole into a temporary sibling folder
(``.<scene>.*.extract-tmp``) and swapped in with two renames (the old version
aside, the new one in): a failed or killed extraction leaves the previous complete
version, or none, never a mix. Leftovers of a kill are removed by the next run.
Before writing, the store's projected size is announced and checked against the
free space of its disk (a read-only disk is said to be one, not to be full).

Two writers of one store at once (two runs, or shards of a cluster) are safe: a
recording is written under its lock (:mod:`show3d_kit.data.store_lock`, so shards
still run side by side); a second writer of the same recording waits for it, then
finds it done (or redoes only what it lacks), and only a recording's lock holder
removes its leftovers. ``store.json`` is checked and written under a lock too. Settings arrive as one :class:`ExtractRequest`.
"""

from __future__ import annotations

import json
import logging
import os
import re
import secrets
import shutil
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from show3d_kit import strict_json
from show3d_kit.atomic import write_json
from show3d_kit.constants import TEMPORAL_WINDOW, VIEWS, WINDOW_STRIDE_FRAMES
from show3d_kit.data.frame_codec import STORE_FORMATS, encode_frame, write_view
from show3d_kit.data.frame_store import (
    FRAMES_FILE,
    STORE_META,
    StoreMeta,
    recording_problem,
    store_size,
    window_frames,
)
from show3d_kit.data.official_mirror import RecordingPaths, read_calibration
from show3d_kit.data.schema import read_manifest
from show3d_kit.data.store_lock import SETTINGS_SLOT, locked, recording_slot
from show3d_kit.durable import replace_durably
from show3d_kit.errors import KitError
from show3d_kit.ownership import claim_folder
from show3d_kit.progress import progress_bar

log = logging.getLogger(__name__)

DEFAULT_MAX_SIDE = 256
TMP_SUFFIX = ".extract-tmp"
OLD_SUFFIX = ".extract-old"
#: Frames encoded to project the size of a compact store (the first recording's first).
SIZE_SAMPLE_FRAMES = 4
GB = 1e9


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
class ExtractRequest:
    """What ``extract`` is asked to do: the CLI, Make, benchmarks and tests build the same."""

    manifest: Path
    store: Path
    root: Path | None = None  # the mirror; default: the one the manifest was ingested from
    window: int = TEMPORAL_WINDOW
    stride: int = WINDOW_STRIDE_FRAMES
    max_side: int | None = DEFAULT_MAX_SIDE  # None or 0: the native size
    #: The stored ``(width, height)`` exactly (:func:`store_size`); given, ``max_side`` is unused.
    size_px: tuple[int, int] | None = None
    store_format: str = "npy"
    workers: int = 1
    shard: tuple[int, int] = (0, 1)

    def __post_init__(self) -> None:
        object.__setattr__(self, "manifest", Path(self.manifest))
        object.__setattr__(self, "store", Path(self.store))
        if self.root is not None:
            object.__setattr__(self, "root", Path(self.root))
        object.__setattr__(self, "max_side", self.max_side or None)
        if self.size_px is not None:
            object.__setattr__(self, "size_px", (int(self.size_px[0]), int(self.size_px[1])))


@dataclass(frozen=True)
class _Job:
    root: str
    store: str
    subject_id: str
    scene_id: str
    frames: tuple[int, ...]
    size_px: tuple[int, int]
    meta: StoreMeta


def _remove_leftovers(parent: Path, scene_id: str) -> None:
    """Temporary and set-aside versions of ``scene_id`` left by a killed extraction
    (called with the recording's lock held: no live writer has one)."""
    suffixes = "|".join(map(re.escape, (TMP_SUFFIX, OLD_SUFFIX)))
    pattern = re.compile(re.escape(f".{scene_id}.") + f"[A-Za-z0-9_]+({suffixes})")
    for leftover in parent.iterdir():
        if pattern.fullmatch(leftover.name) and leftover.is_dir() and not leftover.is_symlink():
            shutil.rmtree(leftover, ignore_errors=True)


def _new_folder(parent: Path, name: str, suffix: str) -> Path:
    """A new hidden folder beside ``name``, mode 0777 less the umask (as any folder)."""
    while True:
        path = parent / f".{name}.{secrets.token_hex(4)}{suffix}"
        try:
            os.mkdir(path, 0o777)
            return path
        except FileExistsError:
            continue


def _swap_in(new: Path, target: Path) -> None:
    """Put the complete folder ``new`` at ``target``: the old version aside, the new in (durably:
    :func:`~show3d_kit.durable.replace_durably`), the old gone."""
    if target.exists():
        old = target.parent / f".{target.name}.{secrets.token_hex(4)}{OLD_SUFFIX}"
        os.replace(target, old)
        replace_durably(new, target)  # its files on the disk, then both renames
        shutil.rmtree(old, ignore_errors=True)
    else:
        replace_durably(new, target)


def _extract_recording(job: _Job) -> int:
    """Write one recording under its lock; 0 when another writer did it meanwhile."""
    parent = Path(job.store) / job.subject_id
    parent.mkdir(parents=True, exist_ok=True)

    name = f"{job.subject_id}/{job.scene_id}"

    def waiting() -> None:
        log.info("extract: %s is being written by another extract; waiting for it", name)

    with locked(Path(job.store), recording_slot(job.subject_id, job.scene_id), waiting):
        problem, stored = _state(parent / job.scene_id, job.frames, job.meta)
        if problem is None:
            return 0  # another writer extracted it while this one waited
        _remove_leftovers(parent, job.scene_id)
        return _write_recording(job, sorted(set(job.frames) | stored))


def _write_recording(job: _Job, wanted: list[int]) -> int:
    paths = RecordingPaths(Path(job.root), job.subject_id, job.scene_id)
    parent = Path(job.store) / job.subject_id
    tmp = _new_folder(parent, job.scene_id, TMP_SUFFIX)
    try:
        for view in VIEWS:
            video = paths.video(view)
            if not video.is_file():
                raise KitError("video not found", path=video)
            write_view(tmp, view, decode_frames(video, wanted, job.size_px), job.meta.format)
        (tmp / FRAMES_FILE).write_text(strict_json.dumps(wanted, indent=None))
        _swap_in(tmp, parent / job.scene_id)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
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


def _state(folder: Path, frames: tuple[int, ...], meta: StoreMeta) -> tuple[str | None, set[int]]:
    """(``None`` when ``folder`` holds every frame of ``frames``, consistently, else why not;
    the frames of its consistent version, to keep when it is redone)."""
    problem = recording_problem(folder, meta)
    if problem is not None:
        return problem, set()
    stored = set(json.loads((folder / FRAMES_FILE).read_text()))
    return (None if set(frames) <= stored else "frames missing"), stored


def parse_shard(text: str) -> tuple[int, int]:
    """``"i/n"`` with ``0 <= i < n``."""
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise KitError(f"--shard {text!r}: expected i/n, e.g. 0/4") from None
    if not (n >= 1 and 0 <= i < n):
        raise KitError(f"--shard {text!r}: expected 0 <= i < n")
    return i, n


def _store_meta(df: pd.DataFrame, r: ExtractRequest) -> StoreMeta:
    manifest, fmt = r.manifest, r.store_format
    if fmt not in STORE_FORMATS:
        raise KitError(f"store format {fmt!r}: expected one of {', '.join(STORE_FORMATS)}")
    first = df.iloc[0]
    src = (int(first["cam0_width_px"]), int(first["cam0_height_px"]))
    for cam in ("cam0", "cam1"):
        sizes = set(zip(df[f"{cam}_width_px"], df[f"{cam}_height_px"]))
        if len(sizes) != 1:
            raise KitError(
                f"recordings of several image sizes {sorted(sizes)} cannot share one store",
                path=manifest,
            )
    size = store_size(*src, r.max_side, r.size_px, path=manifest)
    return StoreMeta(size[0], size[1], src[0], src[1], r.stride, r.window, fmt)


def bytes_per_frame(meta: StoreMeta, sample: np.ndarray | None = None) -> float:
    """Bytes of one stored frame: exact for ``npy``, the mean over ``sample`` frames encoded otherwise."""
    if meta.format == "npy":
        return float(meta.width_px * meta.height_px)
    assert sample is not None and len(sample)
    return float(np.mean([len(encode_frame(f, meta.format)) for f in sample]))


def _free_bytes(store: Path) -> int:
    """Free bytes on the disk the store will be on; a read-only disk is refused as such."""
    path = store
    while not path.exists():
        path = path.parent
    if os.statvfs(path).f_flag & os.ST_RDONLY:
        raise KitError(
            f"read-only file system ({path} is on one); the store cannot be written there",
            path=store,
        )
    return shutil.disk_usage(path).free


def _check_space(
    store: Path, meta: StoreMeta, jobs: list[_Job], announce: Callable[[str], None]
) -> None:
    """Announce the projected size of what ``jobs`` write; refuse when it exceeds the free space."""
    if not jobs:
        return
    rows = sum(len(j.frames) for j in jobs)
    sample = None
    if meta.format != "npy":
        j = jobs[0]
        video = RecordingPaths(Path(j.root), j.subject_id, j.scene_id).video(VIEWS[0])
        sample = decode_frames(video, list(j.frames[:SIZE_SAMPLE_FRAMES]), j.size_px)
    need = rows * len(VIEWS) * bytes_per_frame(meta, sample)
    free = _free_bytes(store)
    how = "" if meta.format == "npy" else f", from {len(sample)} frames encoded"
    announce(
        f"store {store}: {len(jobs)} recordings x 2 views, {rows} frames per view at "
        f"{meta.width_px}x{meta.height_px} {meta.format}: projected {need / GB:.2f} GB{how}; "
        f"{free / GB:.2f} GB free"
    )
    if need > free:
        raise KitError(
            f"the store will not fit: projected {need / GB:.2f} GB, {free / GB:.2f} GB free "
            "(choose another disk, a smaller --max-side or --size, or --format png/jpeg)",
            path=store,
        )


def _check_meta(store: Path, meta: StoreMeta) -> None:
    if (store / STORE_META).is_file():
        existing = StoreMeta.read(store)
        if existing != meta:
            raise KitError(
                f"store was made with other settings: {existing.differences(meta)}; "
                "extract into a new folder",
                path=store,
            )


def _open_store(store: Path, meta: StoreMeta, announce: Callable[[str], None]) -> None:
    """Claim the store (never a folder the kit did not make); check or write its settings
    under the lock (another writer may be making the same new store)."""
    claim_folder(store, "extract")

    def waiting() -> None:
        announce(f"store {store}: another extract is writing its settings; waiting for it")

    with locked(store, SETTINGS_SLOT, waiting):
        _check_meta(store, meta)
        if not (store / STORE_META).is_file():
            write_json(store / STORE_META, asdict(meta), indent=1)


def extract(
    request: ExtractRequest,
    *,
    progress: bool = True,
    announce: Callable[[str], None] = lambda line: None,
) -> dict[str, int]:
    """Extract every frame that the request's manifest rows need into its store; returns counts."""
    r = request
    df = read_manifest(r.manifest, ("raw", "clean", "train", "eval"))
    root = Path(r.root or df.attrs.get("mirror_root") or "")
    if not (root / "scenes").is_dir():
        raise KitError("mirror not found (pass --root MIRROR)", path=root)
    store = r.store
    meta = _store_meta(df, r)
    needed = _needed_frames(df, root, r.window, r.stride)
    keys = sorted(needed)[r.shard[0] :: r.shard[1]]
    _check_meta(store, meta)
    states = {k: _state(store / k[0] / k[1], needed[k], meta) for k in keys}
    todo = [k for k in keys if states[k][0] is not None]
    redo = [k for k in todo if states[k][0] not in ("not extracted", "frames missing")]
    for k in redo:
        announce(f"redoing {k[0]}/{k[1]}: {states[k][0]}")
    size = (meta.width_px, meta.height_px)
    jobs = [
        _Job(
            str(root),
            str(store),
            s,
            sc,
            tuple(sorted(set(needed[(s, sc)]) | states[(s, sc)][1])),
            size,
            meta,
        )
        for s, sc in todo
    ]
    _check_space(store, meta, jobs, announce)
    _open_store(store, meta, announce)
    done_frames = 0
    written = 0
    bar = progress_bar(total=len(jobs), desc="extract", unit="rec", disable=not progress)
    if r.workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=min(r.workers, os.cpu_count() or 1)) as pool:
            for n in pool.map(_extract_recording, jobs):
                done_frames += n
                written += n > 0
                bar.update()
    else:
        for job in jobs:
            n = _extract_recording(job)
            done_frames += n
            written += n > 0
            bar.update()
    bar.close()
    return {
        "recordings": len(keys),
        "extracted": written,
        "redone": len(redo),
        "skipped": len(keys) - written,
        "frames_per_view": done_frames,
    }
