"""Training-step time (forward + backward + AdamW step) of each Table 1 variant,
as a ratio to DINO-Direct measured in the same run.

All DINOv3 variants use the same backbone, resolution and batch (the full-scale
heads of pipelines/variants/<variant>.full.toml with the backbone and input size
replaced); the official row keeps its ResNet but at the same resolution and batch.
Variants are timed round-robin so that load from other processes affects them
alike; ratios use the fastest round of each (the least disturbed), medians are
printed beside them. Goal: Full JSSR at most 1.25x Temporal7 (the
geometric stage stays cheap next to the encoder).

    .venv/bin/python benchmarks/bench_train_step.py --backbone vit_small_patch16_dinov3 --size 128 160 --batch 2

On a shared CPU, add ``--threads 1 --clock cpu`` (process CPU time of one
thread): wall-clock ratios there swing by tens of percent with other load.
It also times the after-decoder stage of the window-7 variants alone.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import torch

from show3d_kit.models.batch import synthetic_batch
from show3d_kit.models.registry import VARIANTS, build_model, count_parameters, load_variant_config

CLOCK = time.perf_counter


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backbone", default="vit_small_patch16_dinov3")
    ap.add_argument("--size", type=int, nargs=2, default=(128, 160), metavar=("WIDTH", "HEIGHT"))
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument(
        "--scale",
        default="full",
        choices=["smoke", "full"],
        help="which configs give the head sizes",
    )
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument(
        "--clock",
        choices=["wall", "cpu"],
        default="wall",
        help="wall: perf_counter; cpu: process CPU time (with --threads 1, robust to other load)",
    )
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    size = (int(args.size[0]), int(args.size[1]))
    steps = {}
    for variant in VARIANTS:
        cfg = load_variant_config(variant, args.scale)
        changes: dict = {"input_size_px": size}
        if variant != "official_resnet50":
            changes.update(
                backbone=args.backbone,
                backbone_embed_dim=None,
                backbone_depth=None,
                backbone_num_heads=None,
            )
        torch.manual_seed(0)
        model = build_model(variant, replace(cfg, **changes))
        batch = synthetic_batch(args.batch, model.window, size, seed=0)
        opt = torch.optim.AdamW(
            [
                {"params": model.backbone_parameters(), "lr": 1e-5},
                {"params": model.head_parameters(), "lr": 1e-4},
            ]
        )

        def step(model=model, batch=batch, opt=opt) -> float:
            t = CLOCK()
            out = model(batch)
            loss, _ = model.loss(batch, out)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            return CLOCK() - t

        for _ in range(args.warmup):
            step()
        steps[variant] = (step, count_parameters(model)["total"], [])
    for _ in range(args.rounds):
        for step, _, times in steps.values():
            times.append(step())
    med = {v: statistics.median(t) for v, (_, _, t) in steps.items()}
    best = {v: min(t) for v, (_, _, t) in steps.items()}
    base = best["dino_direct"]
    print(
        f"backbone {args.backbone}, input {size[0]}x{size[1]}, batch {args.batch}, "
        f"threads {torch.get_num_threads()}, {args.rounds} rounds, {args.clock} clock"
    )
    print(f"{'variant':<19} {'params':>12} {'best s':>8} {'median s':>9} {'vs DINO-Direct':>15}")
    for v in VARIANTS:
        print(f"{v:<19} {steps[v][1]:>12,} {best[v]:>8.3f} {med[v]:>9.3f} {best[v] / base:>14.2f}x")
    print(
        f"full_jssr / temporal7: {best['full_jssr'] / best['temporal7']:.3f}x (goal <= 1.25x; "
        f"medians {med['full_jssr'] / med['temporal7']:.3f}x)"
    )
    print(f"twoview_endpoints / temporal7: {best['twoview_endpoints'] / best['temporal7']:.3f}x")
    geo = stage_times(args, size)
    for v, t in geo.items():
        print(
            f"after-decoder stage of {v} alone (forward + loss + backward): {t:.4f} s "
            f"= {t / best['temporal7']:.3f} of a temporal7 step"
        )


def stage_times(args: argparse.Namespace, size: tuple[int, int]) -> dict[str, float]:
    """Best time of everything after the joint decoder (heads, endpoints, search,
    support, selection, gate) and the loss, forward + backward, on fixed decoder
    outputs: the extra cost of each variant without the encoder's noise."""
    out: dict[str, float] = {}
    for variant in ("temporal7", "twoview_endpoints", "full_jssr"):
        cfg = replace(
            load_variant_config(variant, args.scale),
            input_size_px=size,
            backbone=args.backbone,
            backbone_embed_dim=None,
            backbone_depth=None,
            backbone_num_heads=None,
        )
        torch.manual_seed(0)
        model = build_model(variant, cfg)
        batch = synthetic_batch(args.batch, model.window, size, seed=0)
        with torch.no_grad():
            maps = model.encode(
                batch["images"][:, :1, :, :, :].expand(-1, 1, -1, -1, -1).contiguous()
            )[:, 0]
        D = cfg.embed_dim
        times = []
        for _ in range(args.rounds + args.warmup):
            rep = torch.randn(args.batch, 2, 21, D, requires_grad=True)
            cur = maps.clone().requires_grad_(True)
            t = CLOCK()
            o = model._geometric_stage(
                batch, rep, cur, batch["K_px"], batch["T_cam0_from_cam_m"], (size[0], size[1])
            )
            loss, _ = model.loss(batch, o)
            loss.backward()
            times.append(CLOCK() - t)
        out[variant] = min(times[args.warmup :])
    return out


if __name__ == "__main__":
    main()
