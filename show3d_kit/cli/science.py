"""CLI commands of the science area: compare (paired ΔADE with a BCa CI and a sign-flip
p-value), features (frozen-encoder cache), science (the table), diagnose (the JSSR stage)."""

from __future__ import annotations

from pathlib import Path

import click

from show3d_kit.cli.models import backbone_weights_option
from show3d_kit.cli.shared.launching import launch_options, launcher_options
from show3d_kit.cli.shared.params import CONFIG_PATH, NON_NEGATIVE_INT

_PATH = click.Path(path_type=Path)


@click.command("compare", short_help="Paired ΔADE of PRED_B against PRED_A, with its 95 % CI.")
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
    score, per field and for the mean over hands, with its 95 % BCa CI by bootstrap over groups
    and the two-sided sign-flip permutation p-value over the same groups."""
    from show3d_kit.atomic import write_json
    from show3d_kit.evaluation.compare import compare, format_comparison

    result = compare(pred_a, pred_b, labels, manifest=manifest, by=by, n_boot=n_boot, seed=seed)
    click.echo(format_comparison(result), nl=False)
    if json_out is not None:
        write_json(json_out, result)
        click.echo(f"wrote {json_out}")


@click.command("features", short_help="Cache a frozen encoder's features of every stored frame.")
@click.option("--store", required=True, type=_PATH, help="Frame store (show3d-kit extract).")
@click.option(
    "--model-config",
    "model_config",
    required=True,
    type=CONFIG_PATH,
    help="Model config whose encoder (backbone, weights, input size) makes the features.",
)
@click.option("--out", required=True, type=_PATH, help="Feature store folder to write.")
@backbone_weights_option("Backbone weights file (overrides the config's).")
@click.option("--batch-size", type=int, default=32, show_default=True)
@click.option("--force", is_flag=True, help="Replace --out if it exists.")
def features_cmd(
    store: Path,
    model_config: Path,
    out: Path,
    backbone_weights: str | None,
    batch_size: int,
    force: bool,
) -> None:
    """Run the encoder of --model-config once over every stored frame of both views of --store
    and write a feature store (with the encoder's identity) for encoder = "frozen" models."""
    from show3d_kit.features.encode import write_features

    meta = write_features(
        store, model_config, out, weights=backbone_weights, batch_size=batch_size, force=force
    )
    enc = meta["encoder"]
    click.echo(
        f"wrote {out}: {meta['frames']} frames x 2 views of {meta['recordings']} recordings, "
        f"{enc['backbone']} maps {enc['channels']}x{meta['grid_hw'][0]}x{meta['grid_hw'][1]} "
        f"(stride {enc['feature_stride_px']} px at {enc['input_size_px'][0]}x{enc['input_size_px'][1]})"
    )


@click.command("science", short_help="Train and score the science table's rows over seeds.")
@click.option(
    "--config",
    "config_path",
    type=CONFIG_PATH,
    default=None,
    help="The rows, seeds and bootstrap settings [default: pipelines/science/science.toml].",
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
    config_path: Path | None,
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
    from show3d_kit.resources import pipeline_file
    from show3d_kit.science.run import run_science

    options = launch_options(launch, out)
    if options is None:
        path = run_science(
            config_path or pipeline_file("science/science.toml"),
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
            config_path or pipeline_file("science/science.toml"),
            train_manifest,
            eval_manifest,
            store,
            out,
            features,
            workers,
        )
        path = fanout.science(request, options)
    click.echo(path.read_text(), nl=False)
    click.echo(f"wrote {path}")


@click.command("diagnose", short_help="Diagnose the JSSR stage of full_jssr checkpoints.")
@click.argument("checkpoints", nargs=-1, required=True, type=_PATH)
@click.option("--manifest", required=True, type=_PATH, help="Samples to diagnose (parquet).")
@click.option("--store", required=True, type=_PATH, help="Frame store.")
@click.option("--out", type=_PATH, default=None, help="Folder for diagnostics.md / .json.")
@click.option(
    "--selector-only",
    is_flag=True,
    help="Freeze the trunk and train only the selection (phi, q, r) on KL(pi || P) alone.",
)
@click.option("--samples", type=int, default=64, show_default=True, help="Selector-only: samples.")
@click.option(
    "--steps", type=int, default=400, show_default=True, help="Selector-only / probe: steps."
)
@click.option(
    "--lr", type=float, default=3e-3, show_default=True, help="Selector-only / probe: Adam lr."
)
@click.option(
    "--sigma-mm",
    type=float,
    default=None,
    help="Selector-only / probe: width of the target pi [default: the checkpoint's surface_sigma_mm].",
)
@click.option(
    "--probe",
    "probe_heldout",
    type=_PATH,
    default=None,
    help="Probe the selection's evidence: fresh selections trained on KL(pi || P) over all of "
    "--manifest, the trunk frozen, scored on this held-out manifest (one checkpoint).",
)
@click.option("--json", "json_out", type=_PATH, default=None, help="Selector-only / probe: JSON.")
def diagnose_cmd(
    checkpoints: tuple[Path, ...],
    manifest: Path,
    store: Path,
    out: Path | None,
    selector_only: bool,
    samples: int,
    steps: int,
    lr: float,
    sigma_mm: float | None,
    probe_heldout: Path | None,
    json_out: Path | None,
) -> None:
    """The JSSR-stage diagnostics of full_jssr CHECKPOINTS on --manifest (into --out), or,
    with --selector-only, the selection trained alone on its target (one checkpoint), or, with
    --probe, fresh selections trained on --manifest and scored on held-out samples."""
    from show3d_kit.atomic import write_json, write_text_atomic
    from show3d_kit.errors import KitError

    if probe_heldout is not None:
        from show3d_kit.science.probe import format_probe, selection_probe

        if len(checkpoints) != 1 or selector_only:
            raise KitError("diagnose --probe: pass one checkpoint, without --selector-only")
        result = selection_probe(
            checkpoints[0], manifest, probe_heldout, store, steps=steps, lr=lr, sigma_mm=sigma_mm
        )
        text = format_probe(result)
        click.echo(text, nl=False)
        if json_out is not None:
            write_json(json_out, result)
            write_text_atomic(json_out.with_suffix(".md"), text)
            click.echo(f"wrote {json_out}")
        return

    if not selector_only:
        from show3d_kit.science.diagnostics import write_diagnostics

        if out is None:
            raise KitError("diagnose: pass --out (or --selector-only)")
        path = write_diagnostics(list(checkpoints), manifest, store, out, title=checkpoints[0].name)
        click.echo(path.read_text(), nl=False)
        click.echo(f"wrote {path}")
        return
    from show3d_kit.science.selector import format_selector_only, selector_only_check

    if len(checkpoints) != 1:
        raise KitError("diagnose --selector-only: pass one checkpoint")
    result = selector_only_check(
        checkpoints[0], manifest, store, samples=samples, steps=steps, lr=lr, sigma_mm=sigma_mm
    )
    click.echo(format_selector_only(result), nl=False)
    if json_out is not None:
        write_json(json_out, result)
        click.echo(f"wrote {json_out}")


@click.command("subsample", short_help="Keep the rows whose frame index is a multiple of --every.")
@click.argument("manifest", type=_PATH)
@click.option(
    "--every", type=int, required=True, help="Keep frames whose index is a multiple of this."
)
@click.option("--out", required=True, type=_PATH, help="Manifest to write (same kind).")
def subsample_cmd(manifest: Path, every: int, out: Path) -> None:
    """Keep the rows of MANIFEST whose frame index is a multiple of --every (e.g. 6: 10 fps)."""
    from show3d_kit.data.subsample import subsample

    kept, total = subsample(manifest, every, out)
    click.echo(f"wrote {out}: {kept} of {total} rows (frame index a multiple of {every})")


COMMANDS: list[click.Command] = [
    compare_cmd,
    features_cmd,
    science_cmd,
    diagnose_cmd,
    subsample_cmd,
]
