"""``make_report``: one folder with the ablation table, error plots and overlay images.

Reads what ``show3d-kit train-all`` wrote (``RESULTS_DIR/ablation.csv``, ``ablation.md``
and the variants' prediction files, :mod:`show3d_kit.report.inputs`), the
evaluation manifest (labels, landmarks, calibration) and the frame store, and
writes, atomically, ``REPORT_DIR``::

    index.html                 the page: tables, plots, overlays, captions
    ablation.csv, ablation.md  copies of train-all's table (tab:block-ablation)
    recomputed.csv             the same columns recomputed from the predictions on EVAL
    error_cdf.png / .json      per-joint error CDF per variant (+ the numbers drawn)
    ade_per_joint.png / .json  ADE per joint (JOINT_NAMES order) per variant
    ade_per_object.png / .json ADE per object per variant
    overlays/*.png             true (green) vs predicted (magenta) fields in both views
    overlays.json              which sample and variant each overlay shows
    curves.html, curves/*.png  training curves of every run of RESULTS_DIR, from its log.jsonl
    report.json                provenance, inputs, skipped files, the recomputed metrics
"""

from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from show3d_kit import strict_json
from show3d_kit.atomic import atomic_dir
from show3d_kit.constants import ACC_THRESHOLDS_MM, HANDS, VIEWS
from show3d_kit.data.frame_store import FrameStore
from show3d_kit.data.schema import CAMS
from show3d_kit.errors import KitError
from show3d_kit.progress import progress_bar
from show3d_kit.provenance import provenance
from show3d_kit.report.curves import write_curves
from show3d_kit.report.defaults import DEFAULT_FRAMES, DEFAULT_SEED
from show3d_kit.report.error_breakdown import (
    VariantErrors,
    ade_per_joint,
    ade_per_object,
    error_cdf,
    headline,
    variant_errors,
)
from show3d_kit.report.inputs import (
    ABLATION_CSV,
    ABLATION_MD,
    EvalSet,
    PredictionSet,
    gather_predictions,
    read_ablation_table,
    read_eval,
)
from show3d_kit.report.overlays import camera_of, draw_overlay
from show3d_kit.report.page import LEADERBOARD_PAGE, write_page
from show3d_kit.report.plots import (
    label_of,
    plot_ade_per_joint,
    plot_ade_per_object,
    plot_error_cdf,
)

CDF_POINTS = 301


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")


def _check_out_dir(out_dir: Path, protected: dict[str, Path]) -> None:
    """Refuse a report folder that is, or holds, one of the inputs (it is replaced whole)."""
    out = out_dir.resolve()
    for what, p in protected.items():
        q = p.resolve()
        if out == q or out in q.parents:
            raise KitError(
                f"the report folder would replace the {what} ({p}); choose another --out",
                path=out_dir,
            )


def choose_frames(ev: EvalSet, store: FrameStore, n: int, seed: int = DEFAULT_SEED) -> list[int]:
    """Up to ``n`` eval rows with both hands' targets and landmarks, stored frames, chosen by ``seed``.

    Rows are drawn in a seeded random order, one per recording first, so the
    overlays show as many recordings as possible; the same inputs and seed give
    the same frames.
    """
    df = ev.df
    ok = np.ones(len(df), dtype=bool)
    for hand in HANDS:
        ok &= ev.has_target[hand] & ev.has_landmarks[hand]
    subj = df["subject_id"].to_numpy().astype(str)
    scene = df["scene_id"].to_numpy().astype(str)
    frame = df["frame_index"].to_numpy().astype(int)
    cands = [i for i in np.flatnonzero(ok) if store.has(subj[i], scene[i], int(frame[i]))]
    cands.sort(key=lambda i: ev.sample_ids[i])
    order = [cands[k] for k in np.random.default_rng(seed).permutation(len(cands))]
    chosen: list[int] = []
    seen: set[tuple[str, str]] = set()
    for i in order:
        if len(chosen) < n and (subj[i], scene[i]) not in seen:
            chosen.append(int(i))
            seen.add((subj[i], scene[i]))
    for i in order:
        if len(chosen) < n and int(i) not in chosen:
            chosen.append(int(i))
    return chosen


def _frame_ade(ev: EvalSet, ps: PredictionSet, row: int, hand: str) -> float | None:
    if not (ev.has_target[hand][row] and ps.predicted[hand][row]):
        return None
    diff = ps.fields_mm[hand][row] - ev.gt_mm[hand][row]
    return float(np.linalg.norm(diff, axis=-1).mean())


def render_overlays(
    ev: EvalSet, store: FrameStore, sets: list[PredictionSet], rows: list[int], out_dir: Path
) -> list[dict]:
    """One PNG per (frame, variant) under ``out_dir/overlays``; returns what each shows."""
    folder = out_dir / "overlays"
    folder.mkdir(parents=True, exist_ok=True)
    entries: list[dict] = []
    jobs = [(k, row, ps) for k, row in enumerate(rows) for ps in sets]
    for k, row, ps in progress_bar(jobs, desc="overlays", unit="image", disable=not jobs):
        r = ev.df.iloc[row]
        sid = str(r["sample_id"])
        images = [
            store.get(str(r["subject_id"]), str(r["scene_id"]), view, int(r["frame_index"]))
            for view in VIEWS
        ]
        cams = [camera_of(r, cam) for cam in CAMS]
        ade = {hand: _frame_ade(ev, ps, row, hand) for hand in HANDS}
        ade_text = ", ".join(
            f"{h} {a:.1f} mm" if a is not None else f"{h} not predicted" for h, a in ade.items()
        )
        overlay = draw_overlay(
            images,
            cams,
            joints_mm={h: ev.landmarks_mm[h][row] for h in HANDS},
            gt_mm={h: ev.gt_mm[h][row] for h in HANDS},
            pred_mm={h: (ps.fields_mm[h][row] if ps.predicted[h][row] else None) for h in HANDS},
            view_names=[f"{v} ({c})" for v, c in zip(VIEWS, CAMS)],
            header=[
                f"{sid}   {label_of(ps.name)}",
                f"frame ADE: {ade_text}",
                "green: true joints and endpoints (joint + field)   magenta: predicted endpoints",
            ],
        )
        name = f"overlays/{k:02d}_{_safe(sid)}_{_safe(ps.name)}.png"
        if not cv2.imwrite(str(out_dir / name), overlay.image_bgr):
            raise KitError("could not write the overlay image", path=out_dir / name)
        entries.append(
            {
                "file": name,
                "sample_id": sid,
                "variant": ps.name,
                "frame_ade_mm": ade,
                "scale": overlay.scale,
            }
        )
    return entries


def _recomputed_table(
    errors: list[VariantErrors], sets: list[PredictionSet]
) -> tuple[pd.DataFrame, dict]:
    rows, metrics = [], {}
    for ve, ps in zip(errors, sets):
        h = headline(ve)
        metrics[ve.name] = h
        rows.append(
            {
                "Method": label_of(ve.name),
                "Left": h["left_ade_mm"],
                "Right": h["right_ade_mm"],
                "Mean ADE (mm)": h["mean_ade_mm"],
                "Acc@10 (%)": h["acc@10_percent"],
                "Recall left": h["left_recall"],
                "Recall right": h["right_recall"],
                "File": str(ps.path),
            }
        )
    return pd.DataFrame(rows), metrics


def _cross_check(ablation: pd.DataFrame, recomputed: pd.DataFrame) -> list[str]:
    """Notes where train-all's Mean ADE and the recomputed one disagree (same method name)."""
    notes = []
    table = {str(m).strip(): v for m, v in zip(ablation["Method"], ablation["Mean ADE (mm)"])}
    for m, v in zip(recomputed["Method"], recomputed["Mean ADE (mm)"]):
        a = table.get(str(m).strip())
        try:
            a = float(a)
        except (TypeError, ValueError):
            continue
        if v is not None and v == v and math.isfinite(a) and abs(a - v) > 0.01:
            notes.append(
                f"{m}: ablation.csv says Mean ADE {a:.3f} mm, its predictions on EVAL give {v:.3f} mm"
            )
    return notes


def _cdf_grid(errors: list[VariantErrors]) -> np.ndarray:
    pooled = [ve.pooled().reshape(-1) for ve in errors if ve.pooled().size]
    top = max(ACC_THRESHOLDS_MM) * 1.2
    if pooled:
        top = max(top, float(np.quantile(np.concatenate(pooled), 0.99)))
    return np.linspace(0.0, 10.0 * math.ceil(top / 10.0), CDF_POINTS)


def _write_plots(folder: Path, ev: EvalSet, errors: list[VariantErrors]) -> None:
    """The error CDF, ADE per joint and ADE per object (PNG + JSON of the numbers)."""
    grid = _cdf_grid(errors)
    plot_error_cdf({ve.name: error_cdf(ve, grid) for ve in errors}, folder / "error_cdf.png")
    plot_ade_per_joint({ve.name: ade_per_joint(ve) for ve in errors}, folder / "ade_per_joint.png")
    plot_ade_per_object(
        {ve.name: ade_per_object(ev, ve) for ve in errors}, folder / "ade_per_object.png"
    )


def make_report(
    results_dir: str | Path,
    eval_manifest: str | Path,
    store: str | Path,
    out_dir: str | Path,
    predictions: dict[str, Path] | None = None,
    *,
    frames: int = DEFAULT_FRAMES,
    seed: int = DEFAULT_SEED,
    leaderboard_html: str | None = None,
) -> Path:
    """Write the report folder (module docstring) atomically; returns ``out_dir/index.html``.
    ``leaderboard_html``: the leaderboard's page on the evaluation manifest (``report
    --leaderboard`` makes it), written as ``leaderboard.html`` and linked from the page."""
    results_dir, out_dir = Path(results_dir), Path(out_dir)
    if not results_dir.is_dir():
        raise KitError(
            "results folder not found; run `show3d-kit train-all` first", path=results_dir
        )
    if frames < 0:
        raise KitError(f"--frames must be >= 0, got {frames}")
    predictions = {n: Path(p) for n, p in (predictions or {}).items()}
    _check_out_dir(
        out_dir,
        {
            "results folder": results_dir,
            "evaluation manifest": Path(eval_manifest),
            "frame store": Path(store),
            **{f"prediction {n}": p for n, p in predictions.items()},
        },
    )
    ablation = read_ablation_table(results_dir)
    ev = read_eval(eval_manifest)
    fs = FrameStore(store)
    sets, skipped = gather_predictions(results_dir, ev, predictions)
    errors = [variant_errors(ev, ps) for ps in sets]
    recomputed, metrics = _recomputed_table(errors, sets)
    notes = [f"skipped {s.path}: {s.reason}" for s in skipped] + _cross_check(ablation, recomputed)
    rows = choose_frames(ev, fs, frames, seed)
    if frames and not rows:
        notes.append(
            "no evaluation frame with both hands' targets is in the frame store: no overlays"
        )

    with atomic_dir(out_dir, command="report") as tmp:  # its mode: 0777 less the umask
        shutil.copyfile(results_dir / ABLATION_CSV, tmp / ABLATION_CSV)
        if (results_dir / ABLATION_MD).is_file():
            shutil.copyfile(results_dir / ABLATION_MD, tmp / ABLATION_MD)
        recomputed.to_csv(tmp / "recomputed.csv", index=False)
        _write_plots(tmp, ev, errors)
        curves = write_curves(tmp, results_dir)
        overlays = render_overlays(ev, fs, sets, rows, tmp)
        if leaderboard_html is not None:
            (tmp / LEADERBOARD_PAGE).write_text(leaderboard_html, encoding="utf-8")
        (tmp / "overlays.json").write_text(
            strict_json.dumps(overlays, indent=1) + "\n", encoding="utf-8"
        )
        config = {"frames": frames, "seed": seed, "store": str(store), "results": str(results_dir)}
        inputs = {"eval": Path(eval_manifest), **{f"pred:{ps.name}": ps.path for ps in sets}}
        doc = {
            "provenance": provenance(config, inputs),
            "variants": [ps.name for ps in sets],
            "metrics": metrics,
            "overlay_rows": [ev.sample_ids[r] for r in rows],
            "skipped": [{"path": str(s.path), "reason": s.reason} for s in skipped],
            "notes": notes,
            "curves": curves,
        }
        (tmp / "report.json").write_text(
            strict_json.dumps(doc, indent=1, default=str) + "\n", encoding="utf-8"
        )
        write_page(
            tmp,
            ev=ev,
            sets=sets,
            ablation=ablation,
            recomputed=recomputed,
            overlays=overlays,
            notes=notes,
            inputs={"results": results_dir, "eval": eval_manifest, "store": store},
            n_frames=len(rows),
            seed=seed,
        )
    return out_dir / "index.html"
