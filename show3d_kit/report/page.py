"""The report's index page: what goes on it, in order (tables, figures, notes, links).

:func:`write_page` composes the page of :mod:`show3d_kit.report.report`'s results;
:mod:`show3d_kit.report.index` renders it to HTML.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from show3d_kit.constants import HANDS
from show3d_kit.machine import machine_line, results_stamp
from show3d_kit.report.ablation_table import CAPTION as ABLATION_CAPTION
from show3d_kit.report.ablation_table import display_table
from show3d_kit.report.curves import CURVES_DIR, CURVES_PAGE
from show3d_kit.report.index import Figure, Section, render_index
from show3d_kit.report.inputs import ABLATION_CSV, ABLATION_MD, EvalSet, PredictionSet
from show3d_kit.report.plots import label_of

#: The leaderboard page (``report --leaderboard DB``), linked when it is there.
LEADERBOARD_PAGE = "leaderboard.html"


def _table_machine(results: Path) -> str:
    """The machine train-all recorded in ``ablation.json`` (older tables recorded none)."""
    try:
        recorded = json.loads((results / "ablation.json").read_text(encoding="utf-8"))["machine"]
        return machine_line(recorded)
    except (OSError, ValueError, KeyError, TypeError):
        return "not recorded (ablation.json from a kit before machines were recorded)"


def write_page(
    folder: Path,
    *,
    ev: EvalSet,
    sets: list[PredictionSet],
    ablation: pd.DataFrame,
    recomputed: pd.DataFrame,
    overlays: list[dict],
    notes: list[str],
    inputs: dict[str, str | Path],
    n_frames: int,
    seed: int,
) -> None:
    """``folder/index.html``: ``inputs`` names the results folder, eval manifest and store."""
    n_targets = {h: int(ev.has_target[h].sum()) for h in HANDS}
    curves = sorted(p.stem for p in (folder / CURVES_DIR).glob("*.png"))  # report/curves.py
    html = render_index(
        folder,
        title="show3d-kit report",
        inputs={
            "results": str(inputs["results"]),
            "evaluation manifest": f"{inputs['eval']} ({len(ev)} frames; targets: "
            + ", ".join(f"{h} {n}" for h, n in n_targets.items())
            + ")",
            "frame store": str(inputs["store"]),
            "prediction sets": ", ".join(f"{ps.name} = {ps.path}" for ps in sets),
            "ablation table's machine": _table_machine(Path(inputs["results"])),
            "this page": results_stamp(),
        },
        tables=[
            (
                "Ablation (train-all)",
                ABLATION_CAPTION,
                display_table(ablation),
            ),
            (
                "Recomputed on the evaluation manifest",
                "The same columns computed here from each prediction file against the manifest's labels "
                '(official metrics, docs/format.md "The metrics"); recall = predicted targets / targets.',
                recomputed,
            ),
        ],
        sections=[
            Section(
                "Error distributions",
                "Both hands' predicted targets pooled; every joint counts once.",
                (
                    Figure(
                        "error_cdf.png",
                        "Cumulative distribution of the per-joint L2 error, one curve per "
                        "variant. Dashed lines: the Acc thresholds (10, 50, 100 mm); where a curve crosses "
                        "10 mm is its Acc@10.",
                        "error_cdf.json",
                    ),
                    Figure(
                        "ade_per_joint.png",
                        "Mean per-joint error (ADE) of each of the 21 joints, in the "
                        "official joint order (fingertips first, then wrist, finger joints, palm centre).",
                        "ade_per_joint.json",
                    ),
                    Figure(
                        "ade_per_object.png",
                        "ADE of each object of the evaluation manifest (all joints of "
                        "both hands of the frames of that object).",
                        "ade_per_object.json",
                    ),
                ),
            ),
            Section(
                "Overlays",
                f"{n_frames} evaluation frames with both hands' targets (seed {seed}), "
                "each variant's prediction on the same frames. Both views side by side, upscaled. "
                "Green dots: the true joints; green lines and small dots: the true endpoints "
                "(joint + field, i.e. the nearest object point); magenta: the predicted endpoints.",
                tuple(
                    Figure(
                        e["file"],
                        f"{e['sample_id']}, {label_of(e['variant'])}: frame ADE "
                        + ", ".join(
                            f"{h} {a:.1f} mm" if a is not None else f"{h} not predicted"
                            for h, a in e["frame_ade_mm"].items()
                        ),
                    )
                    for e in overlays
                ),
            ),
        ],
        notes=notes,
        links=[
            (LEADERBOARD_PAGE, "the local leaderboard on the evaluation manifest"),
            (CURVES_PAGE, f"training curves of {len(curves)} runs: " + ", ".join(curves)),
            (ABLATION_MD, "train-all's table (Markdown)"),
            (ABLATION_CSV, "train-all's table (CSV)"),
            ("recomputed.csv", "the recomputed table"),
            ("overlays.json", "what each overlay shows"),
            ("report.json", "provenance, inputs and metrics"),
        ],
    )
    (folder / "index.html").write_text(html, encoding="utf-8")
