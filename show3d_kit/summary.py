"""The short summary that ends ``make demo``: what each stage produced, where to look.

Usage: ``python -m show3d_kit.summary --out work --submission submissions/NAME.zip``.
Reads only the stages' own outputs; a stage that has not run is reported as such.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pyarrow.parquet as pq

from show3d_kit.machine import machine_line


def _rows(path: Path) -> str:
    return f"{pq.read_metadata(path).num_rows} rows" if path.is_file() else "not built"


def _json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.is_file() else {}


def summary_lines(out: Path, submission: Path) -> list[str]:
    lines = ["", "show3d-kit demo summary", "=" * 23]
    lines.append(f"machine          {machine_line()}")
    lines.append(f"raw manifest     {out / 'raw.parquet'}: {_rows(out / 'raw.parquet')}")
    lines.append(
        f"clean manifest   {out / 'clean.parquet'}: {_rows(out / 'clean.parquet')}; "
        f"rejected {_rows(out / 'rejected.parquet')}"
    )
    split = _json(out / "split" / "split_report.json")
    if split:
        lines.append(
            "split            "
            + json.dumps({k: split[k] for k in list(split)[:6]}, default=str)[:200]
        )
    table = out / "results" / "ablation.md"
    if table.is_file():
        lines += [
            "",
            "ablation (synthetic eval split; ADE in mm, Acc@10 in %):",
            table.read_text().rstrip(),
        ]
    ens = _json(out / "ensemble" / "eval_ensemble_metrics.json")
    if ens:
        lines.append(
            f"\nexpert 50/50 ensemble on eval: mean ADE {ens['mean_ade_mm']:.2f} mm, "
            f"recall {ens['mean_recall']:.3f}"
        )
    lines.append(
        f"submission       {submission}" + ("" if submission.is_file() else " (not built)")
    )
    report = out / "report" / "index.html"
    lines.append(f"report           {report}" + ("" if report.is_file() else " (not built)"))
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("work"))
    ap.add_argument("--submission", type=Path, default=Path("submissions/jssr_ensemble.zip"))
    args = ap.parse_args()
    print("\n".join(summary_lines(args.out, args.submission)))


if __name__ == "__main__":
    main()
