"""Peak memory and time of one training step (forward + backward) with and without
``grad_checkpointing`` of the encoder, as ratios measured side by side.

Each setting runs in its own process (``--child``), so that the peak memory is that
step's alone: on a GPU ``torch.cuda.max_memory_allocated``; on the CPU the growth
of the process's peak resident set (``ru_maxrss``) over its value after the
model was built. The model is ``pipelines/variants/<variant>.full.toml`` (the
full-scale heads and DINOv3 ViT-B/16) at ``--size`` and micro-batch ``--batch``.

    .venv/bin/python benchmarks/bench_grad_checkpointing.py --variant temporal7 --size 256 256
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from dataclasses import replace

import torch


def child(variant: str, size: tuple[int, int], batch: int, on: bool, device: str) -> dict:
    from show3d_kit.models.batch import synthetic_batch
    from show3d_kit.models.registry import build_model, load_variant_config

    torch.manual_seed(0)
    cfg = replace(
        load_variant_config(variant, "full"), input_size_px=size, grad_checkpointing=on
    )
    model = build_model(variant, cfg).to(device)
    data = synthetic_batch(batch, model.window, model.input_size_px, seed=0)
    data = {k: v.to(device) for k, v in data.items()}
    base_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
        base_bytes = torch.cuda.memory_allocated()
    started = time.perf_counter()
    total, _ = model.loss(data, model(data))
    total.backward()
    if device == "cuda":
        torch.cuda.synchronize()
        peak = torch.cuda.max_memory_allocated() - base_bytes
    else:
        peak = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base_kib) * 1024
    return {"seconds": time.perf_counter() - started, "peak_bytes": peak, "loss": float(total)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variant", default="temporal7")
    ap.add_argument("--size", type=int, nargs=2, default=(256, 256), metavar=("WIDTH", "HEIGHT"))
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--child", choices=["on", "off"], help=argparse.SUPPRESS)
    args = ap.parse_args()
    size = (args.size[0], args.size[1])
    if args.child:
        result = child(args.variant, size, args.batch, args.child == "on", args.device)
        print(json.dumps(result))
        return
    results = {}
    for setting in ("off", "on"):
        out = subprocess.run(
            [sys.executable, __file__, *sys.argv[1:], "--child", setting],
            check=True,
            capture_output=True,
            text=True,
        )
        results[setting] = json.loads(out.stdout.strip().splitlines()[-1])
    off, on = results["off"], results["on"]
    print(
        f"{args.variant} at {size[0]}x{size[1]}, micro-batch {args.batch}, {args.device} "
        f"({'max_memory_allocated' if args.device == 'cuda' else 'peak RSS growth'})"
    )
    for name, r in results.items():
        print(
            f"  checkpointing {name:<3}: {r['peak_bytes'] / 2**30:7.2f} GiB  "
            f"{r['seconds']:7.1f} s  loss {r['loss']:.4f}"
        )
    print(
        f"  memory on/off {on['peak_bytes'] / off['peak_bytes']:.2f}x, "
        f"time on/off {on['seconds'] / off['seconds']:.2f}x"
    )


if __name__ == "__main__":
    main()
