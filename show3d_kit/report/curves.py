"""The report's training curves: one figure per run, drawn from its ``log.jsonl`` alone.

A results folder holds its runs as ``runs/<variant>/`` (train-all), ``seed<k>/runs/<variant>/``
(train-all with seeds) or ``runs/<key>/seed<k>/`` (science); every folder below ``runs/``
with a ``log.jsonl`` is a run. Each run's figure has four panels: the loss terms, the
learning rate of each parameter group, the gradient norm, and samples/s (with the
data-wait share). ``curves/<run>.png`` has ``curves/<run>.json`` beside it with the
numbers drawn; ``curves.html`` shows every run's figure. No extra is needed (matplotlib).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from show3d_kit.report.index import Figure, Section, render_index
from show3d_kit.report.plots import _colors, _write, label_of

CURVES_DIR = "curves"
CURVES_PAGE = "curves.html"
#: Keys of a log line that are not loss terms (training/loop.py, training/tracking.py).
NOT_LOSS = frozenset(
    {
        "step",
        "epoch",
        "grad_norm",
        "step_time_s",
        "samples_per_s",
        "data_wait_s",
        "data_wait_share",
        "peak_memory_bytes",
    }
)


def find_runs(results_dir: Path) -> list[tuple[str, Path]]:
    """``(name, run folder)`` of every run with a log below the results folder, sorted."""
    logs = [
        *results_dir.glob("runs/**/log.jsonl"),
        *results_dir.glob("seed*/runs/**/log.jsonl"),
    ]
    runs = []
    for log in sorted(set(logs)):
        rel = log.parent.relative_to(results_dir).as_posix()
        runs.append((rel.replace("runs/", ""), log.parent))
    return runs


def read_log(path: Path) -> list[dict[str, Any]]:
    """The log's lines; a line cut by a killed run (not JSON) ends the log."""
    lines = []
    for text in path.read_text(encoding="utf-8").splitlines():
        try:
            line = json.loads(text)
        except ValueError:
            break
        if isinstance(line, dict) and "step" in line:
            lines.append(line)
    return lines


def _series(lines: list[dict[str, Any]], key: str) -> list[float | None]:
    values: list[float | None] = []
    for line in lines:
        v = line.get(key)
        values.append(float(v) if isinstance(v, int | float) and v == v else None)
    return values


def curves_of(lines: list[dict[str, Any]]) -> dict[str, Any]:
    """The numbers a run's figure draws, per panel: ``{panel: {series: [values]}}`` and steps."""
    keys = list(dict.fromkeys(k for line in lines for k in line))
    numeric = [k for k in keys if any(isinstance(x.get(k), int | float) for x in lines)]
    losses = [k for k in numeric if k not in NOT_LOSS and not k.startswith("lr_")]
    return {
        "steps": [int(x["step"]) for x in lines],
        "loss": {k: _series(lines, k) for k in losses},
        "learning_rate": {k[3:]: _series(lines, k) for k in numeric if k.startswith("lr_")},
        "grad_norm": {"grad_norm": _series(lines, "grad_norm")} if "grad_norm" in numeric else {},
        "throughput": {
            k: _series(lines, k) for k in ("samples_per_s", "data_wait_share") if k in numeric
        },
    }


_TITLES = {
    "loss": "Loss terms",
    "learning_rate": "Learning rate",
    "grad_norm": "Gradient norm",
    "throughput": "Samples/s (data-wait share, right)",
}


def plot_run_curves(name: str, curves: dict[str, Any], png: Path) -> None:
    """Four panels of one run (module docstring); ``png.json`` holds ``curves``."""
    from matplotlib.figure import Figure as MplFigure

    fig = MplFigure(figsize=(11.0, 7.0))
    axes = fig.subplots(2, 2).ravel()
    steps = curves["steps"]
    for ax, panel in zip(axes, _TITLES):
        series = curves[panel]
        ax.set_title(_TITLES[panel], fontsize=10)
        ax.set_xlabel("optimizer step")
        ax.grid(alpha=0.3)
        if panel == "throughput" and "data_wait_share" in series:
            share = ax.twinx()
            share.plot(steps, _nan(series["data_wait_share"]), color="0.6", lw=0.8)
            share.set_ylim(0.0, 1.0)
            series = {k: v for k, v in series.items() if k != "data_wait_share"}
        for (key, values), color in zip(series.items(), _colors(len(series))):
            ax.plot(steps, _nan(values), label=key, color=color, lw=1.0)
        if panel in ("loss", "grad_norm") and _positive(series):
            ax.set_yscale("log")
        if len(series) > 1:
            ax.legend(fontsize=7)
    fig.suptitle(f"Training curves: {label_of(name.split('/')[-1])} ({name})", fontsize=11)
    fig.tight_layout()
    _write(fig, png, {"run": name, **curves})


def _nan(values: list[float | None]) -> list[float]:
    return [float("nan") if v is None else v for v in values]


def _positive(series: dict[str, list[float | None]]) -> bool:
    values = [v for vs in series.values() for v in vs if v is not None]
    return bool(values) and min(values) > 0


def _file_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")


def write_curves(folder: Path, results_dir: Path) -> list[str]:
    """``folder/curves/<run>.png/.json`` and ``folder/curves.html`` for every run with a log;
    returns the runs drawn (none: nothing written)."""
    drawn: list[tuple[str, str, int, str]] = []
    for name, run_dir in find_runs(results_dir):
        lines = read_log(run_dir / "log.jsonl")
        if not lines:
            continue
        (folder / CURVES_DIR).mkdir(exist_ok=True)
        png = f"{CURVES_DIR}/{_file_name(name)}.png"
        plot_run_curves(name, curves_of(lines), folder / png)
        log = (run_dir / "log.jsonl").relative_to(results_dir).as_posix()
        drawn.append((name, png, len(lines), log))
    if not drawn:
        return []
    sections = [
        Section(
            name,
            f"{label_of(name.split('/')[-1])}: {steps} logged optimizer steps (RESULTS_DIR/{log}).",
            (
                Figure(
                    png,
                    "Loss terms (log scale), learning rate per parameter group, gradient norm "
                    "(before clipping), samples/s with the share of each step spent waiting "
                    "for the loader (grey, right axis).",
                    png.replace(".png", ".json"),
                ),
            ),
        )
        for name, png, steps, log in drawn
    ]
    html = render_index(
        folder,
        title="show3d-kit training curves",
        inputs={"results": str(results_dir)},
        tables=[],
        sections=sections,
        links=[("index.html", "the report")],
    )
    (folder / CURVES_PAGE).write_text(html, encoding="utf-8")
    return [name for name, *_ in drawn]
