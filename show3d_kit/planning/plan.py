"""The compute plan of a training run (`show3d-kit plan`): what one variant costs before it runs.

For each Table 1 row at a scale (``pipelines/variants/<V>.<scale>.toml`` with a train
config, ``pipelines/train/full_1gpu.toml`` at full scale):

- parameters, encoder and the rest (:func:`parameter_counts`, built on the meta device);
- FLOPs of one training sample, forward and backward, counted by
  ``torch.utils.flop_counter.FlopCounterMode`` on a forward + backward of the real
  architecture with fake tensors (shapes only, no arithmetic;
  :class:`show3d_kit.planning.step_cost.StepTracer`),
  at the config's micro-batch and divided by it (every counted operator is linear in
  the batch);
- the peak memory of one training micro-batch, estimated in the same fake training step
  (:func:`show3d_kit.planning.step_cost.estimate_step`, seconds on the CPU), or with
  ``memory="measure"`` measured by a real forward + backward in a fresh process (on a
  GPU at the config's micro-batch, else on the CPU at micro-batch 1 and scaled);
- the projected hours of the config's epochs on one H100 at a stated model-FLOPs
  utilisation (:class:`Throughput`), and the samples per second that implies;
- with a manifest, the frame store's size on disk (:func:`store_projection`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from show3d_kit.config import to_dict
from show3d_kit.constants import ABLATION_VARIANTS, PAPER_TRAIN_TARGETS
from show3d_kit.models.model_config import ModelConfig, load_model_config
from show3d_kit.models.registry import count_parameters, variant_config_path
from show3d_kit.resources import pipeline_file
from show3d_kit.training.config import TrainConfig, load_train_config

#: H100 SXM dense bf16 tensor-core peak (NVIDIA's datasheet, without sparsity), TFLOP/s.
H100_DENSE_BF16_TFLOPS: float = 989.0
#: The model-FLOPs utilisation assumed for the projection (a typical ViT fine-tuning figure).
DEFAULT_MFU: float = 0.40
#: Train config of each scale.
TRAIN_CONFIGS: dict[str, Path] = {
    "smoke": pipeline_file("train/smoke.toml"),
    "full": pipeline_file("train/full_1gpu.toml"),
}


@dataclass(frozen=True)
class Throughput:
    """The assumption behind the hours: ``mfu`` of ``peak_tflops`` is spent on the model's FLOPs."""

    peak_tflops: float = H100_DENSE_BF16_TFLOPS
    mfu: float = DEFAULT_MFU

    @property
    def flops_per_s(self) -> float:
        return self.peak_tflops * 1e12 * self.mfu

    def line(self) -> str:
        return (
            f"assumed: one H100 at {self.mfu:.0%} model-FLOPs utilisation of "
            f"{self.peak_tflops:g} TFLOP/s dense bf16 = {self.flops_per_s / 1e12:.0f} TFLOP/s"
        )


def resolve_model_config(
    variant: str, scale: str, overrides: dict[str, Any] | None = None
) -> ModelConfig:
    """``pipelines/variants/<variant>.<scale>.toml`` with ``model.*`` overrides on top."""
    return load_model_config(variant_config_path(variant, scale), dict(overrides or {}))


def parameter_counts(variant: str, config: ModelConfig) -> dict[str, int]:
    """Encoder, head and total parameters, the model built on the meta device (no memory)."""
    from show3d_kit.planning.step_cost import meta_model

    return count_parameters(meta_model(variant, config))


def epoch_samples(manifest: Path | None) -> tuple[int, str]:
    """Training samples of one epoch (target rows) and where the number comes from."""
    if manifest is None:
        return PAPER_TRAIN_TARGETS, "the paper's clip-held-out training targets (72,307)"
    from show3d_kit.data.schema import read_manifest
    from show3d_kit.planning.store_size import MANIFEST_KINDS, target_rows

    return target_rows(read_manifest(manifest, MANIFEST_KINDS)), f"target rows of {manifest}"


def projected_hours(
    flops_per_sample: float, samples: int, train: TrainConfig, throughput: Throughput
) -> dict[str, float]:
    """Steps and hours of ``train.epochs`` epochs (the last partial global batch dropped)."""
    steps_per_epoch = samples // train.global_batch
    trained = steps_per_epoch * train.global_batch * train.epochs
    seconds = flops_per_sample * trained / throughput.flops_per_s
    return {
        "steps": float(steps_per_epoch * train.epochs),
        "samples_trained": float(trained),
        "h100_hours": seconds / 3600.0,
        "h100_samples_per_s": throughput.flops_per_s / flops_per_sample,
    }


#: How ``plan`` gets each variant's peak memory: a fake training step (seconds, the
#: default), a real one in a fresh process (the GPU's exact figure; minutes per row on a
#: CPU), or not at all.
MemoryMode = Literal["estimate", "measure", "none"]
MEMORY_MODES: tuple[str, ...] = ("estimate", "measure", "none")


@dataclass(frozen=True)
class PlanRequest:
    """What :func:`make_plan` is asked for (built alike by the CLI and the tests)."""

    scale: str
    variants: tuple[str, ...] = ABLATION_VARIANTS
    #: Train config; ``None``: :data:`TRAIN_CONFIGS` of the scale.
    train_config: Path | None = None
    train_overrides: Mapping[str, Any] = field(default_factory=dict)
    #: ``model.*`` overrides on top of each variant's config.
    model_overrides: Mapping[str, Any] = field(default_factory=dict)
    #: Train manifest: samples per epoch and the store's size (``None``: the paper's count).
    manifest: Path | None = None
    #: The stored frames' longest side, or their exact ``(width, height)``, for the store's
    #: size (both ``None``: the scale's ``pipelines/store.toml``).
    max_side: int | None = None
    size_px: tuple[int, int] | None = None
    throughput: Throughput = Throughput()
    memory: MemoryMode = "estimate"
    #: Where ``memory="measure"`` runs: ``auto`` (a GPU when there is one), ``cpu``, ``cuda``.
    device: str = "auto"
    progress: bool = True

    def __post_init__(self) -> None:
        if self.memory not in MEMORY_MODES:
            raise ValueError(f"memory {self.memory!r}: expected one of {', '.join(MEMORY_MODES)}")


def plan_variant(
    request: PlanRequest, variant: str, train: TrainConfig, samples: int
) -> dict[str, Any]:
    """The plan of one variant (the JSON's ``variants.<variant>``): one fake training step
    gives the FLOPs and (by default) the memory estimate."""
    from show3d_kit.planning.memory import measure_in_subprocess
    from show3d_kit.planning.step_cost import estimate_step, meta_model

    config = resolve_model_config(variant, request.scale, dict(request.model_overrides))
    model = meta_model(variant, config)
    params = count_parameters(model)
    window, size = int(model.window), [int(s) for s in model.input_size_px]
    estimate = estimate_step(
        model, train.micro_batch, bf16=train.bf16, optimizer=request.memory == "estimate"
    )
    flops = estimate.flops_per_sample(train.micro_batch)
    out: dict[str, Any] = {
        "model_config": str(variant_config_path(variant, request.scale)),
        "backbone": config.backbone,
        "input_size_px": size,
        "window": window,
        "encoder_passes_per_sample": 1 if variant == "official_resnet50" else 2 * window,
        "params": params["total"],
        "params_encoder": params["backbone"],
        "params_head": params["head"],
        "flops_per_sample": flops["total"],
        "flops_forward_per_sample": flops["forward"],
        "flops_backward_per_sample": flops["backward"],
    }
    out.update(projected_hours(flops["total"], samples, train, request.throughput))
    if request.memory == "estimate":
        out.update(estimate.plan_entry(train.micro_batch, train.bf16))
    elif request.memory == "measure":
        out.update(measure_in_subprocess(variant, to_dict(config), to_dict(train), request.device))
    return out


def make_plan(request: PlanRequest) -> dict[str, Any]:
    """The whole plan: assumptions, the store (with a manifest) and one entry per variant."""
    from show3d_kit.data.store_settings import load_store_settings
    from show3d_kit.planning.store_size import store_projection
    from show3d_kit.progress import progress_bar
    from show3d_kit.provenance import git_commit

    scale, throughput = request.scale, request.throughput
    config_path = Path(request.train_config or TRAIN_CONFIGS[scale])
    train = load_train_config(config_path, dict(request.train_overrides))
    samples, samples_from = epoch_samples(request.manifest)
    plan: dict[str, Any] = {
        "scale": scale,
        "git_commit": git_commit(),
        "train_config": str(config_path),
        "train": to_dict(train),
        "model_overrides": dict(request.model_overrides),
        "epochs": train.epochs,
        "samples_per_epoch": samples,
        "samples_per_epoch_from": samples_from,
        "memory": request.memory,
        "assumptions": {
            "peak_tflops": throughput.peak_tflops,
            "mfu": throughput.mfu,
            "line": throughput.line(),
        },
        "variants": {},
    }
    if request.manifest is not None:
        side, size = request.max_side, request.size_px
        if side is None and size is None:
            settings = load_store_settings(scale)
            side, size = settings.max_side_px, settings.size_px
        plan["store"] = store_projection(request.manifest, side, size)
    bar = progress_bar(request.variants, desc="plan", unit="variant", disable=not request.progress)
    for variant in bar:
        bar.set_postfix_str(variant)
        plan["variants"][variant] = plan_variant(request, variant, train, samples)
    return plan


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f}"


def plan_table(plan: dict[str, Any]) -> list[str]:
    """The plan as a Markdown table, with the assumption and the memory method under it."""
    lines = [
        "| variant | encoder | T | params (enc + rest) | GFLOP/sample (fwd+bwd) "
        "| peak GiB (micro-batch) | H100 samples/s | H100 hours |",
        "|---|---|---|---|---|---|---|---|",
    ]
    methods: set[str] = set()
    for variant, row in plan["variants"].items():
        w, h = row["input_size_px"]
        params = f"{row['params'] / 1e6:.1f} M ({row['params_encoder'] / 1e6:.1f} + {row['params_head'] / 1e6:.1f})"
        memory = "not measured"
        if "peak_memory_bytes" in row:
            memory = f"{_gib(row['peak_memory_bytes'])} ({row['memory_micro_batch']}, {row['memory_device']})"
            methods.add(row["memory_method"])
        lines.append(
            f"| {variant} | {row['backbone']} {w}x{h} | {row['window']} | {params} "
            f"| {row['flops_per_sample'] / 1e9:,.0f} | {memory} "
            f"| {row['h100_samples_per_s']:,.1f} | {row['h100_hours']:,.2f} |"
        )
    lines.append("")
    lines.append(
        f"{plan['epochs']} epochs of {plan['samples_per_epoch']:,} samples "
        f"({plan['samples_per_epoch_from']}); {plan['assumptions']['line']}."
    )
    lines += [f"Memory: {m}." for m in sorted(methods)]
    store = plan.get("store")
    if store:
        lines.append(
            f"Store: {store['frames_per_view']:,} frames x 2 views at "
            f"{store['frame_size_px'][0]}x{store['frame_size_px'][1]} {store['format']}: "
            f"{store['size_bytes'] / 1e9:,.2f} GB ({store['method']})."
        )
    return lines
