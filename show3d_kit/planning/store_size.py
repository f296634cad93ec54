"""The frame store's size on disk for a manifest, before `show3d-kit extract` writes it (`plan`).

Counted from the manifest alone: per recording, the union of every row's temporal
window (``TEMPORAL_WINDOW`` frames at the extract stride, clamped at frame 0; the
upper clamp to the recording's calibrated frames needs the mirror and is left out,
so the count is at most a few frames per recording high), times two views, times
the bytes of one stored frame (uint8 at the store's frame size, :func:`store_size` of
``max_side`` or ``size_px``, by default the scale's ``pipelines/store.toml``: the plain
``.npy`` store). A compact (compressed) store's projection,
which needs frames encoded, is extract's own.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from show3d_kit.constants import HANDS, TEMPORAL_WINDOW, VIEWS, WINDOW_STRIDE_FRAMES
from show3d_kit.data.frame_store import store_size, window_frames
from show3d_kit.data.schema import label_column, read_manifest

MANIFEST_KINDS = ("raw", "clean", "train", "eval")


def target_rows(df: pd.DataFrame) -> int:
    """Rows with at least one hand's label (the training samples of an epoch)."""
    keep = np.zeros(len(df), dtype=bool)
    for hand in HANDS:
        keep |= df[label_column(hand)].notna().to_numpy()
    return int(keep.sum())


def frames_per_view(
    df: pd.DataFrame, window: int = TEMPORAL_WINDOW, stride: int = WINDOW_STRIDE_FRAMES
) -> int:
    """Distinct stored frames per view: the union of the rows' windows, per recording."""
    total = 0
    for _, group in df.groupby(["subject_id", "scene_id"], sort=False):
        frames: set[int] = set()
        for f in group["frame_index"].to_numpy():
            frames.update(max(0, g) for g in window_frames(int(f), window, stride))
        total += len(frames)
    return total


def store_projection(
    manifest: str | Path, max_side: int | None, size_px: tuple[int, int] | None = None
) -> dict[str, Any]:
    """The plain store's size for ``manifest`` with frames ``size_px`` exactly, else with
    their longest side ``max_side`` (0 or None: native size)."""
    df = read_manifest(manifest, MANIFEST_KINDS)
    first = df.iloc[0]
    width, height = store_size(
        int(first["cam0_width_px"]),
        int(first["cam0_height_px"]),
        max_side or None,
        size_px,
        path=manifest,
    )
    frames = frames_per_view(df)
    bytes_per_frame = width * height
    return {
        "manifest": str(manifest),
        "rows": len(df),
        "target_rows": target_rows(df),
        "recordings": int(df.groupby(["subject_id", "scene_id"]).ngroups),
        "frames_per_view": frames,
        "frame_size_px": [width, height],
        "bytes_per_frame": bytes_per_frame,
        "format": "npy (uint8)",
        "size_bytes": frames * len(VIEWS) * bytes_per_frame,
        "method": "computed by plan from the manifest's windows x 2 views x uint8 frame bytes",
    }
