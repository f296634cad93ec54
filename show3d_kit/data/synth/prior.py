"""A synthetic depth prior for a synthetic mirror: its true depth, with chosen noise and holes.

``write_synth_prior`` re-plans the mirror from its ``synth_truth.json`` (the seed and the
resolved config ``synth`` wrote), renders the frames the manifests' rows need again (the
renderer knows each pixel's depth along the camera's z) and writes them as a depth prior
(:mod:`show3d_kit.data.depth_prior`) at the videos' native size with their intrinsics:

- depth ``z + N(0, noise_mm²)`` per pixel (independent),
- holes: blobs covering about ``holes`` of each map (smooth random field thresholded at
  that quantile; no value: NaN depth, reliability 0),
- reliability ``reliability`` elsewhere.

The mirror is rendered again rather than written by ``synth`` itself: a prior is needed for
the manifests' target frames only (a few percent of the mirror's frames), and its noise and
holes are the experiment's knobs, so several priors are made for one mirror. Before
anything is written, the first rendered frame of each recording is compared with the frame
store's (which holds those frames): a mirror made with another config or seed is refused.
Deterministic: the noise of frame ``f`` of recording ``r`` comes from ``(seed, r, f)``.
"""

from __future__ import annotations

import contextlib
import json
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from show3d_kit import strict_json
from show3d_kit.atomic import atomic_dir
from show3d_kit.config import from_dict
from show3d_kit.constants import VIEWS
from show3d_kit.data.depth_prior import PRIOR_INDEX, index_doc, write_sample
from show3d_kit.data.frame_store import FrameStore
from show3d_kit.data.glb import Mesh
from show3d_kit.data.synth.config import SynthConfig
from show3d_kit.data.synth.headset import intrinsics
from show3d_kit.data.synth.mirror import TRUTH_FILE, Recording, load_meshes, plan_mirror
from show3d_kit.data.synth.render import Background, TableTexture, render_view
from show3d_kit.data.synth.scene import frame_points, make_surfaces
from show3d_kit.errors import KitError
from show3d_kit.progress import progress_bar

#: Mean absolute grey difference above which a rendered frame is not the store's frame
#: (the videos' sensor noise is 2 grey levels and their codec adds about as much).
FRAME_MATCH_GREY = 8.0
#: Holes are drawn on a grid this many times coarser than the map, then smoothed up.
HOLE_CELL_PX = 8


def hole_mask(rng: np.random.Generator, size_px: tuple[int, int], fraction: float) -> np.ndarray:
    """``(H, W)`` bool: blobs covering ``fraction`` of the map (0: none)."""
    W, H = size_px
    if fraction <= 0.0:
        return np.zeros((H, W), dtype=bool)
    coarse = rng.random((max(2, H // HOLE_CELL_PX), max(2, W // HOLE_CELL_PX))).astype(np.float32)
    field = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC)
    return field < np.quantile(field, fraction)


def noisy_prior(
    depth_mm: np.ndarray,
    rng: np.random.Generator,
    noise_mm: float,
    holes: float,
    reliability: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(depth, reliability)`` of one view from the true depth (module docstring)."""
    H, W = depth_mm.shape
    depth = depth_mm.astype(np.float32) + rng.normal(0.0, noise_mm, size=(H, W)).astype(np.float32)
    hole = hole_mask(rng, (W, H), holes)
    rel = np.where(hole, 0.0, reliability).astype(np.float32)
    return np.where(hole, np.nan, depth).astype(np.float32), rel


def read_truth(mirror: Path) -> tuple[SynthConfig, int]:
    """The config and seed a synthetic mirror was made with (its ``synth_truth.json``)."""
    path = mirror / TRUTH_FILE
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        config = dict(doc["config"])
        seed = int(doc["seed"])
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise KitError(
            f"not a synthetic mirror's truth file ({type(err).__name__}: {err})", path=path
        ) from None
    for key, value in config.items():
        if isinstance(value, list):
            config[key] = tuple(value)
    return from_dict(SynthConfig, config, path=path), seed


def _frame_mismatch(image: np.ndarray, stored: np.ndarray) -> float:
    if image.shape != stored.shape:
        image = cv2.resize(image, stored.shape[::-1], interpolation=cv2.INTER_AREA)
    return float(np.abs(image.astype(np.float32) - stored.astype(np.float32)).mean())


@dataclass(frozen=True)
class PriorSpec:
    """One prior to write: where, and how far from the true depth."""

    out: Path
    noise_mm: float
    holes: float = 0.0
    reliability: float = 0.9
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.noise_mm >= 0 or not 0 <= self.holes < 1 or not 0 < self.reliability <= 1:
            raise KitError(
                f"need noise_mm >= 0, 0 <= holes < 1 and 0 < reliability <= 1, got"
                f" {self.noise_mm}, {self.holes}, {self.reliability}"
            )

    def made_by(self, mirror: Path, mirror_seed: int) -> dict[str, Any]:
        return {
            "tool": "show3d-kit synth-prior",
            "mirror": str(mirror),
            "mirror_seed": mirror_seed,
            "noise_mm": float(self.noise_mm),
            "holes": float(self.holes),
            "reliability": float(self.reliability),
            "seed": int(self.seed),
        }


def render_depth(
    config: SynthConfig, rec: Recording, frames: list[int], table: TableTexture, mesh: Mesh
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """``(frame, true depth (2, H, W) float32 mm along each camera's z, images (2, H, W)
    uint8 without sensor noise)`` of ``frames`` of a planned recording, as ``synth`` renders
    them (same surfaces, poses and table)."""
    intr = intrinsics(config)
    surf_ss, _ = rec.render_seed.spawn(2)
    surf = make_surfaces(
        config, mesh, rec.hands, rec.skin_tone, 1000 + rec.index, np.random.default_rng(surf_ss)
    )
    background = Background(intr, table)
    for f in frames:
        pts = frame_points(surf, rec.truth, f)
        depth = np.empty((2, intr.height_px, intr.width_px), np.float32)
        images = np.empty((2, intr.height_px, intr.width_px), np.uint8)
        for v in (0, 1):
            T = rec.truth.T_world_from_cam[v, f]
            view = render_view(pts, T, intr, background.key(T), None)
            depth[v], images[v] = view.depth_mm, view.image
        yield f, depth, images


def write_synth_prior(
    mirror: str | Path,
    manifests: list[pd.DataFrame],
    store: str | Path,
    specs: list[PriorSpec],
    *,
    meshes_dir: str | Path | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Write the depth prior of every row of ``manifests`` for each of ``specs`` (each
    atomically; the frames are rendered once for all); returns their summaries.
    ``store``: the frame store holding those frames (checked against the render)."""
    mirror = Path(mirror)
    config, mirror_seed = read_truth(mirror)
    frame_store = FrameStore(store)
    meshes = load_meshes(config.objects, None if meshes_dir is None else Path(meshes_dir))
    recordings, _ = plan_mirror(config, mirror_seed, meshes)
    by_key = {(r.subject_id, r.scene_id): r for r in recordings}
    wanted: dict[tuple[str, str], set[int]] = defaultdict(set)
    for df in manifests:
        for subject, scene, frame in zip(df["subject_id"], df["scene_id"], df["frame_index"]):
            key = (str(subject), str(scene))
            if key not in by_key:
                raise KitError(
                    f"recording {key[0]}/{key[1]} is not in this synthetic mirror"
                    f" (seed {mirror_seed})",
                    path=mirror,
                )
            wanted[key].add(int(frame))
    table = TableTexture(np.random.default_rng(np.random.SeedSequence([mirror_seed, 7])))
    intr = intrinsics(config)
    size = (intr.width_px, intr.height_px)
    K = np.stack([intr.K, intr.K])
    n_frames = sum(len(v) for v in wanted.values())
    bar = progress_bar(
        total=n_frames, desc="synth-prior: frames", unit="frame", disable=not progress
    )
    index_rows = []
    with contextlib.ExitStack() as stack:
        tmps = [stack.enter_context(atomic_dir(sp.out, command="synth-prior")) for sp in specs]
        for key in sorted(wanted):
            rec = by_key[key]
            frames = sorted(wanted[key])
            for n, (f, true_depth, images) in enumerate(
                render_depth(config, rec, frames, table, meshes[rec.alias])
            ):
                if n == 0:
                    for v, view in enumerate(VIEWS):
                        off = _frame_mismatch(images[v], frame_store.get(*key, view, f))
                        if off > FRAME_MATCH_GREY:
                            raise KitError(
                                f"frame {f} of {key[0]}/{key[1]} ({view}) rendered again"
                                f" differs from the store's by {off:.1f} grey levels on average:"
                                " the store was not extracted from this mirror (another config,"
                                " seed or meshes?)",
                                path=Path(store),
                            )
                for sp, tmp in zip(specs, tmps):
                    rng = np.random.default_rng([sp.seed, rec.index, f])
                    depth, rel = np.empty_like(true_depth), np.empty_like(true_depth)
                    for v in (0, 1):
                        depth[v], rel[v] = noisy_prior(
                            true_depth[v], rng, sp.noise_mm, sp.holes, sp.reliability
                        )
                    write_sample(tmp, key[0], key[1], f, depth, rel)
                bar.update()
            index_rows.append((key[0], key[1], size, K, wanted[key]))
        for sp, tmp in zip(specs, tmps):
            doc = index_doc(index_rows, sp.made_by(mirror, mirror_seed))
            (tmp / PRIOR_INDEX).write_text(strict_json.dumps(doc, indent=1) + "\n", "utf-8")
    bar.close()
    return [
        {"out": str(sp.out), "recordings": len(index_rows), "frames": n_frames}
        | sp.made_by(mirror, mirror_seed)
        for sp in specs
    ]
