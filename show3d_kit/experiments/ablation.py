"""``train-all``: the paper's Table 1 (tab:block-ablation) on a local split.

Trains the five variants (``constants.ABLATION_VARIANTS``) on TRAIN, predicts the
EVAL manifest, scores it and writes the table with the paper's columns (Left,
Right, Mean ADE in mm, Acc@10 in %), with the zeros and training-mean predictors
as reference rows::

    RESULTS_DIR/runs/<variant>/           the training run (checkpoint.pt, run.json, log.jsonl)
    RESULTS_DIR/predictions/<name>.npz    eval predictions of each row
    RESULTS_DIR/metrics/<name>.json       the evaluate() result of each row
    RESULTS_DIR/ablation.md, ablation.csv the table

A variant whose run is complete and was made for this request (variant, scale,
resolved configs, train manifest, store settings: training/staleness.py) is not
trained again, and a prediction of exactly its checkpoint and the eval manifest
(their sha256 in the prediction's metadata) is not made again: an interrupted
``train-all`` resumes. A run made for another request is refused with the
difference, or redone with ``force``.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from pathlib import Path
from typing import Any

from show3d_kit.atomic import write_json, write_text_atomic
from show3d_kit.constants import ABLATION_ROW_NAMES
from show3d_kit.errors import KitError
from show3d_kit.evaluation.baselines import (
    BASELINE_ROW_NAMES,
    baseline_key,
    write_reference_baselines,
)
from show3d_kit.evaluation.steps import STEP_CSV_COLUMNS, step_cells, step_comparisons, step_csv
from show3d_kit.machine import machine, results_stamp
from show3d_kit.models.registry import TRAIN_SCALES as SCALES
from show3d_kit.models.registry import default_model_config_path, require_variant
from show3d_kit.ownership import claim_folder
from show3d_kit.provenance import file_sha256, git_commit
from show3d_kit.resources import pipeline_file
from show3d_kit.training.checkpoint import CHECKPOINT_NAME
from show3d_kit.training.config import load_train_config
from show3d_kit.training.distributed import setup, teardown
from show3d_kit.training.loop import read_run, train
from show3d_kit.training.requests import PredictRequest, TrainAllRequest, TrainRequest

#: The train config of each scale (the full scale names the one-GPU file; 8 GPUs: see docs/training.md).
TRAIN_CONFIGS = {
    "smoke": pipeline_file("train/smoke.toml"),
    "full": pipeline_file("train/full_1gpu.toml"),
}
COLUMNS = ("Method", "Left", "Right", "Mean ADE", "Acc@10")


def _row(name: str, key: str, result: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    paper = result["paper"]
    return {
        "method": name,
        "key": key,
        "left_ade_mm": paper["left_ade_mm"],
        "right_ade_mm": paper["right_ade_mm"],
        "mean_ade_mm": paper["mean_ade_mm"],
        "acc10_percent": paper["acc@10_percent"],
        **extra,
    }


def _f(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def format_markdown(rows: list[dict[str, Any]], caption: str) -> str:
    """The table as Markdown (ADE in mm, 3 decimals; Acc@10 in %, 2 decimals, as in the paper)."""
    lines = [
        caption,
        "",
        "| " + " | ".join(COLUMNS) + " | Train s | ΔADE vs row above | 95 % CI | p (sign-flip) |",
        "|" + "---|" * (len(COLUMNS) + 4),
    ]
    for r in rows:
        secs = r.get("train_seconds")
        delta, ci, p_better = step_cells(r.get("step"))
        lines.append(
            f"| {r['method']} | {_f(r['left_ade_mm'], 3)} | {_f(r['right_ade_mm'], 3)} | {_f(r['mean_ade_mm'], 3)}"
            f" | {_f(r['acc10_percent'], 2)} | {'' if secs is None else f'{secs:.0f}'} | {delta} | {ci} | {p_better} |"
        )
    return "\n".join(lines) + "\n"


#: The columns of ``ablation.csv`` (read back by the report).
CSV_COLUMNS: tuple[str, ...] = (
    "method",
    "key",
    "left_ade_mm",
    "right_ade_mm",
    "mean_ade_mm",
    "acc10_percent",
    "train_seconds",
    "predict_seconds",
    *STEP_CSV_COLUMNS,
)


def format_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(list(CSV_COLUMNS))
    for r in rows:
        writer.writerow(
            [
                r["method"],
                r["key"],
                r["left_ade_mm"],
                r["right_ade_mm"],
                r["mean_ade_mm"],
                r["acc10_percent"],
                r.get("train_seconds", ""),
                r.get("predict_seconds", ""),
                *step_csv(r.get("step")),
            ]
        )
    return buf.getvalue()


def prediction_current(pred: Path, checkpoint: Path, manifest: Path) -> bool:
    """Whether ``pred`` is a prediction of exactly ``checkpoint`` on exactly ``manifest`` (sha256)."""
    from show3d_kit.submission.predfile import read_predictions

    if not pred.is_file():
        return False
    try:
        meta = read_predictions(pred).metadata
    except KitError:
        return False
    return meta.get("checkpoint_sha256") == file_sha256(checkpoint) and (
        meta.get("manifest", {}).get("sha256") == file_sha256(manifest)
    )


def _evaluate(pred: Path, eval_manifest: Path, metrics_path: Path) -> dict[str, Any]:
    from show3d_kit.evaluation.evaluate import evaluate

    result = evaluate(pred, eval_manifest, by=())
    write_json(metrics_path, result, default=str)
    return result


def train_config_path(request: TrainAllRequest) -> Path:
    """The train config of every row: the request's, else its scale's; refuses a bad request."""
    if request.scale not in SCALES:
        raise KitError(f"unknown scale {request.scale!r}; expected one of {', '.join(SCALES)}")
    for variant in request.variants:
        require_variant(variant)
    return Path(request.train_config) if request.train_config else TRAIN_CONFIGS[request.scale]


def train_all(request: TrainAllRequest) -> Path:
    """Train, predict and score every variant; returns ``RESULTS_DIR/ablation.md``.
    With ``request.seeds``: every seed's table (``seed<k>/``), then their summary."""
    train_config_path(request)
    if not request.seeds:
        return _train_all_one(request)
    is_main = int(os.environ.get("RANK", "0")) == 0
    if is_main:
        claim_folder(request.out, "train-all")  # the seeds' folders and their summary
    for sub in request.seed_requests():
        _train_all_one(sub)
    return write_seed_summary(request) if is_main else Path(request.out) / "ablation.md"


def _train_all_one(request: TrainAllRequest) -> Path:
    config_path = train_config_path(request)
    # Under torchrun every process trains; only rank 0 predicts, scores and writes the table.
    is_main = int(os.environ.get("RANK", "0")) == 0
    if is_main:
        claim_folder(request.out, "train-all")  # never a folder the kit did not make
    overrides = dict(request.overrides) or None
    world = setup(load_train_config(config_path, overrides).device)  # one group for all runs
    try:
        return _train_all(request, config_path, is_main)
    finally:
        teardown(world)


def train_row(request: TrainAllRequest, variant: str) -> Path:
    """One row of a ``train-all`` on its own (a launcher's job): its run trained (or reused,
    resumed, refused as ``train`` does) and its eval prediction made unless current.
    Returns the run folder; the table is the ``train_all`` call's once every row is done."""
    config_path = train_config_path(request)
    if variant not in request.variants:
        raise KitError(f"variant {variant!r} is not a row of this request")
    _train_and_predict(request, variant, config_path, int(os.environ.get("RANK", "0")) == 0)
    return Path(request.out) / "runs" / variant


def _train_and_predict(
    request: TrainAllRequest, variant: str, config_path: Path, is_main: bool
) -> float | None:
    """Train ``variant``'s run and, on the main process, predict the eval manifest unless its
    prediction is current; returns the seconds predict took (None: not predicted here)."""
    from show3d_kit.inference.predict import predict

    out, eval_manifest = Path(request.out), Path(request.eval_manifest)
    run_dir = out / "runs" / variant
    checkpoint = run_dir / CHECKPOINT_NAME
    train(
        TrainRequest(
            variant=variant,
            config_path=config_path,
            train_manifest=Path(request.train_manifest),
            store=Path(request.store),
            out=run_dir,
            model_config_path=default_model_config_path(variant, request.scale),
            resume=True,
            force=request.force,
            workers=request.workers,
            scale=request.scale,
            overrides=dict(request.overrides),
            model_overrides=dict(request.model_overrides.get(variant) or {}),
            tensorboard_dir=(
                None
                if request.tensorboard_root is None
                else Path(request.tensorboard_root) / variant
            ),
        )
    )
    if not is_main:
        return None
    pred = out / "predictions" / f"{variant}.npz"
    t_pred = time.perf_counter()
    if not prediction_current(pred, checkpoint, eval_manifest):
        # a request that stops the runs early (max_steps) predicts with their last checkpoints
        stopped_early = load_train_config(config_path, dict(request.overrides) or None).max_steps
        predict(
            PredictRequest(
                checkpoint=checkpoint,
                manifest=eval_manifest,
                store=Path(request.store),
                out=pred,
                workers=request.workers or 0,
                progress=request.progress,
                allow_incomplete=stopped_early > 0,
            )
        )
    return time.perf_counter() - t_pred


def _train_all(request: TrainAllRequest, config_path: Path, is_main: bool) -> Path:
    out, eval_manifest = Path(request.out), Path(request.eval_manifest)
    train_manifest = Path(request.train_manifest)
    rows: list[dict[str, Any]] = []
    row_predictions: list[Path] = []
    timings: dict[str, Any] = {}
    stopped_early = load_train_config(config_path, dict(request.overrides) or None).max_steps > 0
    references = (
        write_reference_baselines(eval_manifest, train_manifest, out / "predictions")
        if is_main
        else {}
    )
    for kind, pred in references.items():
        key = baseline_key(kind)
        metrics = _evaluate(pred, eval_manifest, out / "metrics" / f"{key}.json")
        row_predictions.append(pred)
        rows.append(_row(BASELINE_ROW_NAMES[kind], key, metrics, {}))
    for variant in request.variants:
        started = time.perf_counter()
        predict_seconds = _train_and_predict(request, variant, config_path, is_main)
        if not is_main:
            continue
        run_dir = out / "runs" / variant
        pred = out / "predictions" / f"{variant}.npz"
        info = read_run(run_dir) or {}
        timings[variant] = {
            "train_seconds": info.get("train_seconds"),
            "predict_seconds": predict_seconds,
            "wall_seconds_this_call": time.perf_counter() - started,
        }
        result = _evaluate(pred, eval_manifest, out / "metrics" / f"{variant}.json")
        row_predictions.append(pred)
        rows.append(
            _row(
                ABLATION_ROW_NAMES[variant],
                variant,
                result,
                {"train_seconds": info.get("train_seconds"), "predict_seconds": predict_seconds},
            )
        )
    if not is_main:
        return out / "ablation.md"
    _write_table(
        rows, row_predictions, timings, train_manifest, eval_manifest, Path(request.store), out,
        scale=request.scale, config_path=config_path, stopped_early=stopped_early,
    )  # fmt: skip
    return out / "ablation.md"


def write_seed_summary(request: TrainAllRequest) -> Path:
    """``out/ablation.md`` and ``.json`` of a multi-seed ``train-all``: each row's Mean ADE and
    Acc@10 as the mean and sample standard deviation over the seeds' tables (``seed<k>/``)."""
    per_seed = {
        s: json.loads((sub.out / "ablation.json").read_text(encoding="utf-8"))["rows"]
        for s, sub in zip(request.seeds, request.seed_requests())
    }
    first = per_seed[request.seeds[0]]
    rows = []
    for i, row in enumerate(first):
        ade = [per_seed[s][i]["mean_ade_mm"] for s in request.seeds]
        acc = [per_seed[s][i]["acc10_percent"] for s in request.seeds]
        rows.append(
            {
                "method": row["method"],
                "key": row["key"],
                "mean_ade_mm": _mean_sd(ade),
                "acc10_percent": _mean_sd(acc),
                "per_seed_mean_ade_mm": ade,
                "per_seed_acc10_percent": acc,
            }
        )
    seeds = ", ".join(str(s) for s in request.seeds)
    lines = [
        f"Ablation (the paper's Table 1) over seeds {seeds}, scale {request.scale}: mean ± sample "
        f"sd over the seeds' tables (seed<k>/ablation.md). ADE in mm; Acc@10 in %. {results_stamp()}",
        "",
        "| Method | Mean ADE | ± sd | Acc@10 | ± sd | Per-seed Mean ADE |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        (ade_m, ade_sd), (acc_m, acc_sd) = r["mean_ade_mm"], r["acc10_percent"]
        per = " / ".join(f"{v:.3f}" for v in r["per_seed_mean_ade_mm"])
        lines.append(
            f"| {r['method']} | {ade_m:.3f} | {_f(ade_sd, 3)} | {acc_m:.2f} | {_f(acc_sd, 2)} | {per} |"
        )
    out = Path(request.out)
    write_text_atomic(out / "ablation.md", "\n".join(lines) + "\n")
    summary = {"seeds": list(request.seeds), "scale": request.scale, "machine": machine()}
    write_json(out / "ablation.json", {**summary, "rows": rows})
    return out / "ablation.md"


def _mean_sd(values: list[float]) -> tuple[float, float | None]:
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, None
    return mean, (sum((v - mean) ** 2 for v in values) / (n - 1)) ** 0.5


def _write_table(
    rows: list[dict[str, Any]],
    row_predictions: list[Path],
    timings: dict[str, Any],
    train_manifest: Path,
    eval_manifest: Path,
    store: Path,
    out: Path,
    *,
    scale: str,
    config_path: Path,
    stopped_early: bool,
) -> None:
    """The step-wise comparisons, the caption and the summary; then ablation.md/.csv/.json."""
    # Each row against the row above: ΔADE with its 95 % CI by bootstrap over clips (compare).
    steps = step_comparisons(row_predictions, [r["key"] for r in rows], eval_manifest)
    for r, step in zip(rows, steps):
        r["step"] = step
    caption = (
        f"Ablation (the paper's Table 1) on {eval_manifest.name}, scale {scale}, last epoch without "
        f"selection. ADE in mm; Acc@10 in %. Train: {train_manifest.name}. ΔADE: this row − the row above "
        f"(mm), 95 % CI by bootstrap over {steps[1]['groups'] if len(steps) > 1 else '-'} "
        f"{steps[1]['by'] if len(steps) > 1 else 'group'}s (show3d-kit compare)."
        + (" Runs stopped early (max_steps): not the protocol's 8 epochs." if stopped_early else "")
        + f" {results_stamp(info := machine())}"
    )
    summary = {
        "rows": rows,
        "timings": timings,
        "scale": scale,
        "train_config": str(config_path),
        "git_commit": git_commit(),
        "machine": info,
        "inputs": {
            "train": {"path": str(train_manifest), "sha256": file_sha256(train_manifest)},
            "eval": {"path": str(eval_manifest), "sha256": file_sha256(eval_manifest)},
            "store": str(store),
        },
    }
    _write_outputs(out, rows, caption, summary)


def _write_outputs(
    out: Path, rows: list[dict[str, Any]], caption: str, summary: dict[str, Any]
) -> None:
    write_text_atomic(out / "ablation.md", format_markdown(rows, caption))
    write_text_atomic(out / "ablation.csv", format_csv(rows))
    write_json(out / "ablation.json", summary, default=str)
