"""The report's ablation table as a reader sees it: the paper's headings (Table 1, the block
ablation: Method, Left, Right, Mean ADE, Acc@10) with their units, and each row's step
against the row above (ΔADE with its 95 % interval and sign-flip p), from ``ablation.csv``.

:func:`display_table` takes the table :func:`show3d_kit.report.inputs.read_ablation_table`
returns (the five paper columns renamed, train-all's other columns as written) and keeps
only what the page shows, formatted: ADE in mm with 3 decimals and Acc@10 in % with 2, as
the paper prints them; ΔADE and its interval with 2 decimals and a sign; p with 3. The
other columns of the CSV (``key``, the timings, the group count) stay in the copied file.
"""

from __future__ import annotations

import math

import pandas as pd

#: The page's headings, in order.
HEADINGS: tuple[str, ...] = (
    "Method",
    "Left",
    "Right",
    "Mean ADE (mm)",
    "Acc@10 (%)",
    "ΔADE vs row above (mm)",
    "95 % CI (mm)",
    "p",
)
#: The table's caption on the page.
CAPTION = (
    "RESULTS_DIR/ablation.csv as train-all wrote it, with the headings of the paper's block "
    "ablation table. Left, Right and Mean ADE in mm; Acc@10 in %, pooled over both hands' "
    "joints. ΔADE = ADE(row) - ADE(row above), mm, with its 95 % BCa interval by bootstrap "
    "over clips and the two-sided sign-flip p (as `show3d-kit compare`)."
)
#: train-all's step columns (evaluation.steps.STEP_CSV_COLUMNS) behind the last three.
_STEP = ("step_delta_mean_ade_mm", "step_ci95_low_mm", "step_ci95_high_mm", "step_p_value")


def _num(value: object) -> float | None:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _fmt(value: object, digits: int, sign: bool = False) -> str:
    v = _num(value)
    if v is None:
        return ""
    return f"{v:+.{digits}f}" if sign else f"{v:.{digits}f}"


def display_table(table: pd.DataFrame) -> pd.DataFrame:
    """The ablation table of the page: :data:`HEADINGS`, every cell a formatted string
    (empty where the CSV has no value, e.g. the first row's step)."""
    rows = []
    for _, r in table.iterrows():
        delta, low, high, p = (r.get(c) for c in _STEP)
        lo, hi = _num(low), _num(high)
        rows.append(
            {
                "Method": "" if pd.isna(r["Method"]) else str(r["Method"]),
                "Left": _fmt(r["Left"], 3),
                "Right": _fmt(r["Right"], 3),
                "Mean ADE (mm)": _fmt(r["Mean ADE (mm)"], 3),
                "Acc@10 (%)": _fmt(r["Acc@10 (%)"], 2),
                "ΔADE vs row above (mm)": _fmt(delta, 2, sign=True),
                "95 % CI (mm)": "" if lo is None or hi is None else f"[{lo:+.2f}, {hi:+.2f}]",
                "p": _fmt(p, 3),
            }
        )
    return pd.DataFrame(rows, columns=list(HEADINGS))
