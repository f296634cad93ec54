"""The DataLoader's frames per second at full-scale input, against decoding alone, in one run.

Usage: python benchmarks/bench_loader.py --manifest raw.parquet --stores DIR [--root MIRROR]
           [--plan plan.json --variant temporal7 | --h100-samples-per-s X]
           [--workers 1] [--batch 1] [--samples 24] [--rounds 5] [--formats jpeg] [--stride 6]
           [--store-sizes 512x512,640]

Extracts the manifest (a mirror at the official 1024x1280; ``show3d-kit synth``
renders one) into ``DIR/<format>-<size>`` for each of ``--store-sizes`` (default: the
full-scale store of ``pipelines/store.toml``, 512x512 frames; ``640``: the 512x640 store
the kit kept before, whose frames the loader resizes to 512x512) when not there yet, then,
``--rounds`` times in turn in this one process, so that all see the same load of a shared
machine, for each store:

- decode only: the store's own decoder (:func:`show3d_kit.data.frame_codec.decode_frame`;
  ``npy``: a copy of the memory-mapped row) over the rows of the same store files, their
  encoded bytes read beforehand, on this one core: the limit of one loader worker;
- the loader: full-scale samples, 7-frame stereo windows at 512x512 (resized when the
  store's frames are not; :class:`FieldDataset`, every row, uint8 images), through :func:`make_loader` with
  each worker count (batch ``--batch``: 1 by default, the hardest case, where the
  per-batch hand-over weighs most; ``pipelines/train/full_1gpu.toml``'s loader batch is
  its ``micro_batch``, 8), a fresh loader per round, its start-up and a warm-up of
  ``2 * workers + 1`` batches not timed, in frames (samples x 14) per second.

Printed first: the recordings' length (stored rows, and the video frames they span)
against the official test manifest's average recording (its frames at 5 fps and the
60 fps frames they span, read from ``shared/show3d-official/``), and how many of a
sample's 14 frames are decoded on average (a window clamped at a recording's end
repeats a row, which is copied, not decoded again: on short recordings the loader's
frames/s counts frames it never decoded). ``--stride``: the store's window stride
(extract's ``--stride``); a manifest of every frame (``ingest --fps 60``) with
``--stride 1`` stores a recording of N frames as N rows, as a 6N-frame recording at
the default stride 6 is: the same rows, windows and decoding per sample at a
sixth of the video to render.

Printed per format and store: both rates over all rounds, their ratio (per worker), and
the median of the rounds' ratios; with several stores, each one's loader frames/s against
the first's. The H100 figure is ``variants.<variant>.h100_samples_per_s``
of a ``show3d-kit plan --json`` file, or ``--h100-samples-per-s``; the workers that feed
one H100 are that figure over the samples/s of one worker.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections import Counter
from pathlib import Path

import numpy as np
import orjson
from torch.utils.data import BatchSampler, RandomSampler

from show3d_kit.constants import PAPER_INPUT_SIZE_PX, TEMPORAL_WINDOW, VIEWS
from show3d_kit.data.extract import ExtractRequest, extract
from show3d_kit.data.frame_codec import decode_frame, open_view
from show3d_kit.data.frame_store import FRAMES_FILE, FrameStore, read_frame_list
from show3d_kit.data.store_settings import load_store_settings, parse_store_size
from show3d_kit.datasets.field_dataset import FieldDataset, load_manifest, make_loader

#: The full-scale store's frame size (``pipelines/store.toml``), as ``--store-sizes`` writes it.
FULL_STORE_SIZE = load_store_settings("full").size_text
REPO = Path(__file__).resolve().parents[1]
TEST_MANIFEST = "show3d-official/test_manifest_5fps_202607.jsonl"
TEST_MANIFESTS = (REPO.parent / "shared" / TEST_MANIFEST, Path("/work/shared") / TEST_MANIFEST)
#: Frames of one full-scale sample: the window's stereo pairs.
FRAMES_PER_SAMPLE = TEMPORAL_WINDOW * len(VIEWS)


def h100_samples_per_s(args: argparse.Namespace) -> tuple[float | None, str]:
    """The samples/s one H100 consumes, and where the figure came from."""
    if args.plan:
        doc = json.loads(Path(args.plan).read_text())
        try:
            value = float(doc["variants"][args.variant]["h100_samples_per_s"])
        except (KeyError, TypeError, ValueError):
            raise SystemExit(
                f"{args.plan}: no variants.{args.variant}.h100_samples_per_s"
            ) from None
        return value, f"{args.plan} (variant {args.variant})"
    if args.h100_samples_per_s:
        return float(args.h100_samples_per_s), "--h100-samples-per-s"
    return None, "not given (pass --plan or --h100-samples-per-s)"


def official_length() -> str:
    """The official test manifest's average recording: its frames and the video frames spanned."""
    path = next((p for p in TEST_MANIFESTS if p.is_file()), None)
    if path is None:
        return "official test manifest not found (shared/show3d-official/)"
    frames: dict[tuple[str, str], list[int]] = {}
    for line in path.read_bytes().splitlines():
        if line.strip():
            row = orjson.loads(line)
            frames.setdefault((row["subject_id"], row["scene_id"]), []).append(row["frame_index"])
    n = statistics.fmean(len(f) for f in frames.values())
    span = statistics.fmean(max(f) - min(f) + 1 for f in frames.values())
    return (
        f"official test manifest: {len(frames)} recordings of {n:.1f} frames at 5 fps on"
        f" average, spanning {span:.0f} video frames: {span / 6:.0f} rows at stride 6"
    )


def recording_length(ds: FieldDataset) -> str:
    """The store's recordings (rows, frames spanned) and the frames one sample decodes."""
    store = ds.store
    rows = {key: store._recording(*key).frames for key in set(ds.recordings)}
    decoded = [
        len(set(store.window_rows(*ds.recordings[i], int(ds.frame_index[i]), ds.window)))
        for i in range(len(ds))
    ]
    n_rows = statistics.fmean(len(f) for f in rows.values())
    span = statistics.fmean(max(f) - min(f) + 1 for f in rows.values())
    return (
        f"recordings here: {len(rows)} of {n_rows:.0f} stored rows on average (stride"
        f" {store.meta.stride}: {span:.0f} video frames spanned, as {span * 6 / store.meta.stride:.0f}"
        f" at stride 6); decoded per sample: {2 * statistics.fmean(decoded):.2f} of"
        f" {FRAMES_PER_SAMPLE} frames (windows by distinct rows: {dict(sorted(Counter(decoded).items()))})"
    )


def stored_rows(store: Path) -> list[np.ndarray]:
    """Every row of every view of ``store`` as the decode-only loop reads it: the encoded
    bytes (compact formats, copied into memory) or the memory-mapped frame (``npy``)."""
    fs = FrameStore(store)
    rows: list[np.ndarray] = []
    for frames_file in sorted(store.glob(f"*/*/{FRAMES_FILE}")):
        folder = frames_file.parent
        n = len(read_frame_list(folder))
        for view in VIEWS:
            reader = open_view(folder, view, fs.meta.format, n, fs.size_px)
            if fs.meta.format == "npy":
                rows += [reader.array[r] for r in range(n)]
            else:
                rows += [np.array(reader.encoded(r)) for r in range(n)]
    return rows


def decode_rate(rows: list[np.ndarray], fmt: str, frames: int) -> tuple[int, float]:
    """``(frames, seconds)`` of decoding ``frames`` rows, round-robin over ``rows``."""
    t0 = time.perf_counter()
    for i in range(frames):
        row = rows[i % len(rows)]
        img = np.array(row) if fmt == "npy" else decode_frame(row)
        assert img is not None
    return frames, time.perf_counter() - t0


def loader_rate(
    ds: FieldDataset, workers: int, samples: int, seed: int, batch_size: int = 1
) -> tuple[int, float]:
    """``(frames, seconds)`` of ``samples`` random rows (rounded up to whole batches of
    ``batch_size``) through a fresh loader, after its start-up and a warm-up of
    ``2 * workers + 1`` batches."""
    warm = 2 * workers + 1
    timed = math.ceil(samples / batch_size)
    draw = RandomSampler(ds, replacement=True, num_samples=(warm + timed) * batch_size)
    batches = BatchSampler(draw, batch_size=batch_size, drop_last=False)
    loader = make_loader(ds, batch_sampler=batches, workers=workers, seed=seed, pin_memory=False)
    it = iter(loader)
    for _ in range(warm):
        next(it)
    t0 = time.perf_counter()
    for _ in range(timed):
        batch = next(it)
    dt = time.perf_counter() - t0
    samples = timed * batch_size
    assert not batch["images"].dtype.is_floating_point  # uint8 through the workers
    assert batch["images"].shape[1:3] == (TEMPORAL_WINDOW, len(VIEWS))
    del it, loader
    return samples * FRAMES_PER_SAMPLE, dt


def bench_stores(
    stores: list[tuple[str, FieldDataset, list[np.ndarray]]],
    fmt: str,
    workers: list[int],
    args: argparse.Namespace,
) -> dict[str, dict[str, float]]:
    """Interleaved rounds of decode-only and of the loader at each worker count, for each
    store in turn within a round (so that all see the same load of a shared machine)."""
    decoded = {label: [0, 0.0] for label, _, _ in stores}
    loaded = {(label, w): [0, 0.0] for label, _, _ in stores for w in workers}
    ratios: dict[tuple[str, int], list[float]] = {key: [] for key in loaded}
    for r in range(args.rounds):
        for label, ds, rows in stores:
            n, dt = decode_rate(rows, fmt, args.samples * FRAMES_PER_SAMPLE)
            decoded[label][0] += n
            decoded[label][1] += dt
            for w in workers:
                m, lt = loader_rate(ds, w, args.samples, seed=r, batch_size=args.batch)
                loaded[(label, w)][0] += m
                loaded[(label, w)][1] += lt
                ratios[(label, w)].append((m / lt / w) / (n / dt))
    out: dict[str, dict[str, float]] = {}
    for label, ds, _ in stores:
        decode_fps = decoded[label][0] / decoded[label][1]
        sw, sh = ds.store.size_px
        print(
            f"{fmt:>5} store {label} ({sw}x{sh} frames): decode only {decode_fps:,.0f}"
            f" frames/s (one core); loader batch {args.batch}"
        )
        out[label] = {"decode_fps": decode_fps}
        for w in workers:
            fps = loaded[(label, w)][0] / loaded[(label, w)][1]
            out[label][f"loader_fps_{w}"] = fps
            print(
                f"{'':>12}{w} worker{'s' if w > 1 else ''}: {fps:,.0f} frames/s"
                f" ({fps / FRAMES_PER_SAMPLE:.1f} samples/s); per worker / decode only ="
                f" {fps / w / decode_fps:.2f} (median of {args.rounds} rounds"
                f" {statistics.median(ratios[(label, w)]):.2f})"
            )
    if len(stores) > 1:
        base, *others = [label for label, _, _ in stores]
        for label in others:
            for w in workers:
                key = f"loader_fps_{w}"
                print(
                    f"{'':>12}{w} worker{'s' if w > 1 else ''}: store {label} / store {base}:"
                    f" {out[label][key] / out[base][key]:.2f}x the loader's frames/s"
                )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--manifest", type=Path, required=True)
    ap.add_argument("--stores", type=Path, required=True)
    ap.add_argument("--root", type=Path)
    ap.add_argument("--plan", type=Path)
    ap.add_argument("--variant", default="temporal7")
    ap.add_argument("--h100-samples-per-s", type=float)
    ap.add_argument("--workers", default="1")
    ap.add_argument("--batch", type=int, default=1, help="the loader's batch size")
    ap.add_argument("--samples", type=int, default=24, help="timed samples per round")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--formats", default="jpeg")
    ap.add_argument("--stride", type=int, default=6, help="the store's window stride")
    ap.add_argument(
        "--store-sizes",
        default=FULL_STORE_SIZE,
        help="stores to compare, in turn within each round: WxH exactly or a longest side"
        f" (e.g. {FULL_STORE_SIZE},640: today's full-scale store against the 512x640 one)",
    )
    args = ap.parse_args()
    h100, source = h100_samples_per_s(args)
    size = (PAPER_INPUT_SIZE_PX, PAPER_INPUT_SIZE_PX)
    workers = sorted({int(w) for w in args.workers.split(",")})
    df = load_manifest(args.manifest)
    print(f"full-scale samples: {TEMPORAL_WINDOW} stereo pairs at {size[0]}x{size[1]}, uint8")
    print(f"one H100 consumes: {h100 if h100 else '?'} samples/s, from {source}")
    print(official_length())
    for fmt in args.formats.split(","):
        stores = []
        for label in args.store_sizes.split(","):
            store = args.stores / f"{fmt}-{label}"
            max_side, size_px = parse_store_size(label)
            request = ExtractRequest(
                args.manifest,
                store,
                root=args.root,
                max_side=max_side,
                size_px=size_px,
                store_format=fmt,
                stride=args.stride,
            )
            extract(request, progress=False)
            ds = FieldDataset(df, store, window=TEMPORAL_WINDOW, input_size_px=size,
                              targets_only=False)  # fmt: skip
            stores.append((label, ds, stored_rows(store)))
        print(recording_length(stores[0][1]))
        rates = bench_stores(stores, fmt, workers, args)
        one = workers[0]
        per_worker = rates[stores[0][0]][f"loader_fps_{one}"] / one / FRAMES_PER_SAMPLE
        if h100:
            print(f"{'':>12}{math.ceil(h100 / per_worker)} workers feed one H100")


if __name__ == "__main__":
    main()
