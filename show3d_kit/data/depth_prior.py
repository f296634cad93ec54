"""The depth prior: per-frame depth maps with a reliability, made by any depth or 4D model.

The paper's final model adds "a reliability-weighted D4RT descriptor" logit to the 32 ray
depths of the epipolar search. The kit takes that evidence as a *depth prior* that any
monocular, stereo or 4D-reconstruction model can write without the kit's model; the
epipolar stage turns it into the 32 logits at run time
(:mod:`show3d_kit.models.jssr.aux_logits`). Layout (one folder, usually beside the frame
store, e.g. ``STORE/../depth_prior_5mm/``)::

    PRIOR/prior.json                        the index (below)
    PRIOR/<subject>/<scene>/<frame>.npz     one per sample (frame: 6 digits, as in sample ids)

``prior.json``::

    {"format": "show3d-kit depth prior", "version": 1,
     "depth": "z_mm",                  # millimetres along each camera's optical axis
     "made_by": {...},                 # free: the tool, its settings (kept, not read)
     "recordings": {"<subject>/<scene>": {
         "width_px": W, "height_px": H,          # the maps' size
         "K_px": {"headset0": 3x3, "headset1": 3x3},  # intrinsics of the maps (pixel
                                                      # centres at integers)
         "frames": [frame indices with a file]}}}

Each ``<frame>.npz`` holds ``depth_mm (2, H, W)`` and ``reliability (2, H, W)`` (float16 or
float32), the views in the order headset0, headset1. Depth is the camera-frame ``z`` of the
surface a pixel sees (not the distance along the ray), in that view's own camera.
Reliability is in [0, 1]; a pixel with reliability 0 or a non-finite depth has no value.

The maps may be at any size: the intrinsics say how they relate to the frames. They must
be the manifest's calibration (for the videos' native size) resized to the maps' size by
:meth:`~show3d_kit.geometry.camera.PinholeCamera.resized`'s rule; a prior made on the
frame store's frames uses the store's size. :meth:`DepthPrior.check_rows` refuses (one
line) a prior that lacks a row's frame, whose intrinsics do not match a row's calibration,
or whose files do not have the size the index gives. :meth:`DepthPrior.maps` returns a
sample's maps resampled to the model's input size (reliability-weighted area averaging:
holes do not bleed into values).
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from show3d_kit.constants import VIEWS
from show3d_kit.errors import KitError

PRIOR_INDEX = "prior.json"
PRIOR_FORMAT = "show3d-kit depth prior"
PRIOR_VERSION = 1
#: The only depth convention: camera-frame z, millimetres.
PRIOR_DEPTH = "z_mm"
#: Intrinsics of the maps must match the manifest's, resized, within this (pixels).
K_TOLERANCE_PX = 0.05
ARRAYS = ("depth_mm", "reliability")


def sample_file(subject: str, scene: str, frame_index: int) -> str:
    """The file of one sample, relative to the prior's folder."""
    return f"{subject}/{scene}/{int(frame_index):06d}.npz"


def resized_intrinsics(
    K_native_px: np.ndarray, native_size_px: tuple[int, int], size_px: tuple[int, int]
) -> np.ndarray:
    """``K (..., 3, 3)`` for images resized from ``native_size_px`` to ``size_px`` (width,
    height): :meth:`PinholeCamera.resized`'s rule, pixel centres at integers."""
    sx = size_px[0] / np.asarray(native_size_px[0], dtype=np.float64)
    sy = size_px[1] / np.asarray(native_size_px[1], dtype=np.float64)
    K = np.array(K_native_px, dtype=np.float64, copy=True)
    K[..., 0, 0] *= sx
    K[..., 1, 1] *= sy
    K[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
    K[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
    return K


@dataclass(frozen=True)
class PriorRecording:
    size_px: tuple[int, int]  # (width, height) of the maps
    K_px: np.ndarray  # (2, 3, 3), views in VIEWS order
    frames: frozenset[int]


def _npz_shapes(path: Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Shapes and dtypes of the arrays of an ``.npz`` read from their headers only."""
    out = {}
    with zipfile.ZipFile(path) as z:
        for name in z.namelist():
            with z.open(name) as f:
                major, _ = np.lib.format.read_magic(f)
                read = (
                    np.lib.format.read_array_header_1_0
                    if major == 1
                    else np.lib.format.read_array_header_2_0
                )
                shape, _, dtype = read(f)
            out[name.removesuffix(".npy")] = (tuple(shape), np.dtype(dtype))
    return out


class DepthPrior:
    """A depth-prior folder (module docstring), its index read and checked."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        index = self.path / PRIOR_INDEX
        if not index.is_file():
            raise KitError(
                f"not a depth prior (no {PRIOR_INDEX}; docs/models.md, 'Depth prior')",
                path=self.path,
            )
        try:
            doc = json.loads(index.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise KitError(f"cannot be read as JSON ({err})", path=index) from None
        self.recordings = self._parse(doc, index)

    @staticmethod
    def _parse(doc: Any, index: Path) -> dict[tuple[str, str], PriorRecording]:
        if not isinstance(doc, dict) or doc.get("format") != PRIOR_FORMAT:
            raise KitError(f'expected "format": "{PRIOR_FORMAT}"', path=index)
        if doc.get("version") != PRIOR_VERSION:
            raise KitError(
                f"version {doc.get('version')!r}, this kit reads {PRIOR_VERSION}", path=index
            )
        if doc.get("depth") != PRIOR_DEPTH:
            raise KitError(
                f'"depth" must be "{PRIOR_DEPTH}" (camera-frame z, mm), got {doc.get("depth")!r}',
                path=index,
            )
        recs = doc.get("recordings")
        if not isinstance(recs, dict):
            raise KitError('"recordings" must be an object keyed "<subject>/<scene>"', path=index)
        out = {}
        for key, rec in recs.items():
            where = f"recording {key}"
            try:
                subject, scene = key.split("/")
                size = (int(rec["width_px"]), int(rec["height_px"]))
                K = np.asarray([rec["K_px"][v] for v in VIEWS], dtype=np.float64)
                frames = frozenset(int(f) for f in rec["frames"])
            except (AttributeError, KeyError, TypeError, ValueError) as err:
                raise KitError(
                    f"needs width_px, height_px, K_px per view ({', '.join(VIEWS)}) and frames"
                    f" ({type(err).__name__}: {err})",
                    path=index,
                    where=where,
                ) from None
            if K.shape != (2, 3, 3) or not np.isfinite(K).all() or min(size) < 1:
                raise KitError(
                    "K_px must be finite 3x3 matrices and the size positive",
                    path=index,
                    where=where,
                )
            out[(subject, scene)] = PriorRecording(size, K, frames)
        return out

    def file(self, subject: str, scene: str, frame_index: int) -> Path:
        return self.path / sample_file(subject, scene, frame_index)

    def check_rows(self, df: pd.DataFrame) -> None:
        """Refuse (one KitError line) a prior that cannot serve every row of ``df``: a frame
        it lacks, intrinsics that do not match the row's calibration resized to the maps'
        size, a file whose arrays are not ``(2, H, W)`` at the index's size."""
        from show3d_kit.data.schema import camera_matrices

        Ks = [camera_matrices(df, cam)[0] for cam in ("cam0", "cam1")]
        checked: set[tuple[str, str, int]] = set()
        for i, (sid, subject, scene, frame) in enumerate(
            zip(df["sample_id"], df["subject_id"], df["scene_id"], df["frame_index"])
        ):
            subject, scene, frame = str(subject), str(scene), int(frame)
            rec = self.recordings.get((subject, scene))
            if rec is None or frame not in rec.frames:
                raise KitError(
                    f"sample {sid}: the depth prior has no maps for frame {frame} of"
                    f" {subject}/{scene} (make it for every row of the manifest)",
                    path=self.path,
                )
            for v, cam in enumerate(("cam0", "cam1")):
                native = (int(df[f"{cam}_width_px"].iloc[i]), int(df[f"{cam}_height_px"].iloc[i]))
                want = resized_intrinsics(Ks[v][i], native, rec.size_px)
                err = float(np.abs(want - rec.K_px[v]).max())
                if err > K_TOLERANCE_PX:
                    raise KitError(
                        f"sample {sid}: the prior's {VIEWS[v]} intrinsics for its"
                        f" {rec.size_px[0]}x{rec.size_px[1]} maps are off by {err:.3g} px from"
                        f" the manifest's calibration ({native[0]}x{native[1]}) resized to that"
                        " size: the maps were made for other frames or another resolution",
                        path=self.path / PRIOR_INDEX,
                    )
            if (subject, scene, frame) in checked:
                continue
            checked.add((subject, scene, frame))
            self._check_file(subject, scene, frame, rec)

    def _check_file(self, subject: str, scene: str, frame: int, rec: PriorRecording) -> None:
        path = self.file(subject, scene, frame)
        W, H = rec.size_px
        try:
            shapes = _npz_shapes(path)
        except (OSError, ValueError, zipfile.BadZipFile) as err:
            raise KitError(f"not a readable .npz ({err})", path=path) from None
        for name in ARRAYS:
            shape, dtype = shapes.get(name, ((), np.dtype("V")))
            if shape != (2, H, W) or dtype.kind != "f":
                raise KitError(
                    f"{name} must be float (2, {H}, {W}) (views, height, width: the size"
                    f" {PRIOR_INDEX} gives), got {dtype} {shape}",
                    path=path,
                )

    def maps(
        self, subject: str, scene: str, frame_index: int, size_px: tuple[int, int]
    ) -> np.ndarray:
        """``(2 views, 2, H, W)`` float32 at ``size_px`` (width, height): channel 0 the depth
        (mm, 0 where there is no value), channel 1 the reliability (0 where none)."""
        path = self.file(subject, scene, frame_index)
        try:
            with np.load(path, allow_pickle=False) as z:
                depth = np.asarray(z["depth_mm"], dtype=np.float32)
                rel = np.asarray(z["reliability"], dtype=np.float32)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as err:
            raise KitError(f"cannot read the depth prior ({err})", path=path) from None
        return resample_maps(depth, rel, size_px)


def clean_maps(depth_mm: np.ndarray, reliability: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth 0 and reliability 0 wherever either has no value (non-finite, depth <= 0);
    reliability clipped to [0, 1]."""
    rel = np.clip(np.nan_to_num(reliability, nan=0.0, posinf=0.0, neginf=0.0), 0.0, 1.0)
    ok = np.isfinite(depth_mm) & (depth_mm > 0) & (rel > 0)
    return np.where(ok, depth_mm, 0.0).astype(np.float32), np.where(ok, rel, 0.0).astype(np.float32)


def resample_maps(
    depth_mm: np.ndarray, reliability: np.ndarray, size_px: tuple[int, int]
) -> np.ndarray:
    """``(2, 2, H, W)`` (views; depth, reliability) at ``size_px``: the reliability area-
    averaged (``cv2.INTER_AREA``, the frames' resize), the depth reliability-weighted so
    that pixels without a value do not count."""
    depth, rel = clean_maps(depth_mm, reliability)
    W, H = int(size_px[0]), int(size_px[1])
    out = np.zeros((depth.shape[0], 2, H, W), dtype=np.float32)
    if depth.shape[1:] == (H, W):
        out[:, 0], out[:, 1] = depth, rel
        return out
    for v in range(depth.shape[0]):
        wsum = cv2.resize(rel[v], (W, H), interpolation=cv2.INTER_AREA)
        dsum = cv2.resize(depth[v] * rel[v], (W, H), interpolation=cv2.INTER_AREA)
        ok = wsum > 1e-6
        out[v, 0] = np.where(ok, dsum / np.maximum(wsum, 1e-6), 0.0)
        out[v, 1] = np.where(ok, wsum, 0.0)
    return out


def write_sample(
    folder: Path,
    subject: str,
    scene: str,
    frame_index: int,
    depth_mm: np.ndarray,
    reliability: np.ndarray,
) -> None:
    """One sample's ``.npz`` (float16) under ``folder`` (a prior being written)."""
    path = folder / sample_file(subject, scene, frame_index)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        depth_mm=np.asarray(depth_mm, dtype=np.float16),
        reliability=np.asarray(reliability, dtype=np.float16),
    )


def index_doc(
    recordings: Iterable[tuple[str, str, tuple[int, int], np.ndarray, Iterable[int]]],
    made_by: dict[str, Any],
) -> dict[str, Any]:
    """``prior.json`` of ``(subject, scene, (width, height), K (2, 3, 3), frames)`` rows."""
    return {
        "format": PRIOR_FORMAT,
        "version": PRIOR_VERSION,
        "depth": PRIOR_DEPTH,
        "made_by": made_by,
        "recordings": {
            f"{subject}/{scene}": {
                "width_px": int(size[0]),
                "height_px": int(size[1]),
                "K_px": {v: np.asarray(K[i], dtype=float).tolist() for i, v in enumerate(VIEWS)},
                "frames": sorted(int(f) for f in frames),
            }
            for subject, scene, size, K, frames in recordings
        },
    }
