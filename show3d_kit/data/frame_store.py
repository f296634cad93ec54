"""The frame store: decoded video frames in a random-access layout.

Layout (written by :mod:`show3d_kit.data.extract`)::

    STORE/store.json                       {"width_px", "height_px", "source_width_px",
                                            "source_height_px", "stride", "window", ...}
    STORE/<subject>/<scene>/frames.json    the stored frame indices, in row order
    STORE/<subject>/<scene>/headset0.npy   uint8 (rows, H, W), memory-mapped on read
    STORE/<subject>/<scene>/headset1.npy

``frames.json`` is written last: a recording without it is not (completely) extracted.
Frames are grayscale, resized to the store's size; the manifests' calibration is
for the videos' native size (rescale with :meth:`PinholeCamera.resized`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from show3d_kit.constants import VIEWS
from show3d_kit.errors import KitError

STORE_META = "store.json"
FRAMES_FILE = "frames.json"


def window_frames(frame_index: int, window: int, stride: int) -> list[int]:
    """The frames of a temporal window centred on ``frame_index``: ``f + stride * k``."""
    half = window // 2
    return [frame_index + stride * k for k in range(-half, window - half)]


@dataclass(frozen=True)
class StoreMeta:
    width_px: int
    height_px: int
    source_width_px: int
    source_height_px: int
    stride: int
    window: int

    @staticmethod
    def read(store: Path) -> StoreMeta:
        path = store / STORE_META
        if not path.is_file():
            raise KitError(
                "not a frame store (no store.json); run `show3d-kit extract` first", path=store
            )
        try:
            doc = json.loads(path.read_text())
            return StoreMeta(**{k: int(doc[k]) for k in StoreMeta.__dataclass_fields__})
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise KitError(f"store.json is malformed ({err})", path=path) from None


class _Recording:
    def __init__(self, folder: Path):
        self.frames: list[int] = json.loads((folder / FRAMES_FILE).read_text())
        self.row_of = {f: i for i, f in enumerate(self.frames)}
        self.sorted_frames = np.asarray(sorted(self.frames))
        self.views = {v: np.load(folder / f"{v}.npy", mmap_mode="r") for v in VIEWS}

    def nearest(self, frame_index: int) -> int:
        i = int(np.searchsorted(self.sorted_frames, frame_index))
        cands = [self.sorted_frames[j] for j in (i - 1, i) if 0 <= j < len(self.sorted_frames)]
        return int(min(cands, key=lambda f: (abs(f - frame_index), f)))


class FrameStore:
    """Random access to extracted frames."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.meta = StoreMeta.read(self.path)
        self._recordings: dict[tuple[str, str], _Recording] = {}

    @property
    def size_px(self) -> tuple[int, int]:
        """``(width, height)`` of the stored frames."""
        return self.meta.width_px, self.meta.height_px

    def _recording(self, subject_id: str, scene_id: str) -> _Recording:
        key = (subject_id, scene_id)
        if key not in self._recordings:
            folder = self.path / subject_id / scene_id
            if not (folder / FRAMES_FILE).is_file():
                raise KitError(
                    f"recording {subject_id}/{scene_id} was never extracted; run `show3d-kit extract`",
                    path=self.path,
                )
            self._recordings[key] = _Recording(folder)
        return self._recordings[key]

    def has(self, subject_id: str, scene_id: str, frame_index: int) -> bool:
        folder = self.path / subject_id / scene_id
        if not (folder / FRAMES_FILE).is_file():
            return False
        return frame_index in self._recording(subject_id, scene_id).row_of

    def get(self, subject_id: str, scene_id: str, view: str, frame_index: int) -> np.ndarray:
        """One frame, ``(H, W)`` uint8; a frame that was never extracted is an error."""
        rec = self._recording(subject_id, scene_id)
        row = rec.row_of.get(frame_index)
        if row is None:
            raise KitError(
                f"frame {frame_index} of {subject_id}/{scene_id} was never extracted; run `show3d-kit extract`",
                path=self.path,
            )
        return np.asarray(rec.views[view][row])

    def window(
        self,
        subject_id: str,
        scene_id: str,
        frame_index: int,
        window: int,
        stride: int | None = None,
    ) -> np.ndarray:
        """``(T, 2, H, W)`` uint8: the window around ``frame_index`` in both views.

        The target frame itself must be stored; a neighbour that is not (past the
        recording's ends) is replaced by the nearest stored frame.
        """
        stride = self.meta.stride if stride is None else stride
        rec = self._recording(subject_id, scene_id)
        if frame_index not in rec.row_of:
            self.get(subject_id, scene_id, VIEWS[0], frame_index)  # raises the clear error
        out = []
        for f in window_frames(frame_index, window, stride):
            row = rec.row_of.get(f)
            if row is None:
                row = rec.row_of[rec.nearest(f)]
            out.append(np.stack([np.asarray(rec.views[v][row]) for v in VIEWS]))
        return np.stack(out)
