"""CLI commands of the science area: compare (paired ΔADE with a bootstrap CI), features (frozen-encoder cache)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from show3d_kit.cli.launching import launch_options, launcher_options
from show3d_kit.cli.params import NON_NEGATIVE_INT

_PATH = click.Path(path_type=Path)


@click.command("compare")
@click.argument("pred_a", type=_PATH)
@click.argument("pred_b", type=_PATH)
@click.option(
    "--labels",
    required=True,
    type=_PATH,
    help="Reference labels: a labelled parquet manifest or a labels.jsonl (as for evaluate).",
)
@click.option(
    "--manifest",
    type=_PATH,
    default=None,
    help="Optional test manifest: frames known without a target (as for evaluate).",
)
@click.option(
    "--by",
    type=click.Choice(["recording", "clip", "subject"]),
    default=None,
    help="What the bootstrap resamples [default: clip when the labels carry clip ids, else recording].",
)
@click.option("--n-boot", type=int, default=2000, show_default=True, help="Bootstrap resamples.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the resamples.")
@click.option("--json", "json_out", type=_PATH, default=None, help="Write the result JSON here.")
def compare_cmd(
    pred_a: Path,
    pred_b: Path,
    labels: Path,
    manifest: Path | None,
    by: str | None,
    n_boot: int,
    seed: int,
    json_out: Path | None,
) -> None:
    """Paired difference ΔADE = ADE(B) - ADE(A) (mm) of PRED_A and PRED_B on the targets both
    score, per field and for the mean over hands, with its 95 % CI by bootstrap over groups
    and the share of draws in which B is better."""
    from show3d_kit.atomic import write_text_atomic
    from show3d_kit.evaluation.compare import compare, format_comparison

    result = compare(pred_a, pred_b, labels, manifest=manifest, by=by, n_boot=n_boot, seed=seed)
    click.echo(format_comparison(result), nl=False)
    if json_out is not None:
        write_text_atomic(json_out, json.dumps(result, indent=2) + "\n")
        click.echo(f"wrote {json_out}")


@click.command("features")
@click.option("--store", required=True, type=_PATH, help="Frame store (show3d-kit extract).")
@click.option(
    "--model-config",
    "model_config",
    required=True,
    type=_PATH,
    help="Model config whose encoder (backbone, weights, input size) makes the features.",
)
@click.option("--out", required=True, type=_PATH, help="Feature store folder to write.")
@click.option("--weights", default=None, help="Backbone weights file (overrides the config's).")
@click.option("--batch-size", type=int, default=32, show_default=True)
@click.option("--force", is_flag=True, help="Replace --out if it exists.")
def features_cmd(
    store: Path, model_config: Path, out: Path, weights: str | None, batch_size: int, force: bool
) -> None:
    """Run the encoder of --model-config once over every stored frame of both views of --store
    and write a feature store (with the encoder's identity) for encoder = "frozen" models."""
    from show3d_kit.models.feature_extract import write_features

    meta = write_features(
        store, model_config, out, weights=weights, batch_size=batch_size, force=force
    )
    enc = meta["encoder"]
    click.echo(
        f"wrote {out}: {meta['frames']} frames x 2 views of {meta['recordings']} recordings, "
        f"{enc['backbone']} maps {enc['channels']}x{meta['grid_hw'][0]}x{meta['grid_hw'][1]} "
        f"(stride {enc['feature_stride_px']} px at {enc['input_size_px'][0]}x{enc['input_size_px'][1]})"
    )


@click.command("science")
@click.option(
    "--config",
    "config_path",
    type=_PATH,
    default="pipelines/science/science.toml",
    show_default=True,
    help="The rows, seeds and bootstrap settings.",
)
@click.option("--train", "train_manifest", required=True, type=_PATH, help="Train split (parquet).")
@click.option("--eval", "eval_manifest", required=True, type=_PATH, help="Eval split (parquet).")
@click.option("--store", required=True, type=_PATH, help="Frame store.")
@click.option("--features", type=_PATH, default=None, help="Feature store of the frozen rows.")
@click.option("--out", required=True, type=_PATH, help="Results folder.")
@click.option(
    "--workers", type=NON_NEGATIVE_INT, default=0, show_default=True, help="Data-loader workers."
)
@launcher_options
def science_cmd(
    config_path: Path,
    train_manifest: Path,
    eval_manifest: Path,
    store: Path,
    features: Path | None,
    out: Path,
    workers: int,
    launch: dict,
) -> None:
    """Train every row of the science table with each seed, score it, and write OUT/ablation.md
    (mean ± std over seeds, step-wise ΔADE with its 95 % CI), the JSSR diagnostics and the
    resolvability numbers."""
    from show3d_kit.science.run import run_science

    options = launch_options(launch, out)
    if options is None:
        path = run_science(
            config_path,
            train_manifest,
            eval_manifest,
            store,
            out,
            features=features,
            workers=workers,
        )
    else:
        from show3d_kit.launch import fanout
        from show3d_kit.science.run import ScienceRequest

        request = ScienceRequest(
            config_path, train_manifest, eval_manifest, store, out, features, workers
        )
        path = fanout.science(request, options)
    click.echo(path.read_text(), nl=False)
    click.echo(f"wrote {path}")


@click.command("subsample")
@click.argument("manifest", type=_PATH)
@click.option(
    "--every", type=int, required=True, help="Keep frames whose index is a multiple of this."
)
@click.option("--out", required=True, type=_PATH, help="Manifest to write (same kind).")
def subsample_cmd(manifest: Path, every: int, out: Path) -> None:
    """Keep the rows of MANIFEST whose frame index is a multiple of --every (e.g. 6: 10 fps)."""
    from show3d_kit.science.subsample import subsample

    kept, total = subsample(manifest, every, out)
    click.echo(f"wrote {out}: {kept} of {total} rows (frame index a multiple of {every})")


COMMANDS: list[click.Command] = [compare_cmd, features_cmd, science_cmd, subsample_cmd]
