"""The frame store: decoded video frames in a random-access layout.

Layout (written by :mod:`show3d_kit.data.extract`)::

    STORE/store.json                       {"width_px", "height_px", "source_width_px",
                                            "source_height_px", "stride", "window", "format"}
    STORE/<subject>/<scene>/frames.json    the stored frame indices, in row order
    STORE/<subject>/<scene>/headset0.*     the rows of each view in the store's format
    STORE/<subject>/<scene>/headset1.*     (:mod:`show3d_kit.data.frame_codec`)

A recording is one unit: extract writes it into a temporary sibling folder and
swaps it in whole, so a reader sees the previous complete version or none. Every
read checks it anyway: both views must hold exactly the rows ``frames.json`` lists
at the store's frame size, else one :class:`KitError` names the recording.
Frames are grayscale, resized to the store's size; the manifests' calibration is
for the videos' native size (rescale with :meth:`PinholeCamera.resized`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from show3d_kit.constants import VIEWS
from show3d_kit.data.frame_codec import STORE_FORMATS, ViewError, open_view
from show3d_kit.errors import KitError

STORE_META = "store.json"
FRAMES_FILE = "frames.json"


def window_frames(frame_index: int, window: int, stride: int) -> list[int]:
    """The frames of a temporal window centred on ``frame_index``: ``f + stride * k``."""
    half = window // 2
    return [frame_index + stride * k for k in range(-half, window - half)]


def store_size(
    width_px: int,
    height_px: int,
    max_side: int | None,
    size_px: tuple[int, int] | None = None,
    *,
    path: str | Path | None = None,
) -> tuple[int, int]:
    """The stored ``(width, height)``: ``size_px`` when given (exactly that size, the aspect
    not kept: the full-scale store is the models' square input, so the loader never resizes;
    a size larger than the native one on either side is refused, frames are never
    upsampled, in an error naming ``path``, the manifest); otherwise the native size scaled
    so its longer side is at most ``max_side``."""
    if size_px is not None:
        w, h = int(size_px[0]), int(size_px[1])
        if w > width_px or h > height_px:
            raise KitError(
                f"store size {w}x{h} is larger than the videos' {width_px}x{height_px} on a side:"
                " frames are never upsampled; give a size within it",
                path=path,
            )
        return w, h
    if not max_side or max(width_px, height_px) <= max_side:
        return width_px, height_px
    s = max_side / max(width_px, height_px)
    return max(1, round(width_px * s)), max(1, round(height_px * s))


def resize_area(frame: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``frame`` (``(H, W)`` uint8) resized into ``out`` as ``cv2.resize(..., INTER_AREA)``
    does, pixel for pixel.

    The geometry of a 512x640 store (the full-scale store before 24 December 2026; since,
    it holds the 512x512 input itself) with 512x512 inputs, the width kept and the height
    scaled by 4/5, takes a fast path five times quicker than ``cv2.resize``: with the
    width kept and ``k + 1`` rows becoming ``k`` (``k`` even), output row ``j`` of each
    period is ``((k - j) a + (j + 1) b) / (k + 1)`` of input rows ``j`` and ``j + 1``,
    INTER_AREA's weights, one ``cv2.addWeighted`` per phase over every period at once.
    Both round the same float sum, whose exact value is a multiple of ``1 / (k + 1)``
    (``k + 1`` odd: never a tie), so the pixels are identical (``tests/test_frame_store.py``).
    """
    (h, w), (oh, ow) = frame.shape, out.shape
    k = oh // max(1, h - oh)
    if ow == w and 0 < oh < h and h * k == oh * (k + 1) and k % 2 == 0:
        n = k + 1
        for j in range(k):
            cv2.addWeighted(
                frame[j::n], (k - j) / n, frame[j + 1 :: n], (j + 1) / n, 0.0, dst=out[j::k]
            )
        return out
    return cv2.resize(frame, (ow, oh), dst=out, interpolation=cv2.INTER_AREA)


@dataclass(frozen=True)
class StoreMeta:
    width_px: int
    height_px: int
    source_width_px: int
    source_height_px: int
    stride: int
    window: int
    #: One of :data:`STORE_FORMATS`; stores written before formats existed are ``npy``.
    format: str = "npy"

    def __post_init__(self) -> None:
        if self.format not in STORE_FORMATS:
            raise ValueError(f"format {self.format!r}: expected one of {', '.join(STORE_FORMATS)}")

    def differences(self, other: StoreMeta) -> str:
        """``"key mine (requested other's)"`` for every setting that differs ("" when equal)."""
        a, b = asdict(self), asdict(other)
        return ", ".join(f"{k} {a[k]} (requested {b[k]})" for k in a if a[k] != b[k])

    @staticmethod
    def read(store: Path) -> StoreMeta:
        path = store / STORE_META
        if not path.is_file():
            raise KitError(
                "not a frame store (no store.json); run `show3d-kit extract` first", path=store
            )
        try:
            doc = json.loads(path.read_text())
            ints = {k: int(doc[k]) for k in StoreMeta.__dataclass_fields__ if k != "format"}
            return StoreMeta(**ints, format=str(doc.get("format", "npy")))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise KitError(f"store.json is malformed ({err})", path=path) from None


def read_frame_list(folder: Path) -> list[int]:
    """``frames.json`` of a recording folder: unique frame indices (ViewError otherwise)."""
    try:
        frames = json.loads((folder / FRAMES_FILE).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ViewError(f"{FRAMES_FILE} cannot be read ({err})") from None
    if not isinstance(frames, list) or not all(type(f) is int for f in frames) or not frames:
        raise ViewError(f"{FRAMES_FILE} is not a non-empty list of frame indices")
    if len(set(frames)) != len(frames):
        raise ViewError(f"{FRAMES_FILE} lists a frame twice")
    return frames


class _Recording:
    """One recording, checked: both views hold exactly the rows ``frames.json`` lists."""

    def __init__(self, folder: Path, meta: StoreMeta):
        self.frames = read_frame_list(folder)
        self.row_of = {f: i for i, f in enumerate(self.frames)}
        self.sorted_frames = np.asarray(sorted(self.frames))
        size = (meta.width_px, meta.height_px)
        self.views = {v: open_view(folder, v, meta.format, len(self.frames), size) for v in VIEWS}

    def nearest(self, frame_index: int) -> int:
        i = int(np.searchsorted(self.sorted_frames, frame_index))
        cands = [self.sorted_frames[j] for j in (i - 1, i) if 0 <= j < len(self.sorted_frames)]
        return int(min(cands, key=lambda f: (abs(f - frame_index), f)))


def recording_problem(folder: Path, meta: StoreMeta) -> str | None:
    """Why the recording in ``folder`` cannot be served (``None``: it is complete and consistent)."""
    if not (folder / FRAMES_FILE).is_file():
        return "not extracted"
    try:
        _Recording(folder, meta)
    except ViewError as err:
        return str(err)
    return None


class FrameStore:
    """Random access to extracted frames.

    ``expect``: settings of :class:`StoreMeta` the caller requires (e.g.
    ``{"format": "png", "stride": 6}``); a store made with others is refused.
    """

    def __init__(self, path: str | Path, expect: dict[str, int | str] | None = None):
        self.path = Path(path)
        self.meta = StoreMeta.read(self.path)
        self._recordings: dict[tuple[str, str], _Recording] = {}
        have = asdict(self.meta)
        unknown = sorted(set(expect or {}) - set(have))
        if unknown:
            raise ValueError(f"FrameStore(expect=...) has unknown settings {unknown}")
        wrong = [
            f"{k} {have[k]} (requested {v})" for k, v in (expect or {}).items() if have[k] != v
        ]
        if wrong:
            raise KitError(
                f"store was made with {', '.join(wrong)}; re-extract it with the requested settings",
                path=self.path,
            )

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
            try:
                self._recordings[key] = _Recording(folder, self.meta)
            except ViewError as err:
                raise self._broken(subject_id, scene_id, err) from None
        return self._recordings[key]

    def _broken(self, subject_id: str, scene_id: str, err: ViewError) -> KitError:
        return KitError(
            f"recording {subject_id}/{scene_id} is inconsistent ({err}); "
            "re-run `show3d-kit extract` to redo it",
            path=self.path,
        )

    def _row(self, rec: _Recording, key: tuple[str, str], view: str, row: int) -> np.ndarray:
        try:
            return rec.views[view][row]
        except ViewError as err:
            raise self._broken(*key, err) from None

    def has(self, subject_id: str, scene_id: str, frame_index: int) -> bool:
        rec = self._recordings.get((subject_id, scene_id))
        if rec is None:  # a recording read once is not looked for on disk again
            if not (self.path / subject_id / scene_id / FRAMES_FILE).is_file():
                return False
            rec = self._recording(subject_id, scene_id)
        return frame_index in rec.row_of

    def get(self, subject_id: str, scene_id: str, view: str, frame_index: int) -> np.ndarray:
        """One frame, ``(H, W)`` uint8; a frame that was never extracted is an error."""
        rec = self._recording(subject_id, scene_id)
        row = rec.row_of.get(frame_index)
        if row is None:
            raise KitError(
                f"frame {frame_index} of {subject_id}/{scene_id} was never extracted; run `show3d-kit extract`",
                path=self.path,
            )
        return self._row(rec, (subject_id, scene_id), view, row)

    def window_rows(
        self,
        subject_id: str,
        scene_id: str,
        frame_index: int,
        window: int,
        stride: int | None = None,
    ) -> list[int]:
        """The store rows of the window around ``frame_index`` (a neighbour that is not
        stored, past the recording's ends, is the nearest stored frame's row)."""
        stride = self.meta.stride if stride is None else stride
        rec = self._recording(subject_id, scene_id)
        if frame_index not in rec.row_of:
            self.get(subject_id, scene_id, VIEWS[0], frame_index)  # raises the clear error
        rows = []
        for f in window_frames(frame_index, window, stride):
            row = rec.row_of.get(f)
            rows.append(rec.row_of[rec.nearest(f)] if row is None else row)
        return rows

    def window(
        self,
        subject_id: str,
        scene_id: str,
        frame_index: int,
        window: int,
        stride: int | None = None,
        *,
        size_px: tuple[int, int] | None = None,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """``(T, 2, H, W)`` uint8: the window around ``frame_index`` in both views.

        The target frame itself must be stored; a neighbour that is not (past the
        recording's ends) is replaced by the nearest stored frame. ``size_px``
        (``(width, height)``): each frame resized to it (``cv2.INTER_AREA``,
        :func:`resize_area`) as it is read, straight into the output; ``None``: the store's size. ``out``: a
        C-contiguous uint8 array of that shape to write into (returned); else a new one.
        """
        rows = self.window_rows(subject_id, scene_id, frame_index, window, stride)
        key = (subject_id, scene_id)
        rec = self._recordings[key]
        width, height = self.size_px if size_px is None else size_px
        shape = (len(rows), len(VIEWS), height, width)
        if out is None:
            out = np.empty(shape, dtype=np.uint8)
        elif out.shape != shape or out.dtype != np.uint8 or not out.flags.c_contiguous:
            raise ValueError(f"out must be C-contiguous uint8 {shape}, got {out.dtype} {out.shape}")
        resize = (width, height) != self.size_px
        done: dict[int, int] = {}  # row -> first t holding it (a clamped window repeats rows)
        for t, row in enumerate(rows):
            if row in done:
                out[t] = out[done[row]]
                continue
            done[row] = t
            for v, view in enumerate(VIEWS):
                frame = self._row(rec, key, view, row)
                if resize:
                    resize_area(frame, out[t, v])
                else:
                    out[t, v] = frame
        return out
