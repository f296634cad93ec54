"""The dataset of a frozen-encoder model: cached encoder maps instead of images.

:class:`FeatureDataset` is :class:`~show3d_kit.datasets.field_dataset.FieldDataset`
(same rows, cameras and targets) whose samples carry ``features (T, 2, C, h, w)``
float32 from the feature store (:mod:`show3d_kit.features.store`) in
place of ``images``; the temporal window follows the frame store's rule.
:func:`dataset_for` picks the dataset a model needs and attaches the model's depth prior
(the D4RT hook, :mod:`show3d_kit.data.depth_prior`) to either.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from show3d_kit.data.depth_prior import DepthPrior
from show3d_kit.datasets.field_dataset import FieldDataset
from show3d_kit.errors import KitError
from show3d_kit.features.store import FeatureStore
from show3d_kit.models.encoders.image_encoder import FrozenEncoder


class FeatureDataset(FieldDataset):
    def __init__(
        self,
        df: pd.DataFrame,
        store: str | Path,
        *,
        features: str | Path,
        window: int,
        input_size_px: tuple[int, int],
        targets_only: bool = True,
        identity: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(
            df, store, window=window, input_size_px=input_size_px, targets_only=targets_only
        )
        self.features_path = Path(features)
        # refused here when made by another encoder than the model's (``identity``)
        self._features: FeatureStore | None = FeatureStore(self.features_path, identity)
        for sid, (subject, scene), frame in zip(self.sample_ids, self.recordings, self.frame_index):
            if not self.features.has(subject, scene, int(frame)):
                raise KitError(
                    f"sample {sid}: frame {int(frame)} of {subject}/{scene} has no cached features "
                    "(run `show3d-kit features` on the frame store after extracting it)",
                    path=self.features_path,
                )

    @property
    def features(self) -> FeatureStore:
        if self._features is None:  # opened lazily in each worker process
            self._features = FeatureStore(self.features_path)
        return self._features

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state["_features"] = None
        return state

    def __getitem__(self, i: int) -> dict[str, Any]:
        subject, scene = self.recordings[i]
        maps = self.features.window(subject, scene, int(self.frame_index[i]), self.window)
        return self.with_targets(i, {"features": torch.from_numpy(maps.astype(np.float32))})


def dataset_for(
    model: torch.nn.Module, df: pd.DataFrame, store: str | Path, *, targets_only: bool = True
) -> FieldDataset:
    """The dataset ``model`` reads: cached features for a frozen encoder, images otherwise."""
    kwargs: dict[str, Any] = {
        "window": int(model.window),  # type: ignore[arg-type]
        "input_size_px": tuple(model.input_size_px),  # type: ignore[arg-type]
        "targets_only": targets_only,
    }
    encoder = getattr(model, "backbone", None)
    ds: FieldDataset
    if isinstance(encoder, FrozenEncoder):
        ds = FeatureDataset(
            df, store, features=encoder.feature_store, identity=encoder.identity, **kwargs
        )
    else:
        ds = FieldDataset(df, store, **kwargs)
    prior = getattr(getattr(model, "config", None), "depth_prior_path", None)
    if prior:  # the D4RT hook's depth prior (show3d_kit/data/depth_prior.py), checked here
        ds.attach_depth_prior(DepthPrior(prior))
    return ds
