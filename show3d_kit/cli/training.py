"""CLI commands of the training area: ``train``, ``predict``, ``train-all``."""

from __future__ import annotations

from pathlib import Path

import click

from show3d_kit.cli.models import backbone_weights_option, weights_flags, with_weights_flags
from show3d_kit.cli.shared.launching import launch_options, launcher_options
from show3d_kit.cli.shared.params import (
    CONFIG_PATH,
    NON_NEGATIVE_INT,
    POSITIVE_INT,
    config_set_option,
    loader_workers_option,
)
from show3d_kit.models.registry import TRAIN_SCALES, VARIANTS, variant_choice

_PATH = click.Path(path_type=Path)


@click.command("train", short_help="Train one VARIANT on TRAIN with frames from STORE.")
@click.option("--variant", required=True, type=variant_choice(), help="The Table 1 row.")
@click.option(
    "--config",
    "config_path",
    required=True,
    type=CONFIG_PATH,
    help="Train config (pipelines/train/*.toml).",
)
@click.option(
    "--model-config",
    type=CONFIG_PATH,
    default=None,
    help="Model config; default pipelines/variants/<VARIANT>.smoke.toml.",
)
@click.option(
    "--train",
    "train_manifest",
    required=True,
    type=_PATH,
    help="train.parquet (or clean/raw) manifest.",
)
@click.option(
    "--store", required=True, type=_PATH, help="Frame store written by `show3d-kit extract`."
)
@click.option(
    "--out", required=True, type=_PATH, help="RUN_DIR: checkpoint.pt, run.json, log.jsonl."
)
@click.option("--resume", is_flag=True, help="Continue RUN_DIR/checkpoint.pt at its step.")
@click.option(
    "--force", is_flag=True, help="Redo a run made for another request (instead of refusing)."
)
@click.option(
    "--init-checkpoint",
    type=_PATH,
    default=None,
    help="Initialise from a checkpoint.pt of the same variant (e.g. an expert's base).",
)
@backbone_weights_option("Backbone (encoder) weights file: the model config's weights.")
@click.option(
    "--allow-eval-side",
    is_flag=True,
    help="Train on a manifest that split wrote as its evaluation side (refused otherwise).",
)
@loader_workers_option()
@config_set_option("Override a config key (TOML value); model.KEY=VALUE for the model config.")
@click.option(
    "--tensorboard",
    "tensorboard",
    type=_PATH,
    default=None,
    help="Also write the run's curves as TensorBoard scalars to this folder (the track extra).",
)
@weights_flags
def train_cmd(
    variant: str,
    config_path: Path,
    model_config: Path | None,
    train_manifest: Path,
    store: Path,
    out: Path,
    resume: bool,
    force: bool,
    init_checkpoint: Path | None,
    backbone_weights: Path | None,
    allow_eval_side: bool,
    workers: int | None,
    sets: tuple[str, ...],
    allow_random_init: bool,
    allow_partial_weights: bool,
    tensorboard: Path | None,
) -> None:
    """Train VARIANT on TRAIN with frames from STORE (the paper's protocol: AdamW, lr 1e-5/1e-4,
    global batch 16, 8 epochs, paired flipping, epoch 8 kept). Writes RUN_DIR/checkpoint.pt (every N
    steps and at the end, atomically), RUN_DIR/run.json and RUN_DIR/log.jsonl. Under torchrun it
    trains data-parallel."""
    from show3d_kit.datasets.field_dataset import check_train_side
    from show3d_kit.training.config import parse_overrides
    from show3d_kit.training.loop import train
    from show3d_kit.training.requests import TrainRequest

    check_train_side(train_manifest, allow_eval_side=allow_eval_side)
    overrides, model_overrides = parse_overrides(sets)
    with_weights_flags(model_overrides, allow_random_init, allow_partial_weights, backbone_weights)
    request = TrainRequest(
        variant=variant,
        config_path=config_path,
        train_manifest=train_manifest,
        store=store,
        out=out,
        model_config_path=model_config,
        resume=resume,
        force=force,
        init_checkpoint=init_checkpoint,
        workers=workers,
        overrides=overrides,
        model_overrides=model_overrides,
        tensorboard_dir=tensorboard,
    )
    click.echo(str(train(request)))


@click.command("predict", short_help="Predict both hands of every row of MANIFEST.")
@click.option("--checkpoint", required=True, type=_PATH, help="A checkpoint.pt written by `train`.")
@click.option(
    "--manifest",
    required=True,
    type=_PATH,
    help="Manifest of the frames to predict (labels not needed).",
)
@click.option("--store", required=True, type=_PATH, help="Frame store holding those frames.")
@click.option("--out", required=True, type=_PATH, help="Prediction file to write (.npz).")
@click.option(
    "--experts",
    type=_PATH,
    default=None,
    help="Folder of object experts: DIR/<alias>.pt or DIR/<alias>/checkpoint.pt.",
)
@click.option(
    "--variant", default=None, type=variant_choice(), help="Refuse a checkpoint of another variant."
)
@click.option(
    "--allow-incomplete",
    is_flag=True,
    help="Predict with a checkpoint of an unfinished run (refused by default).",
)
@click.option("--batch-size", type=POSITIVE_INT, default=16, show_default=True)
@click.option("--workers", type=NON_NEGATIVE_INT, default=0, show_default=True)
@click.option(
    "--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True
)
def predict_cmd(
    checkpoint: Path,
    manifest: Path,
    store: Path,
    out: Path,
    experts: Path | None,
    variant: str | None,
    allow_incomplete: bool,
    batch_size: int,
    workers: int,
    device: str,
) -> None:
    """Predict both hands of every row of MANIFEST with CHECKPOINT; writes OUT (.npz, world mm,
    the kit's prediction format) with the variant, checkpoint sha256 and configs as metadata."""
    from show3d_kit.inference.predict import predict
    from show3d_kit.training.requests import PredictRequest

    request = PredictRequest(
        checkpoint=checkpoint,
        manifest=manifest,
        store=store,
        out=out,
        experts=experts,
        variant=variant,
        allow_incomplete=allow_incomplete,
        batch_size=batch_size,
        workers=workers,
        device=device,
    )
    click.echo(str(predict(request)))


@click.command("train-all", short_help="Train, predict and score the five rows of Table 1.")
@click.option(
    "--train",
    "train_manifest",
    required=True,
    type=_PATH,
    help="train.parquet of `show3d-kit split`.",
)
@click.option(
    "--eval", "eval_manifest", required=True, type=_PATH, help="eval.parquet of `show3d-kit split`."
)
@click.option("--store", required=True, type=_PATH, help="Frame store holding both sides' frames.")
@click.option(
    "--out",
    required=True,
    type=_PATH,
    help="RESULTS_DIR: runs/, predictions/, metrics/, ablation.md/.csv.",
)
@click.option(
    "--scale",
    type=click.Choice(TRAIN_SCALES),
    default="smoke",
    show_default=True,
    help="Model configs pipelines/variants/<V>.<scale>.toml and train config smoke.toml / full_1gpu.toml.",
)
@click.option(
    "--config",
    "config_path",
    type=CONFIG_PATH,
    default=None,
    help="Another train config for every variant.",
)
@click.option(
    "--variant",
    "variants",
    multiple=True,
    type=variant_choice(),
    help="Only these variants (repeatable); default all five.",
)
@loader_workers_option()
@config_set_option("Override a train config key; model.KEY=VALUE a model-config key of every row.")
@backbone_weights_option("Backbone weights file of the four DINOv3 rows (their model.weights).")
@click.option(
    "--resnet-weights",
    type=_PATH,
    default=None,
    help="Backbone weights file of the official ResNet-50 row.",
)
@weights_flags
@click.option(
    "--force", is_flag=True, help="Redo a run made for another request (instead of refusing)."
)
@click.option(
    "--seed",
    "seeds",
    multiple=True,
    type=NON_NEGATIVE_INT,
    help="Train every row with this seed (repeatable): RESULTS_DIR/seed<K>/ each, and "
    "RESULTS_DIR/ablation.md their mean and sd. Default: the config's seed, one table.",
)
@click.option(
    "--tensorboard",
    "tensorboard",
    type=_PATH,
    default=None,
    help="TensorBoard root: each run also writes its curves to ROOT/[seed<K>/]<variant>/, so "
    "`tensorboard --logdir ROOT` shows them side by side (the track extra).",
)
@launcher_options
def train_all_cmd(
    train_manifest: Path,
    eval_manifest: Path,
    store: Path,
    out: Path,
    scale: str,
    config_path: Path | None,
    variants: tuple[str, ...],
    workers: int | None,
    sets: tuple[str, ...],
    backbone_weights: Path | None,
    resnet_weights: Path | None,
    allow_random_init: bool,
    allow_partial_weights: bool,
    force: bool,
    seeds: tuple[int, ...],
    tensorboard: Path | None,
    launch: dict,
) -> None:
    """Train the five variants of the paper's Table 1 on TRAIN, predict and score EVAL, and write the
    ablation table (Left, Right, Mean ADE in mm, Acc@10 in %; zeros and training-mean reference rows)
    to RESULTS_DIR/ablation.md and ablation.csv. Complete runs of the same request are reused
    (resumable); a run made for another request is refused with the difference, or redone with --force."""
    from show3d_kit.models.registry import check_variant_configs, train_all_model_overrides
    from show3d_kit.training.config import parse_overrides
    from show3d_kit.training.requests import TrainAllRequest

    overrides, model_overrides = parse_overrides(sets)
    with_weights_flags(model_overrides, allow_random_init, allow_partial_weights, backbone_weights)
    per_variant = train_all_model_overrides(
        variants or VARIANTS, model_overrides, str(resnet_weights) if resnet_weights else None
    )
    check_variant_configs(scale, per_variant)  # refuse before the first row trains
    request = TrainAllRequest(
        train_manifest=train_manifest,
        eval_manifest=eval_manifest,
        store=store,
        out=out,
        scale=scale,
        variants=variants or VARIANTS,
        train_config=config_path,
        workers=workers,
        overrides=overrides,
        model_overrides=per_variant,
        force=force,
        seeds=tuple(dict.fromkeys(seeds)),
        tensorboard_root=tensorboard,
    )
    options = launch_options(launch, out)
    if options is None:
        from show3d_kit.experiments.ablation import train_all

        path = train_all(request)
    else:
        from show3d_kit.launch import fanout

        path = fanout.train_all(request, options)
    click.echo(path.read_text(encoding="utf-8"))


COMMANDS: list[click.Command] = [train_cmd, predict_cmd, train_all_cmd]
