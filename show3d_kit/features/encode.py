"""``show3d-kit features``: run a model config's encoder once over a frame store (the feature store
of :mod:`show3d_kit.features.store`).

Every stored frame of both views is resized to the model's input size exactly as
the training dataset does (:meth:`show3d_kit.datasets.field_dataset.FieldDataset.images`:
``cv2.INTER_AREA``, then ``/ 255``), encoded in eval mode without gradients, and
kept as float16. The store is written into a temporary folder beside ``--out``
and renamed into place at the end: an interrupted run leaves nothing behind.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from show3d_kit import strict_json
from show3d_kit.constants import VIEWS
from show3d_kit.data.frame_store import FRAMES_FILE as STORE_FRAMES_FILE
from show3d_kit.data.frame_store import StoreMeta
from show3d_kit.errors import KitError
from show3d_kit.features.store import (
    FEATURES_FILE,
    FEATURES_META,
    FORMAT_NAME,
    FORMAT_VERSION,
    FRAMES_FILE,
)
from show3d_kit.models.encoders.image_encoder import build_image_encoder, encoder_identity

#: torch seed under which a randomly initialised encoder is built (and its identity taken).
RANDOM_INIT_SEED = 0


def model_inputs(frames_u8: np.ndarray, input_size_px: tuple[int, int]) -> np.ndarray:
    """``(N, H, W)`` uint8 frames to the model's ``(N, height, width)`` float32 input in [0, 1]."""
    width, height = int(input_size_px[0]), int(input_size_px[1])
    out = np.empty((len(frames_u8), height, width), dtype=np.float32)
    for i, frame in enumerate(frames_u8):
        if frame.shape != (height, width):
            frame = cv2.resize(np.asarray(frame), (width, height), interpolation=cv2.INTER_AREA)
        out[i] = frame
    out *= 1.0 / 255.0
    return out


def store_recordings(store: Path) -> list[tuple[str, str]]:
    """``(subject, scene)`` of every completely extracted recording of a frame store."""
    return sorted(
        (p.parent.parent.name, p.parent.name) for p in store.glob(f"*/*/{STORE_FRAMES_FILE}")
    )


@torch.no_grad()
def encode_frames(encoder: torch.nn.Module, inputs: np.ndarray, batch_size: int) -> np.ndarray:
    """``(N, H, W)`` inputs to float16 maps ``(N, C, h, w)``."""
    maps = []
    for start in range(0, len(inputs), batch_size):
        x = torch.from_numpy(inputs[start : start + batch_size])[:, None]
        maps.append(encoder(x).feature_map.to(torch.float16).numpy())
    return np.concatenate(maps)


def write_features(
    store: str | Path,
    model_config_path: str | Path,
    out: str | Path,
    *,
    weights: str | None = None,
    batch_size: int = 32,
    force: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Write the feature store of ``store`` for the encoder of ``model_config_path``; returns its meta."""
    from show3d_kit.atomic import atomic_dir
    from show3d_kit.data.frame_store import FrameStore, read_frame_list
    from show3d_kit.models.model_config import load_model_config
    from show3d_kit.provenance import git_commit

    store, out = Path(store), Path(out)
    store_meta = StoreMeta.read(store)
    config = load_model_config(model_config_path)
    if weights is not None:
        config = replace(config, weights=weights)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not force:
        raise KitError("already exists; pass --force to replace it", path=out)
    recordings = store_recordings(store)
    if not recordings:
        raise KitError("the frame store holds no extracted recording", path=store)
    torch.manual_seed(RANDOM_INIT_SEED)
    encoder, report = build_image_encoder(replace(config, encoder="finetune", feature_store=None))
    encoder.eval()
    identity = encoder_identity(config, encoder)
    frame_store = FrameStore(store)  # every recording checked against its frames.json
    grid: list[int] | None = None
    n_frames = 0
    it: Any = recordings
    if progress:
        from show3d_kit.progress import progress_bar

        it = progress_bar(recordings, desc="features", unit="rec", dynamic_ncols=True)
    # written aside and swapped in; --force replaces only an earlier feature store of the kit's
    with atomic_dir(out, command="features") as tmp:
        for subject, scene in it:
            frames = read_frame_list(store / subject / scene)
            views = [
                encode_frames(
                    encoder,
                    model_inputs(
                        np.stack([frame_store.get(subject, scene, v, f) for f in frames]),
                        config.input_size_px,
                    ),
                    batch_size,
                )
                for v in VIEWS
            ]
            feats = np.stack(views, axis=1)  # (rows, 2, C, h, w)
            grid = [int(feats.shape[3]), int(feats.shape[4])]
            dst = tmp / subject / scene
            dst.mkdir(parents=True)
            np.save(dst / FEATURES_FILE, feats)
            (dst / FRAMES_FILE).write_text(strict_json.dumps(frames, indent=None))
            n_frames += len(frames)
        meta = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "encoder": identity,
            "grid_hw": grid,
            "dtype": "float16",
            "views": list(VIEWS),
            "frame_store": str(store.resolve()),
            "frame_store_meta": dataclasses.asdict(store_meta),
            "recordings": len(recordings),
            "frames": n_frames,
            "model_config": str(model_config_path),
            "weights_report": None if report is None else report.line(),
            "git_commit": git_commit(),
        }
        (tmp / FEATURES_META).write_text(strict_json.dumps(meta, indent=2) + "\n")
    return meta
