"""The science table: ``ablation.md``, ``ablation.csv`` and ``ablation.json``.

Each row: mean ADE and Acc@10 as mean ± std over seeds (the paper's columns,
:func:`show3d_kit.evaluation.metrics.paper_columns`), the ADE of the
seed-averaged prediction, and the step from the row above: ΔADE of the
seed-averaged predictions with its 95 % bootstrap interval and the share of
resamples in which this row is better (``show3d-kit compare``).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from show3d_kit.atomic import write_text_atomic
from show3d_kit.evaluation.steps import STEP_CSV_COLUMNS, step_cells, step_csv

#: Columns of ``ablation.csv``.
CSV_COLUMNS: tuple[str, ...] = (
    "method",
    "key",
    "variant",
    "seeds",
    "mean_ade_mm",
    "mean_ade_mm_std",
    "acc10_percent",
    "acc10_percent_std",
    "seed_mean_ade_mm",
    *STEP_CSV_COLUMNS,
)


def format_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    n = len(CSV_COLUMNS) - len(STEP_CSV_COLUMNS)
    for r in rows:
        writer.writerow([r[k] for k in CSV_COLUMNS[:n]] + step_csv(r.get("step")))
    return buf.getvalue()


def format_markdown(rows: list[dict[str, Any]], caption: str) -> str:
    lines = [
        caption,
        "",
        "| Method | Mean ADE (mm) | Acc@10 (%) | Seed-mean ADE | ΔADE vs row above | 95 % CI | P(better) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        d, ci, p = step_cells(r.get("step"))
        lines.append(
            f"| {r['method']} | {r['mean_ade_mm']:.2f} ± {r['mean_ade_mm_std']:.2f} "
            f"| {r['acc10_percent']:.2f} ± {r['acc10_percent_std']:.2f} | {r['seed_mean_ade_mm']:.2f} "
            f"| {d} | {ci} | {p} |"
        )
    return "\n".join(lines) + "\n"


def write_tables(
    rows: list[dict[str, Any]], out: Path, config: Any, provenance: dict[str, Any]
) -> Path:
    """Write the three files into ``out``; returns ``out/ablation.md``."""
    first = next((r["step"] for r in rows if r.get("step")), None)
    partial = f" PARTIAL: {provenance['partial']} so far." if provenance.get("partial") else ""
    seeds = ", ".join(str(s) for s in config.seeds)
    caption = (
        f"Science ablation on {Path(provenance['inputs']['eval']['path']).name}: mean ± std over seeds "
        f"{seeds} (last epoch, no selection); ADE in mm, Acc@10 in %. Each step: ΔADE = ADE(row) − "
        f"ADE(row above) of the seed-averaged predictions, 95 % CI by bootstrap over "
        f"{first['groups'] if first else '-'} {first['by'] if first else ''}s ({config.n_boot} draws); "
        f"P(better): share of draws in which the row beats the row above.{partial}"
    )
    text = format_markdown(rows, caption)
    if provenance.get("references"):
        refs = "; ".join(
            f"{r['method']} {r['mean_ade_mm']:.2f} mm (Acc@10 {r['acc10_percent']:.2f} %)"
            for r in provenance["references"].values()
        )
        text += f"\nTrivial predictors on the same eval split: {refs}.\n"
    if provenance.get("resolvability"):
        from show3d_kit.science.geometry import format_lines

        for key in ("science", "smoke_regime"):
            text += "\n" + "\n".join(format_lines(provenance["resolvability"][key])) + "\n"
    text += f"\nRun time of the table (train, predict, score, compare): {provenance['seconds']:.0f} s.\n"
    write_text_atomic(out / "ablation.md", text)
    write_text_atomic(out / "ablation.csv", format_csv(rows))
    doc = {"rows": rows, "seeds": list(config.seeds), "n_boot": config.n_boot, **provenance}
    write_text_atomic(out / "ablation.json", json.dumps(doc, indent=2, default=str) + "\n")
    return out / "ablation.md"
