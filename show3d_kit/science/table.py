"""The science table: ``<table>.md``, ``.csv`` and ``.json`` (config ``table``, ``ablation`` by default).

Each row: mean ADE and Acc@10 as mean ± std over seeds (the paper's columns,
:func:`show3d_kit.evaluation.metrics.paper_columns`), the ADE of the
seed-averaged prediction, and the step from the row above (or from the row the
config's ``compare_with`` names first): ΔADE of the seed-averaged predictions with
its 95 % BCa bootstrap interval and the two-sided sign-flip p-value over clips
(``show3d-kit compare``); a row's further ``compare_with`` comparisons are listed
below the table.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from show3d_kit.atomic import write_json, write_text_atomic
from show3d_kit.evaluation.steps import STEP_CSV_COLUMNS, step_cells, step_csv
from show3d_kit.machine import machine, results_stamp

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
        "| Method | Seeds | Mean ADE (mm) | Acc@10 (%) | Seed-mean ADE | Step from | ΔADE | 95 % CI | p |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    names = {r["key"]: r["method"] for r in rows}
    for r in rows:
        step = r.get("step")
        d, ci, p = step_cells(step)
        above = step and _is_row_above(rows, r, step)
        frm = "" if not step else ("row above" if above else names.get(step["a"], step["a"]))
        lines.append(
            f"| {r['method']} | {r['seeds']} | {r['mean_ade_mm']:.2f} ± {r['mean_ade_mm_std']:.2f} "
            f"| {r['acc10_percent']:.2f} ± {r['acc10_percent_std']:.2f} | {r['seed_mean_ade_mm']:.2f} "
            f"| {frm} | {d} | {ci} | {p} |"
        )
    extra = [(r, c) for r in rows for c in r.get("comparisons", [])[1:]]
    if extra:
        lines += ["", "Further comparisons (seed means; ΔADE = ADE(row) − ADE(other)):", ""]
        for r, c in extra:
            d, ci, p = step_cells(c)
            lines.append(
                f"- {r['method']} vs {names.get(c['a'], c['a'])}: ΔADE {d} mm, 95 % CI {ci}, p = {p}"
            )
    return "\n".join(lines) + "\n"


#: The per-row JSSR diagnostics of the table (config ``diagnose_rows``): (heading, key).
DIAGNOSTIC_COLUMNS: tuple[tuple[str, str], ...] = (
    ("H(P)/H(uniform)", "surface_entropy_normalised"),
    ("H(π)/H(uniform)", "target_entropy_normalised"),
    ("f̂par", "par"),
    ("f̂surf", "surf"),
    ("P = π", "target_surf"),
    ("oracle", "oracle_surf"),
    ("mean γ", "gamma_mean"),
    ("f̂final", "final"),
)


def diagnostic_summary(diag: dict[str, Any]) -> dict[str, float]:
    """The numbers of :data:`DIAGNOSTIC_COLUMNS` from a diagnostics document's ``mean``."""
    m = diag["mean"]
    return {k: float(m[k]) if k in m else float(m["ade_mm"][k]) for _, k in DIAGNOSTIC_COLUMNS}


def format_diagnostics(rows: list[dict[str, Any]]) -> str:
    """The markdown table of the rows' diagnostics (rows without any are left out)."""
    rows = [r for r in rows if r.get("diagnostics")]
    if not rows:
        return ""
    head = " | ".join(h for h, _ in DIAGNOSTIC_COLUMNS)
    lines = [
        "",
        "JSSR stage per row (eval side of this table, seed(s) "
        + ", ".join(str(s) for s in rows[0]["diagnostics"]["seeds"])
        + "; entropies as a fraction of the uniform's over the valid candidates; fields: ADE in mm):",
        "",
        f"| Method | {head} |",
        "|---|" + "---|" * len(DIAGNOSTIC_COLUMNS),
    ]
    for r in rows:
        d = r["diagnostics"]
        cells = [
            f"{d[k]:.3f}" if k.endswith(("normalised", "mean")) else f"{d[k]:.2f}"
            for _, k in DIAGNOSTIC_COLUMNS
        ]
        lines.append(f"| {r['method']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _is_row_above(rows: list[dict[str, Any]], row: dict[str, Any], step: dict[str, Any]) -> bool:
    i = rows.index(row)
    return i > 0 and step["a"] == rows[i - 1]["key"]


def write_tables(
    rows: list[dict[str, Any]], out: Path, config: Any, provenance: dict[str, Any]
) -> Path:
    """Write the three files into ``out``; returns ``out/<table>.md``."""
    first = next((r["step"] for r in rows if r.get("step")), None)
    partial = f" PARTIAL: {provenance['partial']} so far." if provenance.get("partial") else ""
    seeds = ", ".join(str(s) for s in config.seeds)
    caption = (
        f"Science ablation on {Path(provenance['inputs']['eval']['path']).name}: mean ± std over seeds "
        f"{seeds} unless a row's Seeds say fewer (last epoch, no selection); ADE in mm, Acc@10 in %. "
        f"Each step: ΔADE = ADE(row) − ADE(step from: the row above unless named) of the "
        f"seed-averaged predictions, 95 % BCa CI by bootstrap over "
        f"{first['groups'] if first else '-'} {first['by'] if first else ''}s ({config.n_boot} draws); "
        f"p: two-sided sign-flip permutation test over the same groups.{partial} "
        + results_stamp(info := machine())
    )
    text = format_markdown(rows, caption) + format_diagnostics(rows)
    if provenance.get("references"):
        refs = "; ".join(
            f"{r['method']} {r['mean_ade_mm']:.2f} mm (Acc@10 {r['acc10_percent']:.2f} %)"
            for r in provenance["references"].values()
        )
        text += f"\nTrivial predictors on the same eval split: {refs}.\n"
    if provenance.get("resolvability"):
        from show3d_kit.science.resolvability import format_lines

        for key in ("science", "smoke_regime"):
            text += "\n" + "\n".join(format_lines(provenance["resolvability"][key])) + "\n"
    text += f"\nRun time of the table (train, predict, score, compare): {provenance['seconds']:.0f} s.\n"
    stem = getattr(config, "table", "ablation")
    write_text_atomic(out / f"{stem}.md", text)
    write_text_atomic(out / f"{stem}.csv", format_csv(rows))
    doc = {"rows": rows, "seeds": list(config.seeds), "n_boot": config.n_boot, **provenance}
    doc["machine"] = info
    write_json(out / f"{stem}.json", doc, default=str)
    return out / f"{stem}.md"
