"""The feature store: a model config's encoder maps of every stored frame, computed once
(``show3d-kit features``, :mod:`show3d_kit.features.encode`) and read back::

    FEATURES/features.json                     {"format", "encoder": identity, "grid_hw",
                                                "dtype", "frame_store", ...}
    FEATURES/<subject>/<scene>/features.npy    float16 (rows, 2, C, h, w): row i is
                                               frame frames[i], views headset0, headset1
    FEATURES/<subject>/<scene>/frames.json     the frame store's row order (written last)

``encoder`` is the identity of the encoder that made the maps
(:func:`show3d_kit.models.encoders.image_encoder.encoder_identity`). A model config with
``encoder = "frozen"`` names the store in ``feature_store``; :class:`FeatureStore`
opened with that model's identity refuses a store made by another encoder.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from show3d_kit.data.frame_store import window_frames
from show3d_kit.errors import KitError

FEATURES_META = "features.json"
FEATURES_FILE = "features.npy"
FRAMES_FILE = "frames.json"
FORMAT_NAME = "show3d_kit.features"
FORMAT_VERSION = 1


def read_meta(path: str | Path) -> dict[str, Any]:
    """``features.json`` of a feature store (KitError when it is not one)."""
    meta_path = Path(path) / FEATURES_META
    if not meta_path.is_file():
        raise KitError(
            "not a feature store (no features.json); run `show3d-kit features` first", path=path
        )
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise KitError(f"features.json is malformed ({err})", path=meta_path) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise KitError(f"features.json is not a {FORMAT_NAME} file", path=meta_path)
    return meta


def check_identity(meta: dict[str, Any], expected: dict[str, Any], path: str | Path) -> None:
    """Refuse a feature store whose encoder differs from the config's (names the first difference)."""
    have = meta.get("encoder", {})
    for key, want in expected.items():
        if have.get(key) != want:
            raise KitError(
                f"feature store was made by another encoder: {key} is {have.get(key)!r}, the model "
                f"config's encoder has {want!r} (run `show3d-kit features` with this model config)",
                path=path,
            )


class FeatureStore:
    """Random access to cached features with the frame store's window rule
    (:meth:`show3d_kit.data.frame_store.FrameStore.window`: a missing neighbour is the
    nearest stored frame). ``identity``: the encoder the store must have been made by
    (a KitError naming the first difference otherwise)."""

    def __init__(self, path: str | Path, identity: dict[str, Any] | None = None):
        self.path = Path(path)
        self.meta = read_meta(self.path)
        if identity is not None:
            check_identity(self.meta, identity, self.path)
        self.stride = int(self.meta["frame_store_meta"]["stride"])
        self._recordings: dict[tuple[str, str], tuple[dict[int, int], np.ndarray, np.ndarray]] = {}

    def _recording(self, subject: str, scene: str) -> tuple[dict[int, int], np.ndarray, np.ndarray]:
        key = (subject, scene)
        if key not in self._recordings:
            folder = self.path / subject / scene
            if not (folder / FRAMES_FILE).is_file():
                raise KitError(
                    f"recording {subject}/{scene} has no cached features; run `show3d-kit features` "
                    "after extracting it",
                    path=self.path,
                )
            frames = json.loads((folder / FRAMES_FILE).read_text())
            array = np.load(folder / FEATURES_FILE, mmap_mode="r")
            self._recordings[key] = ({f: i for i, f in enumerate(frames)}, np.sort(frames), array)
        return self._recordings[key]

    def has(self, subject: str, scene: str, frame_index: int) -> bool:
        if not (self.path / subject / scene / FRAMES_FILE).is_file():
            return False
        return frame_index in self._recording(subject, scene)[0]

    def window(self, subject: str, scene: str, frame_index: int, window: int) -> np.ndarray:
        """``(T, 2, C, h, w)`` float16 around ``frame_index``; the target frame must be cached."""
        row_of, sorted_frames, array = self._recording(subject, scene)
        if frame_index not in row_of:
            raise KitError(
                f"frame {frame_index} of {subject}/{scene} has no cached features", path=self.path
            )
        rows = []
        for f in window_frames(frame_index, window, self.stride):
            row = row_of.get(f)
            if row is None:
                i = int(np.searchsorted(sorted_frames, f))
                near = [int(sorted_frames[j]) for j in (i - 1, i) if 0 <= j < len(sorted_frames)]
                row = row_of[min(near, key=lambda g: (abs(g - f), g))]
            rows.append(row)
        return np.asarray(array[rows])
