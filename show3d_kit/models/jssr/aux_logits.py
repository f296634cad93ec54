"""Precomputed auxiliary logits of the 32 epipolar ray depths (the paper's D4RT hook).

The paper adds "a reliability-weighted D4RT descriptor" logit to the epipolar scores,
one per ray depth ("only reorders these fixed candidates"). The kit computes no D4RT
descriptor; it reads such logits from a side file keyed by sample id, made by any tool:
an ``.npz`` with

- ``sample_ids (N,)``: official sample ids (``<subject>/<scene>:<frame, 6 digits>``), unique;
- ``logits (N, 2, 21, 32)``: float, per hand (left, right), joint and ray depth
  (in the order of ``models/jssr/epipolar.py``: depth multipliers ``exp(linspace(-r, r, 32))``).

With ``use_aux_candidate_logits`` on, the model reads ``batch["candidate_logits_aux"]
(B, 2, 21, 32)``; with the model-config key ``aux_ray_logits`` = the file, the training and
prediction datasets (``training/feature_dataset.dataset_for``) attach each sample's row,
looked up by its sample id (:meth:`AuxRayLogits.rows_for`; a missing id is refused).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from show3d_kit.constants import EPIPOLAR_CANDIDATES_K, NUM_JOINTS
from show3d_kit.errors import KitError

#: Shape of one sample's logits.
AUX_RAY_LOGITS_SHAPE: tuple[int, int, int] = (2, NUM_JOINTS, EPIPOLAR_CANDIDATES_K)


@dataclass(frozen=True)
class AuxRayLogits:
    sample_ids: np.ndarray  # (N,) str
    logits: np.ndarray  # (N, 2, 21, 32) float32
    path: Path

    def rows_for(self, sample_ids: Sequence[str]) -> np.ndarray:
        """``(B, 2, 21, 32)`` float32 logits of ``sample_ids``; KitError naming a missing id."""
        index = {sid: i for i, sid in enumerate(self.sample_ids.tolist())}
        missing = [sid for sid in sample_ids if sid not in index]
        if missing:
            raise KitError(
                f"no auxiliary ray logits for {len(missing)} samples (e.g. {missing[0]})",
                path=self.path,
            )
        return self.logits[np.asarray([index[sid] for sid in sample_ids], dtype=np.int64)]

    def for_samples(self, sample_ids: Sequence[str]) -> torch.Tensor:
        """:meth:`rows_for` as a tensor (a batch's ``candidate_logits_aux``)."""
        return torch.from_numpy(self.rows_for(sample_ids))


def read_aux_ray_logits(path: str | Path) -> AuxRayLogits:
    """Read and check a side file (module docstring); KitError on bad input."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            ids = np.asarray(z["sample_ids"]).astype(str)
            logits = np.asarray(z["logits"], dtype=np.float32)
    except (OSError, ValueError, KeyError) as err:
        raise KitError(
            f"not an auxiliary ray-logit file (npz with sample_ids and logits): {err}", path=path
        ) from None
    if ids.ndim != 1 or logits.shape != (len(ids), *AUX_RAY_LOGITS_SHAPE):
        raise KitError(
            f"auxiliary ray logits must be (N, {', '.join(map(str, AUX_RAY_LOGITS_SHAPE))}) for "
            f"N = {len(ids)} sample ids, got {logits.shape}",
            path=path,
        )
    if len(np.unique(ids)) != len(ids):
        raise KitError("auxiliary ray logits: sample ids repeat", path=path)
    if not np.isfinite(logits).all():
        raise KitError("auxiliary ray logits hold non-finite values", path=path)
    return AuxRayLogits(ids, logits, path)
