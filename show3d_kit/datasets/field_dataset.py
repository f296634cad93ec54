"""A torch Dataset over a manifest and the frame store, producing the model batch contract.

One topic: turning one manifest row into one sample of the batch contract (the window's
frames, the cameras, the targets in camera 0, the depth prior's maps) and fetching a batch
of them whole; the loader around it is :mod:`show3d_kit.datasets.batch_slots`'s.

For each row (a *target* row, with at least one hand's label, for training;
every row for prediction) it yields the stereo pairs of the variant's window
(the target frame ``f`` and ``f + stride * k``, ``k = -3..3`` for Temporal7; a
neighbour that was not stored is clamped to the nearest stored frame of the
recording), resized to the model's input size with the intrinsics rescaled by
:meth:`PinholeCamera.resized`, and the targets in the camera-0 frame:

- ``field_cam0 = R0^T field_world`` (a vector: no translation; docs/format.md "The label rule"),
- ``joints_cam0 = world_to_camera(T0, landmarks_world)``,
- ``T_cam0_from_cam = T0^-1 T_view`` with its translation in metres.

Images leave the workers as uint8 ``(T, 2, H, W)`` (a quarter of float32's bytes
through IPC, pinned memory and the host-to-device copy); the models turn them into
float in [0, 1] on their device (:func:`show3d_kit.models.batch.images_to_float`).
A batch is fetched whole (:meth:`FieldDataset.__getitems__`): its windows decoded and
resized straight into one tensor, in shared memory in a worker, and passed on uncopied
(:func:`make_loader`; ``benchmarks/bench_loader.py`` measures it against decoding alone).
A store smaller than a full-scale model input is refused: such frames are never upsampled.
The frame store and its formats: :mod:`show3d_kit.data.frame_store`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch.utils.data import DataLoader, Dataset, Sampler, default_collate, get_worker_info

from show3d_kit.constants import HANDS, MM_PER_M, NUM_JOINTS, OFFICIAL_BASELINE_INPUT_PX
from show3d_kit.data.depth_prior import DepthPrior
from show3d_kit.data.frame_store import FrameStore
from show3d_kit.data.schema import (
    camera_matrices,
    label_column,
    landmarks_column,
    manifest_metadata,
    read_manifest,
    stack_column,
)
from show3d_kit.datasets.batch_slots import SLOT_KEY, BatchSlots, shared_images
from show3d_kit.errors import KitError
from show3d_kit.geometry.camera import inverse_transform, rotation, world_to_camera

#: Manifest kinds the training and prediction stages read.
MANIFEST_KINDS = ("train", "eval", "clean", "raw")


def load_manifest(path: str | Path) -> pd.DataFrame:
    """A train/eval/clean/raw manifest (schema checked by :func:`read_manifest`)."""
    return read_manifest(path, MANIFEST_KINDS)


def check_train_side(path: str | Path, *, allow_eval_side: bool = False) -> None:
    """Refuse to train on the evaluation side of a split: a manifest ``split`` wrote knows its
    side (its ``show3d_kit.kind`` metadata, ``train`` or ``eval``, whatever the file's name)."""
    path = Path(path)
    if allow_eval_side or not path.is_file():
        return  # a missing or unreadable file: load_manifest says why
    try:
        kind = manifest_metadata(path)["kind"]
    except (OSError, ValueError):
        return
    if kind == "eval":
        raise KitError(
            "is the evaluation side of a split (kind 'eval'); training on it would score the "
            "model on its own training data: give the split's train.parquet, or pass "
            "--allow-eval-side to train on it anyway",
            path=path,
        )


def check_extracted(df: pd.DataFrame, store: FrameStore) -> None:
    """Every row's target frame must be in the store: one clear error naming the sample otherwise."""
    for sample_id, subject, scene, frame in zip(
        df["sample_id"], df["subject_id"], df["scene_id"], df["frame_index"]
    ):
        if not store.has(str(subject), str(scene), int(frame)):
            raise KitError(
                f"sample {sample_id}: frame {int(frame)} of {subject}/{scene} was never extracted into this store"
                " (run `show3d-kit extract` on this manifest)",
                path=store.path,
            )


def check_not_upsampled(store: FrameStore, input_size_px: tuple[int, int]) -> None:
    """A full-scale input is never fed upsampled frames: the store must be at least as large.

    Full scale: either side of the input at least :data:`OFFICIAL_BASELINE_INPUT_PX`
    (224, the smallest input of the full-scale rows; the DINOv3 rows take 512x512).
    The smoke configs' small inputs (64 to 160 px) may come from a smaller test store.
    """
    (sw, sh), (w, h) = store.size_px, input_size_px
    if max(w, h) < OFFICIAL_BASELINE_INPUT_PX or (sw >= w and sh >= h):
        return
    side = math.ceil(max(sw, sh) * max(w / sw, h / sh))
    raise KitError(
        f"the store holds {sw}x{sh} frames, smaller than the model input {w}x{h}: they would be"
        f" upsampled; extract a store with --size {w}x{h} (the model's input) or --max-side"
        f" {side} or more (make ... SCALE=full)",
        path=store.path,
    )


def camera_targets(df: pd.DataFrame, input_size_px: tuple[int, int]) -> dict[str, np.ndarray]:
    """Per-row arrays of the batch contract that need no images (float32 / bool, numpy)."""
    width, height = int(input_size_px[0]), int(input_size_px[1])
    n = len(df)
    K_px = np.zeros((n, 2, 3, 3))
    T_world = np.zeros((n, 2, 4, 4))
    for v, cam in enumerate(("cam0", "cam1")):
        K_native, T = camera_matrices(df, cam)
        T_world[:, v] = T
        sx = width / df[f"{cam}_width_px"].to_numpy().astype(np.float64)
        sy = height / df[f"{cam}_height_px"].to_numpy().astype(np.float64)
        # PinholeCamera.resized, vectorised over rows (checked against it in the tests).
        K = K_native.copy()
        K[:, 0, 0] *= sx
        K[:, 1, 1] *= sy
        K[:, 0, 2] = (K_native[:, 0, 2] + 0.5) * sx - 0.5
        K[:, 1, 2] = (K_native[:, 1, 2] + 0.5) * sy - 0.5
        K_px[:, v] = K
    T0 = T_world[:, 0]
    T_cam0_from = inverse_transform(T0)[:, None] @ T_world
    T_cam0_from[..., :3, 3] /= MM_PER_M
    T_cam0_from[:, 0] = np.eye(4)
    R0 = rotation(T0)
    field = np.zeros((n, 2, NUM_JOINTS, 3))
    joints = np.zeros((n, 2, NUM_JOINTS, 3))
    has_target = np.zeros((n, 2), dtype=bool)
    has_joints = np.zeros((n, 2), dtype=bool)
    R0t = np.swapaxes(R0, -1, -2)[:, None]
    for h, hand in enumerate(HANDS):
        f_world, present = stack_column(df, label_column(hand))
        f_cam = (R0t @ np.nan_to_num(f_world)[..., None])[..., 0]
        field[:, h] = np.where(present[:, None, None], f_cam, 0.0)
        has_target[:, h] = present
        l_world, l_present = stack_column(df, landmarks_column(hand))
        l_cam = world_to_camera(T0[:, None], np.nan_to_num(l_world))
        ok = l_present & np.isfinite(l_world).all(axis=(1, 2))
        joints[:, h] = np.where(ok[:, None, None], l_cam, 0.0)
        has_joints[:, h] = ok
    return {
        "K_px": K_px.astype(np.float32),
        "T_cam0_from_cam_m": T_cam0_from.astype(np.float32),
        "R_world_from_cam0": R0.astype(np.float32),
        "field_cam0_mm": field.astype(np.float32),
        "has_target": has_target,
        "joints_cam0_mm": joints.astype(np.float32),
        "has_joints": has_joints,
    }


class FieldDataset(Dataset):
    """Rows of a manifest as samples of the model batch contract (docs/training.md, "Batch").

    ``targets_only``: keep only rows with at least one hand's label (training);
    otherwise every row (prediction). ``sample["row"]`` is the row's position in
    the manifest as given.
    """

    def __init__(
        self,
        df: pd.DataFrame,
        store: str | Path,
        *,
        window: int,
        input_size_px: tuple[int, int],
        targets_only: bool = True,
    ) -> None:
        self.store_path = Path(store)
        self._store: FrameStore | None = FrameStore(self.store_path)
        #: The batch buffers of the FieldLoader iterating this dataset (set by it, in its
        #: process, before its workers start).
        self._slots: BatchSlots | None = None
        self.window = int(window)
        self.input_size_px = (int(input_size_px[0]), int(input_size_px[1]))
        if targets_only:
            keep = np.zeros(len(df), dtype=bool)
            for hand in HANDS:
                keep |= df[label_column(hand)].notna().to_numpy()
            rows = np.flatnonzero(keep)
        else:
            rows = np.arange(len(df))
        self.rows = rows
        sub = df.iloc[rows].reset_index(drop=True)
        self.sample_ids = sub["sample_id"].to_numpy().astype(str)
        self.object_aliases = sub["object_alias"].to_numpy().astype(str)
        self.recordings = list(zip(sub["subject_id"].astype(str), sub["scene_id"].astype(str)))
        self.frame_index = sub["frame_index"].to_numpy().astype(np.int64)
        check_not_upsampled(self.store, self.input_size_px)
        if self.store.meta.window < self.window:
            raise KitError(
                f"the store was extracted with window {self.store.meta.window}, the model needs"
                f" {self.window} (its neighbours are not stored); extract with --window {self.window}",
                path=self.store_path,
            )
        check_extracted(sub, self.store)
        self.arrays = camera_targets(sub, self.input_size_px)
        #: The D4RT hook's depth prior (:meth:`attach_depth_prior`); None: the batch has none.
        self.depth_prior: DepthPrior | None = None
        self._rows_df = sub

    def attach_depth_prior(self, prior: DepthPrior) -> None:
        """Serve each sample's ``depth_prior_maps (2, 2, H, W)`` (views; depth mm, reliability) at
        the model's input size; refused (one line) unless ``prior`` covers every row with
        the rows' own intrinsics (:meth:`DepthPrior.check_rows`)."""
        prior.check_rows(self._rows_df)
        self.depth_prior = prior

    def prior_maps(self, i: int) -> np.ndarray:
        """Sample ``i``'s depth-prior maps ``(2, 2, H, W)`` float32 at the input size."""
        assert self.depth_prior is not None
        subject, scene = self.recordings[i]
        return self.depth_prior.maps(subject, scene, int(self.frame_index[i]), self.input_size_px)

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def store(self) -> FrameStore:
        if self._store is None:  # opened lazily in each worker process
            self._store = FrameStore(self.store_path)
        return self._store

    def __getstate__(self) -> dict[str, Any]:  # workers open their own memory maps
        state = dict(self.__dict__)
        state["_store"] = None
        return state

    def images(self, i: int, out: np.ndarray | None = None) -> np.ndarray:
        """``(T, 2, H, W)`` uint8 at the model's input size (the model makes it float on its
        device), decoded and resized straight into ``out`` when given."""
        subject, scene = self.recordings[i]
        return self.store.window(
            subject,
            scene,
            int(self.frame_index[i]),
            self.window,
            size_px=self.input_size_px,
            out=out,
        )

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.with_targets(i, {"images": torch.from_numpy(self.images(i))})

    def with_targets(self, i: int, sample: dict[str, Any]) -> dict[str, Any]:
        """Sample ``i``'s cameras, targets, depth-prior maps and row, added to ``sample``
        (which holds what the model reads of its pixels: images, or cached features)."""
        for key, value in self.arrays.items():
            sample[key] = torch.from_numpy(value[i])
        if self.depth_prior is not None:
            sample["depth_prior_maps"] = torch.from_numpy(self.prior_maps(i))
        sample["row"] = torch.tensor(int(self.rows[i]), dtype=torch.int64)
        return sample

    @property
    def decodes_batches(self) -> bool:
        """Whether :meth:`__getitems__` decodes a batch's windows into one images tensor
        (this class's samples) or fetches sample by sample (a subclass with samples of its
        own, cached features: no images, so no pooled image buffers either)."""
        return type(self).__getitem__ is FieldDataset.__getitem__

    def __getitems__(self, indices: list[int]) -> list[dict[str, Any]]:
        """The samples of one batch, fetched together (the DataLoader calls this).

        Every window is decoded and resized straight into one batch tensor, allocated in
        shared memory in a worker process (the batch leaves through it, uncopied); the
        other arrays are gathered at once and stay numpy, which pickles with the batch
        (a tensor would leave through a shared-memory file of its own, each handed over
        on a socket: ten a batch cost the main process twice the time of one).
        :func:`make_loader`'s collate passes that batch on and its loader makes the
        arrays tensors in the main process; any other collate sees the usual list of
        samples (views into it). A subclass with samples of its own (cached features)
        is fetched sample by sample."""
        if not self.decodes_batches:
            return [self[i] for i in indices]  # type: ignore[return-value]
        idx = np.asarray(indices, dtype=np.int64)
        width, height = self.input_size_px
        shape = (len(idx), self.window, 2, height, width)
        worker = get_worker_info()
        slot = -1
        if worker is None:
            images = torch.empty(shape, dtype=torch.uint8)
        elif self._slots is not None:  # a buffer the loader's process mapped, reused
            images, slot = self._slots.take(worker.id, shape)
        else:  # allocated in shared memory
            images = shared_images(shape)
        pixels = images.numpy()
        for b, i in enumerate(idx):
            self.images(int(i), out=pixels[b])
        batch: dict[str, Any] = {"images": images}
        for key, value in self.arrays.items():
            batch[key] = value[idx]
        if self.depth_prior is not None:
            batch["depth_prior_maps"] = np.stack([self.prior_maps(int(i)) for i in idx])
        batch["row"] = self.rows[idx].astype(np.int64)
        samples = _Samples(batch)
        if worker is not None and slot >= 0:  # the images stay in the buffer: only its name
            samples.slot = (worker.id, slot, shape)  # goes (FieldLoader puts them back)
        return samples


class _Samples(list):
    """A batch's samples (a list of dicts, as ``default_collate`` takes them) that also
    holds them collated (``batch``: every key stacked, as ``default_collate`` stacks
    them, the images a tensor and the other arrays numpy)."""

    def __init__(self, batch: dict[str, Any]) -> None:
        n = len(batch["row"])
        super().__init__({k: v[b] for k, v in batch.items()} for b in range(n))
        self.batch = batch
        #: ``(worker id, slot, shape)`` of the images' buffer (:class:`BatchSlots`), if pooled.
        self.slot: tuple[int, int, tuple[int, ...]] | None = None


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """``default_collate``, but a batch that :meth:`FieldDataset.__getitems__` collated
    already is passed on as it is (its images written once, where they were decoded)."""
    if isinstance(samples, _Samples):
        if samples.slot is None:
            return samples.batch
        without = {k: v for k, v in samples.batch.items() if k != "images"}
        return {SLOT_KEY: samples.slot, **without}
    return default_collate(samples)


def as_tensors(batch: dict[str, Any]) -> dict[str, Any]:
    """The batch with its numpy arrays as tensors (shared, not copied)."""
    return {k: torch.from_numpy(v) if isinstance(v, np.ndarray) else v for k, v in batch.items()}


class FieldLoader(DataLoader):
    """A DataLoader whose batches' numpy arrays (:meth:`FieldDataset.__getitems__`)
    become tensors in the process that iterates it: every value a tensor, as
    ``default_collate`` gives them."""

    def __init__(self, dataset: Any, *args: Any, **kwargs: Any) -> None:
        super().__init__(dataset, *args, **kwargs)
        self._slots: BatchSlots | None = None
        pooled = isinstance(dataset, FieldDataset) and dataset.decodes_batches
        if pooled and self.num_workers > 0 and self.collate_fn is collate:
            # The batches in flight (prefetch), the one handed out and the one before it
            # (still held by the caller while it asks for the next), one spare.
            slots = (self.prefetch_factor or 2) + 3
            self._slots = BatchSlots(self.num_workers, slots, self._batch_nbytes(dataset))

    def _batch_nbytes(self, dataset: FieldDataset) -> int | None:
        """The bytes of the largest batch's images (None: the batch size is not known)."""
        size = self.batch_size or getattr(self.batch_sampler, "batch_size", None)
        if not isinstance(size, int) or size < 1:
            return None
        width, height = dataset.input_size_px
        return size * dataset.window * 2 * height * width

    def __iter__(self) -> Iterator[dict[str, Any]]:  # type: ignore[override]
        slots = self._slots
        for batch in self._batches():
            if slots is None:
                yield as_tensors(batch)
                continue
            slots.release_expired()
            name = batch.pop(SLOT_KEY, None)
            batch = as_tensors(batch)
            if name is not None:  # the images in a buffer of this process's: put back
                images = slots.receive(int(name[0]), int(name[1]), tuple(name[2]))
                if self.pin_memory:  # the DataLoader pinned the rest without them
                    images = images.pin_memory()
                batch = {"images": images, **batch}
                del images
            del name
            yield batch

    def _batches(self) -> Iterator[dict[str, Any]]:
        """The DataLoader's iterator, its workers forked with OpenCV on one thread (one
        worker, one core). Set here, in this process, around the fork: OpenCV's thread
        count changed inside a forked worker deadlocks (its pool's locks are copied
        without the threads that held them)."""
        if self.num_workers == 0:
            return super().__iter__()
        import cv2

        before = cv2.getNumThreads()
        cv2.setNumThreads(1)
        if self._slots is not None:  # the workers forked now use this loader's buffers
            self.dataset._slots = self._slots  # type: ignore[attr-defined]
        try:
            return super().__iter__()
        finally:
            cv2.setNumThreads(before)
            if self._slots is not None:  # and only they: another loader's workers do not
                self.dataset._slots = None  # type: ignore[attr-defined]


def _seed_worker(worker_id: int) -> None:
    """A worker's start: seeded (OpenCV's one thread is set before the fork:
    :meth:`FieldLoader._batches`)."""
    import random

    seed = torch.initial_seed() % (2**32)
    np.random.seed(seed)
    random.seed(seed)


def make_loader(
    dataset: FieldDataset,
    *,
    batch_sampler: Sampler | None = None,
    batch_size: int | None = None,
    workers: int,
    seed: int,
    pin_memory: bool,
) -> DataLoader:
    """A DataLoader that keeps the model busy: worker processes, pinned memory on CUDA, seeded workers."""
    gen = torch.Generator().manual_seed(int(seed))
    kwargs: dict[str, Any] = {
        "num_workers": int(workers),
        "pin_memory": bool(pin_memory),
        "worker_init_fn": _seed_worker,
        "generator": gen,
        "collate_fn": collate,
    }
    if workers > 0:
        kwargs["persistent_workers"] = True
        kwargs["prefetch_factor"] = 4
    if batch_sampler is not None:
        return FieldLoader(dataset, batch_sampler=batch_sampler, **kwargs)
    return FieldLoader(dataset, batch_size=batch_size, shuffle=False, drop_last=False, **kwargs)
