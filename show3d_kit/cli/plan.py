"""CLI command of the plan area: ``plan``."""

from __future__ import annotations

from pathlib import Path

import click

from show3d_kit.cli.shared.params import CONFIG_PATH, MAX_SIDE_PX, STORE_SIZE_PX
from show3d_kit.constants import ABLATION_VARIANTS
from show3d_kit.errors import KitError
from show3d_kit.models.registry import TRAIN_SCALES

_PATH = click.Path(path_type=Path)


@click.command("plan", short_help="What each variant costs at SCALE, before it trains.")
@click.option("--scale", type=click.Choice(TRAIN_SCALES), default="full", show_default=True)
@click.option(
    "--variant",
    "variants",
    multiple=True,
    help="Only these variants (repeatable); default all five.",
)
@click.option(
    "--manifest",
    type=_PATH,
    default=None,
    help="Train manifest (parquet): samples per epoch and the store's size.",
)
@click.option(
    "--config",
    "config_path",
    type=CONFIG_PATH,
    default=None,
    help="Train config [default: smoke.toml / full_1gpu.toml].",
)
@click.option(
    "--set",
    "sets",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a train config key; model.KEY=VALUE for the model configs.",
)
@click.option(
    "--mfu",
    type=float,
    default=None,
    help="Model-FLOPs utilisation assumed for the hours [default: 0.40].",
)
@click.option(
    "--peak-tflops",
    type=float,
    default=None,
    help="The GPU's dense bf16 peak [default: 989, an H100 SXM].",
)
@click.option(
    "--max-side",
    type=MAX_SIDE_PX,
    default=None,
    help="Stored frames' longest side for the store's size [default: pipelines/store.toml,"
    " 256 smoke; full: 512x512 exactly].",
)
@click.option(
    "--size",
    "size_px",
    type=STORE_SIZE_PX,
    default=None,
    help="Stored frames' exact WxH for the store's size, instead of --max-side.",
)
@click.option(
    "--device",
    type=click.Choice(["auto", "cpu", "cuda"]),
    default="auto",
    show_default=True,
    help="Where --measure-memory measures.",
)
@click.option(
    "--measure-memory",
    is_flag=True,
    help="Measure the peak memory by a real training step per variant in a fresh process"
    " (exact on a GPU; minutes per full-scale row on a CPU) instead of estimating it.",
)
@click.option("--no-memory", is_flag=True, help="Leave the peak memory out.")
@click.option("--json", "json_out", type=_PATH, default=None, help="Write the plan as JSON here.")
def plan_cmd(
    scale: str,
    variants: tuple[str, ...],
    manifest: Path | None,
    config_path: Path | None,
    sets: tuple[str, ...],
    mfu: float | None,
    peak_tflops: float | None,
    max_side: int | None,
    size_px: tuple[int, int] | None,
    device: str,
    measure_memory: bool,
    no_memory: bool,
    json_out: Path | None,
) -> None:
    """What each variant costs at SCALE before it trains: parameters, FLOPs per training
    sample (forward + backward, counted), the peak memory of one micro-batch (estimated on
    fake tensors in seconds; --measure-memory measures it),
    the store's size for MANIFEST and the hours of the config's epochs on one H100 at a
    stated model-FLOPs utilisation. Prints a table; --json writes every number."""
    from show3d_kit.atomic import write_json
    from show3d_kit.planning.plan import (
        DEFAULT_MFU,
        H100_DENSE_BF16_TFLOPS,
        PlanRequest,
        Throughput,
        make_plan,
        plan_table,
    )
    from show3d_kit.training.config import parse_overrides

    for v in variants:
        if v not in ABLATION_VARIANTS:
            raise KitError(f"unknown variant {v!r}; expected one of {', '.join(ABLATION_VARIANTS)}")
    throughput = Throughput(
        peak_tflops=H100_DENSE_BF16_TFLOPS if peak_tflops is None else peak_tflops,
        mfu=DEFAULT_MFU if mfu is None else mfu,
    )
    if not (0 < throughput.mfu <= 1 and throughput.peak_tflops > 0):
        raise KitError(
            f"--mfu must lie in (0, 1] and --peak-tflops be positive, got {throughput.mfu}, {throughput.peak_tflops}"
        )
    if measure_memory and no_memory:
        raise KitError("--measure-memory and --no-memory exclude each other")
    if max_side is not None and size_px is not None:
        raise KitError("give --size or --max-side, not both")
    if manifest is not None and not manifest.is_file():
        raise KitError("manifest not found", path=manifest)
    overrides, model_overrides = parse_overrides(sets)
    request = PlanRequest(
        scale=scale,
        variants=variants or ABLATION_VARIANTS,
        train_config=config_path,
        train_overrides=overrides,
        model_overrides=model_overrides,
        manifest=manifest,
        max_side=max_side,
        size_px=size_px,
        throughput=throughput,
        memory="none" if no_memory else "measure" if measure_memory else "estimate",
        device=device,
    )
    plan = make_plan(request)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        write_json(json_out, plan, indent=1)
    click.echo("\n".join(plan_table(plan)))


COMMANDS: list[click.Command] = [plan_cmd]
