"""The training Dataset: the batch contract, camera-0 targets, windows, resizing, bad stores.

Also holds the small builders (a hand-made train manifest and frame store) that
tests/test_train.py reuses.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch

from show3d_kit.constants import NUM_JOINTS
from show3d_kit.data.schema import write_manifest
from show3d_kit.datasets.field_dataset import FieldDataset, load_manifest
from show3d_kit.errors import KitError
from show3d_kit.geometry.camera import (
    PinholeCamera,
    camera_to_world,
    inverse_transform,
    rotate_vectors,
)
from tests.handmade_mirror import random_rotation  # noqa: E402
from tests.manifest_rows import camera_columns, frame_columns, hand_columns

NATIVE_W, NATIVE_H = 64, 80
STORE_W, STORE_H = 32, 40
STRIDE = 6


def _pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = rng.normal(scale=300.0, size=3)
    return T


def make_rows(
    rng: np.random.Generator, recordings: int = 2, frames: int = 12, unlabelled_every: int = 5
) -> pd.DataFrame:
    """Rows of a train manifest: random calibrated stereo rigs, hands in front of camera 0."""
    rows = []
    for r in range(recordings):
        subject, scene = f"SUB{r:03d}", f"obj{r}_1"
        for k in range(frames):
            frame = k * STRIDE
            T0 = _pose(rng)
            rel = np.eye(4)
            rel[:3, :3] = random_rotation(rng) if rng.random() < 0.5 else np.eye(3)
            rel[:3, 3] = [60.0, 5.0, -3.0]
            T1 = T0 @ rel
            row = frame_columns(subject, scene, frame, with_clip=True)
            for cam, T in (("cam0", T0), ("cam1", T1)):
                row |= camera_columns(
                    cam,
                    fx_px=50.0 + rng.random(),
                    fy_px=51.0 + rng.random(),
                    cx_px=31.5 + rng.normal(),
                    cy_px=39.5 + rng.normal(),
                    width_px=NATIVE_W,
                    height_px=NATIVE_H,
                    T_world_from_cam_mm=T,
                )
            for h, hand in enumerate(("left", "right")):
                joints_cam = rng.normal(scale=30.0, size=(NUM_JOINTS, 3)) + [
                    (-1) ** (h + 1) * 60.0,
                    0.0,
                    400.0,
                ]
                joints_world = camera_to_world(T0, joints_cam)
                field_world = rng.normal(scale=40.0, size=(NUM_JOINTS, 3))
                missing = unlabelled_every and (k + h) % unlabelled_every == 0
                both_missing = unlabelled_every and k % (2 * unlabelled_every) == 3
                row |= hand_columns(
                    hand,
                    confidence=0.9,
                    landmarks_world_mm=None if (h == 1 and missing) else joints_world,
                    to_object_mm=None if (missing or both_missing) else field_world,
                )
            rows.append(row)
    return pd.DataFrame(rows)


def make_store(
    root: Path,
    df: pd.DataFrame,
    rng: np.random.Generator,
    *,
    skip: set[str] = frozenset(),
    high: int = 256,
) -> Path:
    """A frame store holding every row's frame (random uint8 frames below ``high``) except recordings in ``skip``."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "store.json").write_text(
        json.dumps(
            {
                "width_px": STORE_W,
                "height_px": STORE_H,
                "source_width_px": NATIVE_W,
                "source_height_px": NATIVE_H,
                "stride": STRIDE,
                "window": 7,
            }
        )
    )
    for (subject, scene), group in df.groupby(["subject_id", "scene_id"]):
        if f"{subject}/{scene}" in skip:
            continue
        folder = root / subject / scene
        folder.mkdir(parents=True)
        frames = sorted(int(f) for f in group["frame_index"])
        for view in ("headset0", "headset1"):
            np.save(
                folder / f"{view}.npy",
                rng.integers(0, high, size=(len(frames), STORE_H, STORE_W), dtype=np.uint8),
            )
        (folder / "frames.json").write_text(json.dumps(frames))
    return root


def make_split(tmp: Path, seed: int = 0, **kwargs) -> tuple[Path, Path, pd.DataFrame]:
    """``(train.parquet, STORE, rows)`` in ``tmp``."""
    rng = np.random.default_rng(seed)
    df = make_rows(rng, **kwargs)
    manifest = tmp / "train.parquet"
    write_manifest(df, manifest, "train", view_rule="headset0")
    store = make_store(tmp / "store", df, rng)
    return manifest, store, df


@pytest.fixture()
def split(tmp_path: Path):
    return make_split(tmp_path)


def test_contract_shapes_and_target_rows(split) -> None:
    manifest, store, df = split
    df = load_manifest(manifest)
    ds = FieldDataset(df, store, window=7, input_size_px=(STORE_W, STORE_H))
    labelled = df["left_to_object_mm"].notna() | df["right_to_object_mm"].notna()
    assert 0 < len(ds) == int(labelled.sum()) < len(df)
    sample = ds[0]
    assert (
        sample["images"].shape == (7, 2, STORE_H, STORE_W) and sample["images"].dtype == torch.uint8
    )
    assert sample["K_px"].shape == (2, 3, 3)
    assert sample["T_cam0_from_cam_m"].shape == (2, 4, 4)
    assert sample["R_world_from_cam0"].shape == (3, 3)
    assert sample["field_cam0_mm"].shape == (2, NUM_JOINTS, 3)
    assert sample["has_target"].dtype == torch.bool and sample["has_joints"].dtype == torch.bool
    every = FieldDataset(df, store, window=1, input_size_px=(STORE_W, STORE_H), targets_only=False)
    assert len(every) == len(df)
    assert every[3]["images"].shape == (1, 2, STORE_H, STORE_W)
    loader = torch.utils.data.DataLoader(ds, batch_size=4)
    batch = next(iter(loader))
    assert batch["images"].shape == (4, 7, 2, STORE_H, STORE_W)
    assert batch["images"].dtype == torch.uint8  # uint8 through the loader, float on the device


def test_targets_in_camera0(split) -> None:
    manifest, store, df = split
    df = load_manifest(manifest)
    ds = FieldDataset(df, store, window=1, input_size_px=(16, 20), targets_only=False)
    checked = 0
    for i in range(len(df)):
        s = ds[i]
        row = df.iloc[i]
        T0 = np.asarray(row["cam0_T_world_from_cam_mm"]).reshape(4, 4)
        T1 = np.asarray(row["cam1_T_world_from_cam_mm"]).reshape(4, 4)
        R0 = s["R_world_from_cam0"].double().numpy()
        np.testing.assert_allclose(R0, T0[:3, :3], atol=1e-6)
        for h, hand in enumerate(("left", "right")):
            label = row[f"{hand}_to_object_mm"]
            assert bool(s["has_target"][h]) == (label is not None)
            if label is not None:
                back = rotate_vectors(T0[:3, :3], s["field_cam0_mm"][h].double().numpy())
                np.testing.assert_allclose(back, np.asarray(label).reshape(21, 3), atol=1e-3)
                checked += 1
            else:
                assert float(s["field_cam0_mm"][h].abs().sum()) == 0.0
            lm = row[f"{hand}_landmarks_world_mm"]
            assert bool(s["has_joints"][h]) == (lm is not None)
            if lm is not None:
                back = camera_to_world(T0, s["joints_cam0_mm"][h].double().numpy())
                np.testing.assert_allclose(back, np.asarray(lm).reshape(21, 3), atol=1e-2)
        rel = inverse_transform(T0) @ T1
        T = s["T_cam0_from_cam_m"].double().numpy()
        np.testing.assert_allclose(T[0], np.eye(4), atol=1e-7)
        np.testing.assert_allclose(T[1][:3, :3], rel[:3, :3], atol=1e-6)
        np.testing.assert_allclose(T[1][:3, 3], rel[:3, 3] / 1000.0, atol=1e-6)
        for v, cam in enumerate(("cam0", "cam1")):
            native = PinholeCamera(
                row[f"{cam}_fx_px"],
                row[f"{cam}_fy_px"],
                row[f"{cam}_cx_px"],
                row[f"{cam}_cy_px"],
                NATIVE_W,
                NATIVE_H,
                T0,
            )
            np.testing.assert_allclose(
                s["K_px"][v].double().numpy(), native.resized(16, 20).K, atol=1e-4
            )
    assert checked > 10


def test_window_frames_and_clamping(split) -> None:
    manifest, store, df = split
    df = load_manifest(manifest)
    ds = FieldDataset(df, store, window=7, input_size_px=(STORE_W, STORE_H), targets_only=False)
    rec = np.load(store / "SUB000" / "obj0_1" / "headset1.npy")
    frames = json.loads((store / "SUB000" / "obj0_1" / "frames.json").read_text())
    for i in (0, 5, 11):  # first frame (clamped before), middle, last (clamped after)
        f = int(df["frame_index"].iloc[i])
        imgs = ds[i]["images"].numpy()
        for t, k in enumerate(range(-3, 4)):
            want = min(max(f + STRIDE * k, frames[0]), frames[-1])
            np.testing.assert_array_equal(imgs[t, 1], rec[frames.index(want)])


def test_resized_images(split) -> None:
    manifest, store, df = split
    df = load_manifest(manifest)
    ds = FieldDataset(df, store, window=1, input_size_px=(16, 24), targets_only=False)
    img = ds[2]["images"].numpy()
    assert img.shape == (1, 2, 24, 16)
    row = np.load(store / "SUB000" / "obj0_1" / "headset0.npy")[2]
    np.testing.assert_array_equal(
        img[0, 0], cv2.resize(row, (16, 24), interpolation=cv2.INTER_AREA)
    )


def test_never_extracted_is_one_clear_error(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    df = make_rows(rng)
    manifest = tmp_path / "train.parquet"
    write_manifest(df, manifest, "train", view_rule="headset0")
    store = make_store(tmp_path / "store", df, rng, skip={"SUB001/obj1_1"})
    with pytest.raises(KitError, match=r"sample SUB001/obj1_1:000000.*never extracted") as err:
        FieldDataset(load_manifest(manifest), store, window=1, input_size_px=(16, 20))
    assert str(store) in str(err.value) and "\n" not in str(err.value)
    # a frame missing from an extracted recording
    frames_path = store / "SUB000" / "obj0_1" / "frames.json"
    frames_path.write_text(json.dumps([f + 1 for f in json.loads(frames_path.read_text())]))
    with pytest.raises(KitError, match=r"sample SUB000/obj0_1:000000: frame 0 .*never extracted"):
        FieldDataset(load_manifest(manifest), store, window=1, input_size_px=(16, 20))
    with pytest.raises(KitError, match="not a frame store"):
        FieldDataset(
            load_manifest(manifest), tmp_path / "nowhere", window=1, input_size_px=(16, 20)
        )


@pytest.mark.parametrize("workers", [0, 1])
def test_loader_batches_equal_the_default_collate_of_samples(split, workers: int) -> None:
    """make_loader's batches (decoded straight into one tensor, in shared memory in a
    worker; small arrays made tensors in this process) are default_collate's batches of
    the same samples: same keys, dtypes, shapes and values. The input (32x32 from a 32x40
    store) takes resize_area's fast path."""
    from torch.utils.data import BatchSampler, DataLoader, SequentialSampler, default_collate

    from show3d_kit.datasets.field_dataset import make_loader

    manifest, store, _ = split
    ds = FieldDataset(load_manifest(manifest), store, window=7, input_size_px=(STORE_W, 32))
    batches = BatchSampler(SequentialSampler(ds), batch_size=3, drop_last=False)
    loader = make_loader(ds, batch_sampler=batches, workers=workers, seed=0, pin_memory=False)
    plain = DataLoader(ds, batch_size=3)  # the default collate over __getitems__'s samples
    seen = 0
    for got, other, idx in zip(loader, plain, batches, strict=True):
        want = default_collate([ds[i] for i in idx])
        for ref in (got, other):
            assert ref.keys() == want.keys()
            for key, value in want.items():
                assert isinstance(ref[key], torch.Tensor), key
                assert ref[key].dtype == value.dtype and ref[key].shape == value.shape, key
                assert torch.equal(ref[key], value), key
        seen += len(idx)
    assert seen == len(ds) and got["images"].shape[1:] == (7, 2, 32, STORE_W)


@pytest.mark.parametrize("hold", [True, False])
def test_loader_reuses_a_batch_buffer_only_once_its_batch_is_gone(split, hold: bool) -> None:
    """A worker writes a batch into one of the buffers this process mapped again only after
    this process dropped every tensor of the batch it held there: batches kept (all of them,
    over two epochs of persistent workers) keep their pixels, and once every buffer is held
    the later batches come in new shared-memory files; batches dropped free their buffers,
    so that every batch comes through one (only its name crosses the process boundary)."""
    from torch.utils.data import BatchSampler, SequentialSampler

    from show3d_kit.datasets import batch_slots as slots_module
    from show3d_kit.datasets.field_dataset import make_loader

    manifest, store, _ = split
    ds = FieldDataset(load_manifest(manifest), store, window=7, input_size_px=(STORE_W, 32))
    batches = BatchSampler(SequentialSampler(ds), batch_size=1, drop_last=False)
    loader = make_loader(ds, batch_sampler=batches, workers=1, seed=0, pin_memory=False)
    assert loader._slots is not None and loader._slots.slot_nbytes == 7 * 2 * 32 * STORE_W
    received: list[int] = []
    receive = slots_module.BatchSlots.receive

    def record(self, worker: int, slot: int, shape: tuple[int, ...]) -> torch.Tensor:
        received.append(slot)
        return receive(self, worker, slot, shape)

    kept = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(slots_module.BatchSlots, "receive", record)
        for _ in range(2):
            for got, idx in zip(loader, batches, strict=True):
                view = got["images"][0, 3]  # a view keeps the buffer's storage alive too
                if hold:
                    kept.append((view, idx[0]))
                del got, view
    for view, i in kept:
        assert torch.equal(view, ds[i]["images"][3])
    capacity = loader._slots.free.shape[1]
    assert 2 * len(ds) > capacity
    if hold:  # every buffer kept: the later batches went to new files
        assert sorted(received) == list(range(capacity))
    else:
        assert len(received) == 2 * len(ds) and len(set(received)) < len(received)


def test_a_pooled_batch_leaves_its_worker_without_its_images(split) -> None:
    """What a worker sends for a batch in a buffer: its name and the small arrays, no image
    tensor (a tensor would go through a shared-memory file and a descriptor of its own)."""
    import pickle

    from show3d_kit.datasets.batch_slots import SLOT_KEY, BatchSlots
    from show3d_kit.datasets.field_dataset import collate

    manifest, store, _ = split
    ds = FieldDataset(load_manifest(manifest), store, window=7, input_size_px=(STORE_W, 32))
    ds._slots = BatchSlots(1, 2, 2 * 7 * 2 * 32 * STORE_W)

    class Worker:
        id = 0

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("show3d_kit.datasets.field_dataset.get_worker_info", lambda: Worker())
        sent = collate(ds.__getitems__([0, 1]))
    assert "images" not in sent and sent[SLOT_KEY] == (0, 0, (2, 7, 2, 32, STORE_W))
    assert len(pickle.dumps(sent)) < 0.25 * 2 * 7 * 2 * 32 * STORE_W
    images = ds._slots.receive(0, 0, (2, 7, 2, 32, STORE_W))
    assert torch.equal(images[1], ds[1]["images"]) and torch.equal(images[0], ds[0]["images"])
    assert ds._slots.free[0].tolist() == [0, 1]  # taken until its tensor is gone
    del images
    ds._slots.release_expired()
    assert ds._slots.free[0].tolist() == [1, 1]


WORKER_AFTER_BUSY_OPENCV = """
import cv2, numpy as np, torch
from show3d_kit.datasets.field_dataset import FieldLoader, _seed_worker

cv2.setNumThreads(4)
for _ in range(20):  # OpenCV's thread pool running in this process before the fork
    cv2.resize(np.zeros((2048, 2048), np.uint8), (1024, 1024), interpolation=cv2.INTER_AREA)

class Frames(torch.utils.data.Dataset):
    def __len__(self):
        return 4
    def __getitem__(self, i):
        small = cv2.resize(np.full((64, 64), i, np.uint8), (32, 32), interpolation=cv2.INTER_AREA)
        return {"x": small, "threads": np.int64(cv2.getNumThreads())}

for epoch in range(2):
    loader = FieldLoader(Frames(), batch_size=2, num_workers=1, worker_init_fn=_seed_worker)
    batches = list(loader)
    assert [int(b["x"][0, 0, 0]) for b in batches] == [0, 2], batches
    assert {int(t) for b in batches for t in b["threads"]} == {1}
assert cv2.getNumThreads() == 4  # this process keeps its own setting
print("ok")
"""


def test_a_worker_forked_while_opencv_runs_threads_does_not_hang() -> None:
    """A loader worker forked from a process whose OpenCV thread pool is busy starts, runs
    OpenCV on one thread, and delivers its batches (setting the thread count inside the
    forked worker deadlocked in OpenCV's pool)."""
    import subprocess
    import sys

    res = subprocess.run(
        [sys.executable, "-c", WORKER_AFTER_BUSY_OPENCV],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"
