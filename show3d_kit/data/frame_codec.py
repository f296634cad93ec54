"""How one view of one recording is laid out on disk, in each store format.

- ``npy`` (plain): ``<view>.npy``, uint8 ``(rows, H, W)``, memory-mapped on read.
- ``png`` (compact, lossless): ``<view>.bin``, the rows' PNG files back to back, and
  ``<view>.offsets.npy``, int64 ``(rows + 1,)`` byte offsets (row ``i`` is
  ``bin[offsets[i]:offsets[i + 1]]``); decoded with ``cv2.imdecode`` in the
  DataLoader workers.
- ``jpeg`` (compact, visually lossless at quality :data:`JPEG_QUALITY`): the same
  layout with JPEG rows; not bit-exact (PSNR about 44 dB, below sensor noise), about
  half of ``png``'s size and a third of its decode time
  (``benchmarks/bench_store_size.py``; docs/data.md "Store formats").

:func:`open_view` checks a view against the rows ``frames.json`` lists and the
store's frame size and returns a reason string for the caller's one-line error.
"""

from __future__ import annotations

from pathlib import Path
from typing import Final

import cv2
import numpy as np

from show3d_kit.constants import STORE_FORMATS

__all__ = [
    "STORE_FORMATS",
    "COMPACT_FORMATS",
    "open_view",
    "write_view",
    "encode_frame",
    "decode_frame",
]

#: The compact formats: one encoded image per row, decoded on read.
COMPACT_FORMATS: Final[tuple[str, ...]] = ("png", "jpeg")
#: JPEG quality of the ``jpeg`` format (visually lossless for grey sensor frames).
JPEG_QUALITY: Final = 95
#: zlib level of the ``png`` format (3: most of level 9's size at a fraction of its time).
PNG_COMPRESSION: Final = 3

_EXT: Final[dict[str, str]] = {"png": ".png", "jpeg": ".jpg"}


class ViewError(Exception):
    """A view that does not match its recording (the message says how)."""


def view_files(view: str, fmt: str) -> tuple[str, ...]:
    """The file names of one view in ``fmt``."""
    if fmt == "npy":
        return (f"{view}.npy",)
    return (f"{view}.bin", f"{view}.offsets.npy")


def encode_frame(frame: np.ndarray, fmt: str) -> bytes:
    """One ``(H, W)`` uint8 frame as PNG or JPEG bytes."""
    if fmt == "png":
        params = [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION]
    else:
        params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
    ok, buf = cv2.imencode(_EXT[fmt], np.ascontiguousarray(frame), params)
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise RuntimeError(f"cv2.imencode failed for {fmt}")
    return buf.tobytes()


def decode_frame(data: np.ndarray) -> np.ndarray | None:
    """One PNG or JPEG row's bytes (uint8) as an ``(H, W)`` uint8 frame; ``None`` if undecodable."""
    return cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)


def write_view(folder: Path, view: str, frames: np.ndarray, fmt: str) -> int:
    """Write ``frames`` ``(rows, H, W)`` uint8 as ``view`` in ``fmt``; returns the bytes written."""
    if fmt == "npy":
        path = folder / f"{view}.npy"
        with open(path, "wb") as f:
            np.save(f, frames)
        return path.stat().st_size
    offsets = np.zeros(len(frames) + 1, dtype=np.int64)
    with open(folder / f"{view}.bin", "wb") as f:
        for i, frame in enumerate(frames):
            data = encode_frame(frame, fmt)
            f.write(data)
            offsets[i + 1] = offsets[i] + len(data)
    np.save(folder / f"{view}.offsets.npy", offsets)
    return int(offsets[-1]) + (folder / f"{view}.offsets.npy").stat().st_size


class _PlainView:
    def __init__(self, array: np.ndarray):
        self.array = array

    def __getitem__(self, row: int) -> np.ndarray:
        return np.asarray(self.array[row])


class _CompactView:
    def __init__(self, blob: np.ndarray, offsets: np.ndarray, size_px: tuple[int, int], name: str):
        self.blob, self.offsets, self.size_px, self.name = blob, offsets, size_px, name

    def encoded(self, row: int) -> np.ndarray:
        """Row ``row`` as stored (its PNG or JPEG bytes)."""
        return np.asarray(self.blob[int(self.offsets[row]) : int(self.offsets[row + 1])])

    def __getitem__(self, row: int) -> np.ndarray:
        img = decode_frame(self.encoded(row))
        if img is None or img.shape != (self.size_px[1], self.size_px[0]):
            got = "undecodable" if img is None else f"{img.shape[1]}x{img.shape[0]}"
            raise ViewError(
                f"{self.name} row {row} is {got}, not {self.size_px[0]}x{self.size_px[1]}"
            )
        return img


def open_view(
    folder: Path, view: str, fmt: str, rows: int, size_px: tuple[int, int]
) -> _PlainView | _CompactView:
    """A row reader of one view, checked to hold exactly ``rows`` frames of ``size_px``."""
    w, h = size_px
    for name in view_files(view, fmt):
        if not (folder / name).is_file():
            raise ViewError(f"{name} is missing")
    try:
        if fmt == "npy":
            arr = np.load(folder / f"{view}.npy", mmap_mode="r")
            if arr.dtype != np.uint8 or arr.ndim != 3:
                raise ViewError(f"{view}.npy is {arr.dtype} {arr.shape}, not uint8 (rows, H, W)")
            if arr.shape[0] != rows:
                raise ViewError(f"{view}.npy has {arr.shape[0]} rows, frames.json lists {rows}")
            if arr.shape[1:] != (h, w):
                raise ViewError(f"{view}.npy frames are {arr.shape[2]}x{arr.shape[1]}, not {w}x{h}")
            return _PlainView(arr)
        offsets = np.load(folder / f"{view}.offsets.npy")
        size = (folder / f"{view}.bin").stat().st_size
    except (ValueError, OSError) as err:
        raise ViewError(f"{view} cannot be read ({err})") from None
    if offsets.ndim != 1 or len(offsets) - 1 != rows:
        raise ViewError(f"{view}.bin has {len(offsets) - 1} rows, frames.json lists {rows}")
    if offsets[0] != 0 or np.any(np.diff(offsets) <= 0) or int(offsets[-1]) != size:
        raise ViewError(f"{view}.offsets.npy does not match {view}.bin ({size} bytes)")
    blob = np.memmap(folder / f"{view}.bin", dtype=np.uint8, mode="r")
    reader = _CompactView(blob, offsets, size_px, f"{view}.bin")
    reader[0]  # the first row decodes at the store's size
    return reader
