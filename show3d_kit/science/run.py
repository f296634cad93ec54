"""``show3d-kit science``: every row of the science table, trained with several seeds, scored,
seed-averaged and compared step by step.

Layout of ``OUT``::

    runs/<key>/seed<k>/             each training run (checkpoint.pt, run.json, log.jsonl)
    predictions/<key>_seed<k>.npz   eval predictions of each run
    predictions/<key>_mean.npz      the mean over seeds of each row's predicted fields
    metrics/<key>_seed<k>.json      evaluate() of each run
    steps/<key>.json                compare(row above, this row) on the seed-averaged predictions
    ablation.md, ablation.csv, ablation.json
    diagnostics.md, diagnostics.json   the JSSR stage on the eval split (config ``diagnose``)

A complete run is not trained again and a prediction newer than its checkpoint
is not made again, so an interrupted run resumes.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from show3d_kit.atomic import write_json
from show3d_kit.constants import HANDS
from show3d_kit.errors import KitError
from show3d_kit.resources import resolve_config_path
from show3d_kit.science.config import ScienceConfig, ScienceRow, load_science_config


def _repo_path(path: str) -> Path:
    return resolve_config_path(path)


def _check_budgets(config: ScienceConfig) -> None:
    """Every row trains whole epochs: a run cut by ``max_steps`` is unfinished, and the
    table predicts only with finished runs (as `predict` does without --allow-incomplete)."""
    from show3d_kit.training.config import load_train_config

    for row in config.rows:
        if load_train_config(_repo_path(row.train_config), dict(row.train_overrides)).max_steps:
            raise KitError(
                f"row {row.key!r}: its train config sets max_steps; the science table trains "
                "whole epochs (set epochs, or subsample the train side)",
                path=_repo_path(row.train_config),
            )


def _run_row_seed(
    row: ScienceRow,
    seed: int,
    train_manifest: Path,
    eval_manifest: Path,
    store: Path,
    features: Path | None,
    out: Path,
    workers: int,
) -> tuple[Path, float | None]:
    """Train (unless complete) and predict one row with one seed; ``(prediction, train seconds)``."""
    from show3d_kit.inference.predict import predict
    from show3d_kit.training.checkpoint import CHECKPOINT_NAME
    from show3d_kit.training.loop import read_run, run_complete, train
    from show3d_kit.training.requests import PredictRequest, TrainRequest

    run_dir = out / "runs" / row.key / f"seed{seed}"
    model_overrides: dict[str, Any] = dict(row.model_overrides)
    if row.frozen:
        if features is None:
            raise KitError(f"row {row.key!r} is frozen: pass the feature store (--features)")
        model_overrides |= {"encoder": "frozen", "feature_store": str(features)}
    init = None
    if row.init_from:
        init = out / "runs" / row.init_from / f"seed{seed}" / CHECKPOINT_NAME
        if not run_complete(init.parent):
            raise KitError(f"row {row.key!r} starts from an unfinished run", path=init.parent)
    if not run_complete(run_dir):  # complete runs are not trained again
        train(
            TrainRequest(
                variant=row.variant,
                config_path=_repo_path(row.train_config),
                train_manifest=train_manifest,
                store=store,
                out=run_dir,
                model_config_path=_repo_path(row.model_config),
                init_checkpoint=init,
                resume=True,
                workers=workers,
                overrides={**row.train_overrides, "seed": int(seed)},
                model_overrides=model_overrides,
            )
        )
    checkpoint = run_dir / CHECKPOINT_NAME
    pred = out / "predictions" / f"{row.key}_seed{seed}.npz"
    if int(os.environ.get("RANK", "0")) != 0:  # a job's torchrun: rank 0 alone predicts
        return pred, None
    if not (pred.is_file() and pred.stat().st_mtime >= checkpoint.stat().st_mtime):
        predict(PredictRequest(checkpoint, eval_manifest, store, pred, workers=workers))
    return pred, (read_run(run_dir) or {}).get("train_seconds")


@dataclass(frozen=True)
class ScienceRequest:
    """What ``science`` asks for: its config and its inputs (picklable: a launcher's job)."""

    config_path: Path
    train_manifest: Path
    eval_manifest: Path
    store: Path
    out: Path
    features: Path | None = None
    workers: int = 0


def row_seeds(config_path: str | Path) -> list[tuple[str, int]]:
    """Every ``(row key, seed)`` run of the table: the independent runs a launcher fans out.
    A config whose rows cannot make the table is refused here, before anything runs."""
    config = load_science_config(config_path)
    _check_budgets(config)
    return [(row.key, int(seed)) for row in config.rows for seed in config.seeds]


def train_row_seed(request: ScienceRequest, key: str, seed: int) -> Path:
    """One row and seed on its own (a launcher's job): trained unless complete, predicted
    unless current; returns its prediction. The table is ``run_science``'s."""
    config = load_science_config(request.config_path)
    row = next((r for r in config.rows if r.key == key), None)
    if row is None:
        raise KitError(f"no row {key!r} in the science config", path=request.config_path)
    r = request
    features = None if r.features is None else Path(r.features)
    paths = map(Path, (r.train_manifest, r.eval_manifest, r.store))
    return _run_row_seed(row, seed, *paths, features, Path(r.out), r.workers)[0]


def seed_average(paths: list[Path], out: Path, metadata: dict[str, Any]) -> Path:
    """The mean over ``paths`` (same frames, both hands predicted) of the predicted fields."""
    from show3d_kit.submission.predfile import read_predictions, write_predictions

    preds = [read_predictions(p) for p in paths]
    ids = preds[0].sample_ids
    for p, path in zip(preds[1:], paths[1:]):
        if not np.array_equal(p.sample_ids, ids):
            raise KitError("seed predictions hold different frames", path=path)
    fields, masks = {}, {}
    for hand in HANDS:
        masks[hand] = np.logical_and.reduce([p.predicted(hand) for p in preds])
        stack = np.stack([p.field(hand) for p in preds])
        fields[hand] = np.where(masks[hand][:, None, None], stack.mean(axis=0), np.nan)
    write_predictions(
        out, ids, fields, masks, {"made_by": "show3d-kit science (seed mean)", **metadata}
    )
    return out


def _row_summary(row: ScienceRow, metrics: list[dict[str, Any]], secs: list[Any]) -> dict[str, Any]:
    ade = np.array([m["paper"]["mean_ade_mm"] for m in metrics], dtype=np.float64)
    acc = np.array([m["paper"]["acc@10_percent"] for m in metrics], dtype=np.float64)
    left = np.array([m["paper"]["left_ade_mm"] for m in metrics], dtype=np.float64)
    right = np.array([m["paper"]["right_ade_mm"] for m in metrics], dtype=np.float64)
    ddof = 1 if len(metrics) > 1 else 0
    return {
        "key": row.key,
        "method": row.name,
        "variant": row.variant,
        "frozen": row.frozen,
        "seeds": len(metrics),
        "mean_ade_mm": float(ade.mean()),
        "mean_ade_mm_std": float(ade.std(ddof=ddof)),
        "acc10_percent": float(acc.mean()),
        "acc10_percent_std": float(acc.std(ddof=ddof)),
        "left_ade_mm": float(left.mean()),
        "right_ade_mm": float(right.mean()),
        "per_seed_mean_ade_mm": ade.tolist(),
        "per_seed_acc10_percent": acc.tolist(),
        "train_seconds": [s for s in secs],
    }


def _diagnose_row(
    row: ScienceRow, config: ScienceConfig, eval_manifest: Path, store: Path, out: Path
) -> dict[str, Any]:
    """The JSSR diagnostics of one row (``diagnostics/<table>_<key>.json``, config
    ``diagnose_rows``): its ``diagnose_seeds`` (empty: its first seed); the table's summary."""
    from show3d_kit.science.diagnostics import diagnose_checkpoint, mean_of
    from show3d_kit.science.table import diagnostic_summary

    seeds = list(config.diagnose_seeds or (row.seeds or config.seeds)[:1])
    path = out / "diagnostics" / f"{config.table}_{row.key}.json"
    checkpoints = [out / "runs" / row.key / f"seed{s}" / "checkpoint.pt" for s in seeds]
    doc = json.loads(path.read_text()) if path.is_file() else None
    fresh = (
        doc is not None
        and all(path.stat().st_mtime >= c.stat().st_mtime for c in checkpoints)
        and doc.get("eval") == str(eval_manifest)
    )
    if not fresh:
        results = [diagnose_checkpoint(c, eval_manifest, store) for c in checkpoints]
        doc = {"seeds": results, "mean": mean_of(results), "eval": str(eval_manifest)}
        write_json(path, doc)
    assert doc is not None
    return {"seeds": seeds, **diagnostic_summary(doc)}


def write_resolvability(
    features: Path, eval_manifest: Path, out: Path, config: ScienceConfig
) -> dict[str, Any]:
    """``out/resolvability.json``: the candidate spreads at the feature store's input size and
    stride, and, for contrast, at the smoke regime's 128x160 px with 16-px patches."""
    from show3d_kit.features.store import read_meta
    from show3d_kit.models.model_config import load_model_config
    from show3d_kit.science.resolvability import resolvability

    enc = read_meta(features)["encoder"]
    diag = next((r for r in config.rows if r.key == config.diagnose), config.rows[-1])
    r = load_model_config(_repo_path(diag.model_config)).epipolar_log_depth_half_range
    doc = {
        "science": resolvability(
            eval_manifest, tuple(enc["input_size_px"]), int(enc["feature_stride_px"]), r
        ),
        "smoke_regime": resolvability(eval_manifest, (128, 160), 16, r),
    }
    write_json(out / "resolvability.json", doc)
    return doc


def _write_steps(
    rows: list[dict[str, Any]],
    means: list[Path],
    eval_manifest: Path,
    out: Path,
    config: ScienceConfig,
) -> None:
    """Compare the last row's seed mean with the row above's, or with its ``compare_with``
    rows (``steps/<key>.json`` and ``row["step"]``: the first; ``steps/<key>_vs_<other>.json``
    and ``row["comparisons"]``: all)."""
    from show3d_kit.evaluation.steps import row_comparisons

    keys = [r["key"] for r in rows]
    key, row_doc = keys[-1], rows[-1]
    others = next(r for r in config.rows if r.key == key).compare_with or tuple(keys[-2:-1])
    results = row_comparisons(
        dict(zip(keys, means)),
        [(other, key) for other in others],
        eval_manifest,
        n_boot=config.n_boot,
        seed=config.bootstrap_seed,
    )
    row_doc["comparisons"] = results
    for other, result in zip(others, results):
        path = out / "steps" / f"{key}_vs_{other}.json"
        write_json(path, result)
    if results:
        write_json(out / "steps" / f"{key}.json", results[0])
        row_doc["step"] = results[0]


def _reference_scores(train_manifest: Path, eval_manifest: Path, out: Path) -> dict[str, Any]:
    """Mean ADE and Acc@10 of the trivial predictors on the eval split (train-all's reference
    rows): a row that does not beat the training mean has learned nothing from the images."""
    from show3d_kit.evaluation.baselines import BASELINE_ROW_NAMES, write_reference_baselines
    from show3d_kit.evaluation.evaluate import evaluate

    scores: dict[str, Any] = {}
    refs = write_reference_baselines(eval_manifest, train_manifest, out / "predictions")
    for kind, pred in refs.items():
        paper = evaluate(pred, eval_manifest, by=())["paper"]
        scores[kind] = {
            "method": BASELINE_ROW_NAMES[kind],
            "mean_ade_mm": float(paper["mean_ade_mm"]),
            "acc10_percent": float(paper["acc@10_percent"]),
        }
    return scores


def run_science(
    config_path: str | Path,
    train_manifest: str | Path,
    eval_manifest: str | Path,
    store: str | Path,
    out: str | Path,
    *,
    features: str | Path | None = None,
    workers: int = 0,
) -> Path:
    """Train, predict, score and compare every row (module docstring); returns ``OUT/ablation.md``."""
    from show3d_kit.evaluation.evaluate import evaluate
    from show3d_kit.provenance import file_sha256, git_commit
    from show3d_kit.science.table import write_tables

    config: ScienceConfig = load_science_config(config_path)
    _check_budgets(config)
    train_manifest, eval_manifest, store, out = map(
        Path, (train_manifest, eval_manifest, store, out)
    )
    features = Path(features) if features is not None else None
    started = time.perf_counter()
    rows: list[dict[str, Any]] = []
    means: list[Path] = []
    for row in config.rows:
        preds, metrics, secs = [], [], []
        for seed in row.seeds or config.seeds:
            pred, sec = _run_row_seed(
                row, seed, train_manifest, eval_manifest, store, features, out, workers
            )
            result = evaluate(pred, eval_manifest, by=())
            write_json(out / "metrics" / f"{row.key}_seed{seed}.json", result, default=str)
            preds.append(pred)
            metrics.append(result)
            secs.append(sec)
        means.append(
            seed_average(preds, out / "predictions" / f"{row.key}_mean.npz", {"row": row.key})
        )
        summary = _row_summary(row, metrics, secs)
        summary["seed_mean_ade_mm"] = evaluate(means[-1], eval_manifest, by=())["paper"][
            "mean_ade_mm"
        ]
        if config.diagnose_rows and row.variant == "full_jssr":
            summary["diagnostics"] = _diagnose_row(row, config, eval_manifest, store, out)
        rows.append(summary)
        _write_steps(rows, means, eval_manifest, out, config)
        partial = {"partial": f"{len(rows)} of {len(config.rows)} rows"}
        partial["seconds"] = time.perf_counter() - started
        partial["inputs"] = {"eval": {"path": str(eval_manifest)}}
        write_tables(rows, out, config, partial)
    if config.diagnose:
        from show3d_kit.science.diagnostics import write_diagnostics

        row = next(r for r in config.rows if r.key == config.diagnose)
        seeds = config.diagnose_seeds or row.seeds or config.seeds
        checkpoints = [out / "runs" / row.key / f"seed{s}" / "checkpoint.pt" for s in seeds]
        write_diagnostics(checkpoints, eval_manifest, store, out, title=row.name)
    resolvable = None
    if features is not None:
        resolvable = write_resolvability(features, eval_manifest, out, config)
    provenance = {
        "references": _reference_scores(train_manifest, eval_manifest, out),
        "resolvability": resolvable,
        "config": str(config_path),
        "git_commit": git_commit(),
        "seconds": time.perf_counter() - started,
        "inputs": {
            "train": {"path": str(train_manifest), "sha256": file_sha256(train_manifest)},
            "eval": {"path": str(eval_manifest), "sha256": file_sha256(eval_manifest)},
            "store": str(store),
            "features": None if features is None else str(features),
        },
    }
    return write_tables(rows, out, config, provenance)
