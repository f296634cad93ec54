"""The leaderboard as a terminal table and as an HTML page in the report's style."""

from __future__ import annotations

from pathlib import Path
from typing import Any

_DASH = "-"


def _f(v: float | None, digits: int = 2, sign: bool = False) -> str:
    if v is None:
        return _DASH
    return f"{v:+.{digits}f}" if sign else f"{v:.{digits}f}"


def _ci(ci: list[float] | None) -> str:
    return _DASH if not ci else f"[{ci[0]:+.2f}, {ci[1]:+.2f}]"


def _p(p: float | None) -> str:
    if p is None:
        return _DASH
    return "<0.001" if p < 0.001 else f"{p:.3f}"


def rows(board: dict[str, Any]) -> list[dict[str, str]]:
    """One dict of display cells per entry, in rank order (the text and the HTML table)."""
    out = []
    for e in board["entries"]:
        d = e.get("against_best") or {}
        s = e.get("server") or {}
        out.append(
            {
                "#": str(e["rank"]),
                "Name": e["name"],
                "Mean ADE (mm)": _f(e["mean_ade_mm"]),
                "Left": _f(e["left_ade_mm"]),
                "Right": _f(e["right_ade_mm"]),
                "ΔADE vs best (mm)": _f(d.get("delta_mean_ade_mm"), sign=True) if d else "",
                "95 % CI": _ci(d.get("ci95_mean_ade_mm")) if d else "",
                "p": _p(d.get("p_value")) if d else "",
                "Acc@10 (%)": _f(e["acc10_percent"]),
                "Recall": _f(e["mean_recall"], 3),
                "Server ADE (mm)": _f(s.get("mean_ade_mm")),
                "Server Acc@10 (%)": _f(s.get("acc10_percent")),
                "Variant": str(
                    e["provenance"].get("variant") or e["provenance"].get("made_by") or ""
                ),
                "Recorded (UTC)": str(e["recorded_utc"])[:16].replace("T", " "),
            }
        )
    return out


def notes(board: dict[str, Any]) -> list[str]:
    """What a reader must know besides the table: pairing, stale labels, local vs server."""
    out = []
    if board["by"]:
        out.append(
            f"ΔADE = ADE(entry) - ADE(best), mm, on the targets both predict; 95 % BCa interval "
            f"by bootstrap over {board['by']}s ({board['n_boot']} resamples, seed {board['seed']}); "
            "p: two-sided sign-flip test over the same groups (as `show3d-kit compare`)."
        )
    for e in board["entries"]:
        note = (e.get("against_best") or {}).get("note")
        if note:
            out.append(f"{e['name']}: {note}")
    stale = board["entries_on_other_labels_at_this_path"]
    if stale:
        out.append(
            f"{stale} entr{'y was' if stale == 1 else 'ies were'} recorded on another version of "
            f"{board['labels']['path']} (other sha256): not ranked here."
        )
    lvs = board["local_vs_server"]
    if lvs["entries_with_both"] >= lvs["min_entries"]:
        out.append(
            f"local against server, {lvs['entries_with_both']} entries: Spearman rho "
            f"{_f(lvs['spearman_rho'], 3)} (p {_p(lvs['spearman_p'])}), Kendall tau "
            f"{_f(lvs['kendall_tau'], 3)} (p {_p(lvs['kendall_p'])}); mean offset server - local "
            f"{_f(lvs['mean_offset_mm'], 2, sign=True)} mm."
        )
    elif lvs["entries_with_both"]:
        out.append(
            f"local against server: {lvs['entries_with_both']} entries have both; the rank "
            f"correlation needs {lvs['min_entries']}."
        )
    return out


_TEXT_COLUMNS = (
    "#",
    "Name",
    "Mean ADE (mm)",
    "ΔADE vs best (mm)",
    "95 % CI",
    "p",
    "Acc@10 (%)",
    "Recall",
    "Server ADE (mm)",
)


def format_board(board: dict[str, Any]) -> str:
    """The terminal table."""
    head = [f"labels: {board['labels']['path']} (sha256 {board['labels']['sha256'][:12]})"]
    if not board["entries"]:
        return "\n".join([*head, "no entry on these labels yet", *notes(board)]) + "\n"
    table = [dict(zip(_TEXT_COLUMNS, _TEXT_COLUMNS))] + [
        {k: r[k] for k in _TEXT_COLUMNS} for r in rows(board)
    ]
    width = {k: max(len(t[k]) for t in table) for k in _TEXT_COLUMNS}
    lines = [
        "  ".join(
            t[k].ljust(width[k]) if k == "Name" else t[k].rjust(width[k]) for k in _TEXT_COLUMNS
        )
        for t in table
    ]
    return "\n".join([*head, "", *lines, "", *notes(board)]) + "\n"


def board_html(board: dict[str, Any], folder: Path) -> str:
    """The page (the report's style: :func:`show3d_kit.report.index.render_index`)."""
    import pandas as pd

    from show3d_kit.report.index import render_index

    table = pd.DataFrame(rows(board))
    return render_index(
        folder,
        title="show3d-kit leaderboard",
        inputs={
            "labels": f"{board['labels']['path']} (sha256 {board['labels']['sha256']})",
            "database": board["db"],
        },
        tables=[
            (
                "Ranking by mean ADE",
                "Every entry recorded on these labels (same sha256), lowest mean ADE first. "
                "Left, Right, Mean ADE in mm; Acc@10 in %, pooled over both hands' joints; "
                "Recall: mean over the hands of predicted targets / targets.",
                table,
            )
        ],
        sections=[],
        notes=notes(board),
    )
