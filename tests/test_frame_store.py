"""The frame store cannot lie: one unit per recording, checked on every read, formats, space."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from show3d_kit.data import extract as E
from show3d_kit.data.frame_store import FrameStore, resize_area
from show3d_kit.data.ingest import ingest
from show3d_kit.data.schema import read_manifest, write_manifest
from show3d_kit.errors import KitError
from tests import handmade_mirror as hm

REPO = Path(__file__).resolve().parents[1]

#: Runs an extraction in a child process that SIGKILLs itself at ``point``:
#: "view" right after headset0 of a recording is written (headset1 not yet),
#: "swap" between the two renames that swap the new version in.
KILLER = """
import os, signal, sys
from show3d_kit.data import extract as E
point = sys.argv[4]
if point == "view":
    real_write = E.write_view
    def write_view(folder, view, frames, fmt):
        n = real_write(folder, view, frames, fmt)
        if view == "headset0":
            os.kill(os.getpid(), signal.SIGKILL)
        return n
    E.write_view = write_view
else:
    real_replace = os.replace
    calls = []
    def replace(a, b):
        calls.append(a)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGKILL)
        real_replace(a, b)
    E.os.replace = replace
request = E.ExtractRequest(sys.argv[1], sys.argv[2], root=sys.argv[3], window=1, max_side=0)
E.extract(request, progress=False)
"""


@pytest.fixture(scope="module")
def mirror(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("mirror")
    info = hm.write(root)
    raw = root.parent / "raw.parquet"
    ingest(root, info["manifest"], raw, fps=10, progress=False)
    return root, raw


def _subset(raw: Path, out: Path, last_frame: int) -> Path:
    df = read_manifest(raw, ("raw",))
    write_manifest(
        df[df["frame_index"] <= last_frame].reset_index(drop=True), out, "raw", view_rule="headset0"
    )
    return out


def _assert_consistent(store: Path, scene: str) -> list[int]:
    """Every row of both views shows the frame ``frames.json`` says (headset1 = headset0 + 100)."""
    fs = FrameStore(store)
    frames = json.loads((store / hm.SUBJECT / scene / "frames.json").read_text())
    for f in frames:
        a = float(fs.get(hm.SUBJECT, scene, "headset0", f).mean())
        b = float(fs.get(hm.SUBJECT, scene, "headset1", f).mean())
        assert abs(a - (7 * f) % 256) < 6 and abs(b - (7 * f + 100) % 256) < 6, (f, a, b)
    return frames


@pytest.mark.parametrize("point", ["view", "swap"])
def test_killed_reextraction_is_never_served_mixed(mirror, tmp_path, point) -> None:
    root, raw = mirror
    store = tmp_path / "store"
    scene = sorted(hm.SCENES)[0]  # the first recording extract writes, where the kill falls
    subset = _subset(raw, tmp_path / "a.parquet", 12)
    first = E.extract(
        E.ExtractRequest(subset, store, root=root, window=1, max_side=0), progress=False
    )
    assert first["extracted"] == 2
    old = _assert_consistent(store, scene)
    assert max(old) == 12
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run(
        [sys.executable, "-c", KILLER, str(raw), str(store), str(root), point],
        env=env,
        capture_output=True,
        text=True,
    )
    assert res.returncode == -9, res.stderr  # really killed mid-way
    folder = store / hm.SUBJECT / scene
    if point == "view":  # the previous complete version, untouched
        assert _assert_consistent(store, scene) == old
    else:  # between the renames: no version at all, and a reader says so
        assert not folder.exists()
        with pytest.raises(KitError, match="never extracted"):
            FrameStore(store).get(hm.SUBJECT, scene, "headset0", 0)
    assert list((store / hm.SUBJECT).glob(".*.extract-*"))  # the kill's leftovers
    again = E.extract(E.ExtractRequest(raw, store, root=root, window=1, max_side=0), progress=False)
    assert again["extracted"] == 2 and again["skipped"] == 0
    new = _assert_consistent(store, scene)
    assert set(old) < set(new) and max(new) == 30
    assert not list((store / hm.SUBJECT).glob(".*"))  # leftovers removed


def test_wrong_row_count_is_refused_and_extract_repairs_it(mirror, tmp_path) -> None:
    from show3d_kit.datasets.field_dataset import FieldDataset, load_manifest

    root, raw = mirror
    store = tmp_path / "store"
    E.extract(E.ExtractRequest(raw, store, root=root, window=1, max_side=0), progress=False)
    view = store / hm.SUBJECT / hm.SCENES[1] / "headset1.npy"
    np.save(view, np.load(view)[:-1])  # a view one row short of frames.json
    with pytest.raises(KitError) as err:
        FieldDataset(load_manifest(raw), store, window=1, input_size_px=(hm.W, hm.H))
    line = str(err.value)
    assert "\n" not in line and f"recording {hm.SUBJECT}/{hm.SCENES[1]}" in line
    assert "headset1.npy has 5 rows, frames.json lists 6" in line
    said: list[str] = []
    request = E.ExtractRequest(raw, store, root=root, window=1, max_side=0)
    counts = E.extract(request, progress=False, announce=said.append)
    assert counts["extracted"] == 1 and counts["redone"] == 1 and counts["skipped"] == 1
    assert any("redoing" in s and hm.SCENES[1] in s for s in said)
    _assert_consistent(store, hm.SCENES[1])
    ds = FieldDataset(load_manifest(raw), store, window=1, input_size_px=(hm.W, hm.H))
    assert len(ds) > 0


def test_compact_formats_hold_the_same_frames(mirror, tmp_path) -> None:
    root, raw = mirror
    stores = {}
    for fmt in ("npy", "png", "jpeg"):
        stores[fmt] = tmp_path / fmt
        E.extract(
            E.ExtractRequest(raw, stores[fmt], root=root, max_side=0, store_format=fmt),
            progress=False,
        )
        assert json.loads((stores[fmt] / "store.json").read_text())["format"] == fmt
    plain, png, jpeg = (FrameStore(stores[f]) for f in ("npy", "png", "jpeg"))
    for scene in hm.SCENES:
        a = plain.window(hm.SUBJECT, scene, 18, 7)
        np.testing.assert_array_equal(png.window(hm.SUBJECT, scene, 18, 7), a)  # lossless
        diff = np.abs(jpeg.window(hm.SUBJECT, scene, 18, 7).astype(int) - a)
        assert diff.max() <= 3
    png_file = stores["png"] / hm.SUBJECT / hm.SCENES[0] / "headset0.bin"
    npy_file = stores["npy"] / hm.SUBJECT / hm.SCENES[0] / "headset0.npy"
    assert png_file.stat().st_size < npy_file.stat().st_size
    # a truncated compact view is refused with one line naming the recording
    with open(png_file, "r+b") as f:
        f.truncate(png_file.stat().st_size - 10)
    with pytest.raises(KitError, match=f"recording {hm.SUBJECT}/{hm.SCENES[0]} is inconsistent"):
        FrameStore(stores["png"]).window(hm.SUBJECT, hm.SCENES[0], 18, 7)


def test_settings_are_checked(mirror, tmp_path) -> None:
    root, raw = mirror
    store = tmp_path / "store"
    E.extract(E.ExtractRequest(raw, store, root=root, max_side=0), progress=False)
    with pytest.raises(KitError, match=r"format npy \(requested png\)"):
        FrameStore(store, expect={"format": "png"})
    assert FrameStore(store, expect={"format": "npy", "stride": 6}).size_px == (hm.W, hm.H)
    with pytest.raises(KitError, match=r"other settings: format npy \(requested png\)"):
        E.extract(
            E.ExtractRequest(raw, store, root=root, max_side=0, store_format="png"), progress=False
        )


def test_a_store_that_will_not_fit_is_refused(mirror, tmp_path, monkeypatch) -> None:
    root, raw = mirror
    said: list[str] = []
    monkeypatch.setattr(E, "_free_bytes", lambda path: 10**12)
    E.extract(
        E.ExtractRequest(raw, tmp_path / "a", root=root, max_side=0),
        progress=False,
        announce=said.append,
    )
    rows = sum(len(json.loads(p.read_text())) for p in (tmp_path / "a").glob("*/*/frames.json"))
    assert f"2 recordings x 2 views, {rows} frames per view at {hm.W}x{hm.H} npy" in said[0]
    projected = 2 * rows * hm.W * hm.H  # exact for the plain format, but the .npy headers
    used = sum(p.stat().st_size for p in (tmp_path / "a").glob("*/*/*.npy"))
    assert f"projected {projected / 1e9:.2f} GB" in said[0] and 0 < used - projected <= 4 * 128
    monkeypatch.setattr(E, "_free_bytes", lambda path: projected - 1)
    with pytest.raises(KitError, match=r"will not fit: projected 0\.00 GB, 0\.00 GB free"):
        E.extract(E.ExtractRequest(raw, tmp_path / "b", root=root, max_side=0), progress=False)
    assert not (tmp_path / "b").exists()  # nothing written


def test_full_scale_input_is_never_upsampled(tmp_path) -> None:
    from show3d_kit.datasets.field_dataset import FieldDataset, load_manifest
    from tests.test_dataset import STORE_H, STORE_W, make_split

    manifest, store, _ = make_split(tmp_path)  # a 32x40 store
    df = load_manifest(manifest)
    with pytest.raises(KitError, match="32x40 frames, smaller than the model input 512x512") as err:
        FieldDataset(df, store, window=1, input_size_px=(512, 512))
    assert "--max-side 640" in str(err.value)  # 1024x1280 at 640: 512x640
    with pytest.raises(KitError, match="smaller than the model input 224x224"):
        FieldDataset(df, store, window=1, input_size_px=(224, 224))
    small = FieldDataset(df, store, window=1, input_size_px=(2 * STORE_W, 2 * STORE_H))
    assert small[0]["images"].shape == (1, 2, 2 * STORE_H, 2 * STORE_W)  # smoke sizes may


def test_extract_cli_prints_the_projection_first(mirror, tmp_path) -> None:
    from click.testing import CliRunner

    from show3d_kit.cli.main import cli

    root, raw = mirror
    args = ["extract", "--manifest", str(raw), "--out", str(tmp_path / "s"), "--root", str(root)]
    res = CliRunner().invoke(cli, [*args, "--max-side", "0", "--format", "png"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert "projected" in lines[0] and f"{hm.W}x{hm.H} png" in lines[0] and "GB free" in lines[0]
    assert "2 recordings extracted (0 of them redone), 0 already there" in res.output
    again = CliRunner().invoke(cli, [*args, "--max-side", "0", "--format", "npy"])
    assert again.exit_code == 2 and "format png (requested npy)" in again.output


def test_recording_folders_get_the_users_mode(mirror, tmp_path) -> None:
    root, raw = mirror
    old = os.umask(0o022)
    try:
        E.extract(E.ExtractRequest(raw, tmp_path / "s", root=root, max_side=0), progress=False)
    finally:
        os.umask(old)
    folder = tmp_path / "s" / hm.SUBJECT / hm.SCENES[0]
    assert folder.stat().st_mode & 0o777 == 0o755
    assert (folder / "headset0.npy").stat().st_mode & 0o777 == 0o644


def test_a_store_of_a_smaller_window_is_refused(mirror, tmp_path) -> None:
    from show3d_kit.datasets.field_dataset import FieldDataset, load_manifest

    root, raw = mirror
    E.extract(
        E.ExtractRequest(raw, tmp_path / "s", root=root, window=1, max_side=0), progress=False
    )
    df = load_manifest(raw)
    with pytest.raises(KitError, match="extracted with window 1, the model needs 7"):
        FieldDataset(df, tmp_path / "s", window=7, input_size_px=(hm.W, hm.H))
    assert len(FieldDataset(df, tmp_path / "s", window=1, input_size_px=(hm.W, hm.H))) > 0


@pytest.mark.parametrize(
    "size_in, size_out",
    [
        ((512, 640), (512, 512)),  # the full-scale store and input: the fast path, k = 4
        ((7, 15), (7, 10)),  # k = 2
        ((33, 35), (33, 28)),  # k = 4, a height that is not a whole number of periods
        ((512, 640), (256, 320)),  # both sides: cv2.resize
        ((40, 48), (40, 36)),  # k = 3 (odd, ties possible): cv2.resize
        ((16, 20), (32, 40)),  # upsampling: cv2.resize
    ],
)
def test_resize_area_gives_cv2_inter_area_pixels(size_in, size_out) -> None:
    import cv2

    rng = np.random.default_rng(0)
    (w, h), (ow, oh) = size_in, size_out
    for _ in range(5):
        frame = rng.integers(0, 256, (h, w), dtype=np.uint8)
        want = cv2.resize(frame, (ow, oh), interpolation=cv2.INTER_AREA)
        out = np.zeros((3, oh, ow), dtype=np.uint8)
        assert resize_area(frame, out[1]) is not None
        np.testing.assert_array_equal(out[1], want)  # written in place, pixel for pixel
        assert not out[0].any() and not out[2].any()  # and nowhere else
    flat = np.full((h, w), 200, dtype=np.uint8)
    np.testing.assert_array_equal(resize_area(flat, np.empty((oh, ow), np.uint8)), 200)


def test_window_writes_into_the_given_array(mirror, tmp_path) -> None:
    root, raw = mirror
    store = tmp_path / "jpeg"
    E.extract(
        E.ExtractRequest(raw, store, root=root, window=7, max_side=0, store_format="jpeg"),
        progress=False,
    )
    fs = FrameStore(store)
    size = (hm.W, hm.H * 4 // 5)
    want = fs.window(hm.SUBJECT, hm.SCENES[0], 18, 7, size_px=size)
    out = np.zeros((2, 7, 2, size[1], size[0]), dtype=np.uint8)
    assert fs.window(hm.SUBJECT, hm.SCENES[0], 18, 7, size_px=size, out=out[1]) is not None
    np.testing.assert_array_equal(out[1], want)
    assert not out[0].any()
    with pytest.raises(ValueError, match="C-contiguous uint8"):
        fs.window(hm.SUBJECT, hm.SCENES[0], 18, 7, size_px=size, out=out[0, :, :, :-1])


def test_a_store_of_an_exact_size_is_the_native_frames_squeezed_once(mirror, tmp_path) -> None:
    """``--size WxH`` (the full-scale store: the models' square input) stores each frame
    resized once from the video's size, the aspect not kept; the loader then reads the
    stored pixels as they are, with the intrinsics of that size."""
    import cv2

    from show3d_kit.datasets.field_dataset import FieldDataset, load_manifest

    root, raw = mirror
    native, square = tmp_path / "native", tmp_path / "square"
    E.extract(E.ExtractRequest(raw, native, root=root, window=1, max_side=0), progress=False)
    size = (hm.W // 2, hm.W // 2)  # 16x16 from 32x40: 2x across, 2.5x down
    counts = E.extract(
        E.ExtractRequest(raw, square, root=root, window=1, max_side=640, size_px=size),
        progress=False,
    )
    assert counts["extracted"] == 2
    meta = json.loads((square / "store.json").read_text())
    assert (meta["width_px"], meta["height_px"], meta["source_width_px"]) == (16, 16, hm.W)
    full, small = FrameStore(native), FrameStore(square)
    for frame in json.loads((square / hm.SUBJECT / hm.SCENES[0] / "frames.json").read_text()):
        for view in ("headset0", "headset1"):
            want = cv2.resize(
                full.get(hm.SUBJECT, hm.SCENES[0], view, frame), size, interpolation=cv2.INTER_AREA
            )
            np.testing.assert_array_equal(small.get(hm.SUBJECT, hm.SCENES[0], view, frame), want)
    df = load_manifest(raw)
    ds = FieldDataset(df, square, window=1, input_size_px=size, targets_only=False)
    i = 0
    subject, scene = ds.recordings[i]
    stored = small.get(subject, scene, "headset1", int(ds.frame_index[i]))
    np.testing.assert_array_equal(ds[i]["images"][0, 1].numpy(), stored)  # no resize
    K_full = FieldDataset(df, native, window=1, input_size_px=(hm.W, hm.H), targets_only=False)
    K_native, K_square = K_full.arrays["K_px"][i, 0], ds.arrays["K_px"][i, 0]
    assert K_square[0, 0] == pytest.approx(K_native[0, 0] * 16 / hm.W)
    assert K_square[1, 1] == pytest.approx(K_native[1, 1] * 16 / hm.H)  # each axis its own scale


def test_a_store_size_above_the_videos_is_refused(mirror, tmp_path) -> None:
    root, raw = mirror
    request = E.ExtractRequest(raw, tmp_path / "s", root=root, size_px=(hm.W, hm.H + 1))
    with pytest.raises(KitError, match=f"larger than the videos' {hm.W}x{hm.H}.*never upsampled"):
        E.extract(request, progress=False)
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--size", "16x16", "--max-side", "256"], "give --size or --max-side, not both"),
        (["--size", "512"], "'512' is not WxH"),
        (["--size", "8x16"], "each side must be at least 16 px"),
    ],
)
def test_extract_cli_refuses_a_bad_size(mirror, tmp_path, extra, message) -> None:
    from click.testing import CliRunner

    from show3d_kit.cli.main import cli

    root, raw = mirror
    args = ["extract", "--manifest", str(raw), "--out", str(tmp_path / "s"), "--root", str(root)]
    res = CliRunner().invoke(cli, [*args, *extra])
    assert res.exit_code == 2 and message in res.output, res.output
    assert not (tmp_path / "s").exists()
