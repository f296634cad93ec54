"""Samples per second the DataLoader delivers at full-scale input, against one H100's appetite.

Usage: python benchmarks/bench_loader.py --manifest raw.parquet --stores DIR [--root MIRROR]
           [--plan plan.json --variant temporal7 | --h100-samples-per-s X]
           [--workers 1,2] [--samples 48] [--formats npy,png,jpeg]

Extracts the manifest (a mirror at the official 1024x1280; ``show3d-kit synth``
renders one) into ``DIR/<format>`` at the full-scale store settings (``--max-side
640``: 512x640 frames) when not there yet, then reads full-scale samples: 7-frame
stereo windows resized to 512x512 (:class:`FieldDataset`, every row, uint8 images),
through :func:`make_loader` with each worker count (batch 1, so samples/s is
per sample). The H100 figure is ``variants.<variant>.h100_samples_per_s`` of a
``show3d-kit plan --json`` file, or ``--h100-samples-per-s``; the workers that feed
one H100 are that figure over the samples/s of one worker.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from torch.utils.data import BatchSampler, RandomSampler

from show3d_kit.constants import PAPER_INPUT_SIZE_PX, TEMPORAL_WINDOW
from show3d_kit.data.extract import ExtractRequest, extract
from show3d_kit.training.dataset import FieldDataset, load_manifest, make_loader

FULL_MAX_SIDE = 640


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


def loader_rate(ds: FieldDataset, workers: int, samples: int) -> float:
    """Samples/s over ``samples`` random rows after a warm-up of ``2 * workers + 1`` (start-up excluded)."""
    warm = 2 * workers + 1
    draw = RandomSampler(ds, replacement=True, num_samples=warm + samples)
    batches = BatchSampler(draw, batch_size=1, drop_last=False)
    loader = make_loader(ds, batch_sampler=batches, workers=workers, seed=0, pin_memory=False)
    it = iter(loader)
    for _ in range(warm):
        next(it)
    t0 = time.perf_counter()
    for _ in range(samples):
        batch = next(it)
    dt = time.perf_counter() - t0
    assert not batch["images"].dtype.is_floating_point  # uint8 through the workers
    del it, loader
    return samples / dt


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
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--samples", type=int, default=48)
    ap.add_argument("--formats", default="npy,png,jpeg")
    args = ap.parse_args()
    h100, source = h100_samples_per_s(args)
    size = (PAPER_INPUT_SIZE_PX, PAPER_INPUT_SIZE_PX)
    df = load_manifest(args.manifest)
    print(f"full-scale samples: {TEMPORAL_WINDOW} stereo pairs at {size[0]}x{size[1]}, uint8")
    print(f"one H100 consumes: {h100 if h100 else '?'} samples/s, from {source}")
    for fmt in args.formats.split(","):
        store = args.stores / fmt
        request = ExtractRequest(
            args.manifest, store, root=args.root, max_side=FULL_MAX_SIDE, store_format=fmt
        )
        extract(request, progress=False)
        ds = FieldDataset(df, store, window=TEMPORAL_WINDOW, input_size_px=size,
                          targets_only=False)  # fmt: skip
        rates = {w: loader_rate(ds, w, args.samples) for w in map(int, args.workers.split(","))}
        per_worker = rates[min(rates)] / min(rates)
        line = ", ".join(f"{w} workers {r:.1f}/s" for w, r in rates.items())
        need = f"; {math.ceil(h100 / per_worker)} workers feed one H100" if h100 else ""
        print(f"{fmt:>5} store: {line} ({per_worker:.1f} samples/s per worker){need}")


if __name__ == "__main__":
    main()
