"""The report's plots (matplotlib figures drawn without pyplot), each written with the numbers it shows.

Every plot ``NAME.png`` has a ``NAME.json`` beside it holding exactly the values
drawn, so a reader (or a test) can check a bar without reading pixels.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from show3d_kit.constants import ABLATION_ROW_NAMES, ACC_THRESHOLDS_MM, JOINT_NAMES
from show3d_kit.evaluation.baselines import BASELINE_ROW_NAMES, baseline_variant

DPI = 110


#: A baseline's prediction file (its ``variant``) -> its row name in the tables.
_BASELINE_LABELS = {baseline_variant(k): name for k, name in BASELINE_ROW_NAMES.items()}


def label_of(name: str) -> str:
    """The paper's row name of a variant (``tab:block-ablation``) or a baseline's table row
    name, else the name itself."""
    return ABLATION_ROW_NAMES.get(name) or _BASELINE_LABELS.get(name, name)


def _colors(n: int) -> list:
    cmap = matplotlib.colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _figure(figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    """A figure with one axes, not registered with pyplot: no global backend, nothing to close."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots()


def _write(fig: Figure, png: Path, data: dict[str, Any]) -> None:
    fig.savefig(png, dpi=DPI, bbox_inches="tight")
    png.with_suffix(".json").write_text(
        json.dumps(data, indent=1, allow_nan=False) + "\n", encoding="utf-8"
    )


def _grouped_bars(ax: Axes, categories: list[str], series: dict[str, list[float | None]]) -> None:
    k = max(len(series), 1)
    width = 0.8 / k
    x = np.arange(len(categories))
    for i, ((name, values), color) in enumerate(zip(series.items(), _colors(len(series)))):
        vals = np.array([np.nan if v is None else v for v in values], dtype=float)
        ax.bar(x - 0.4 + width * (i + 0.5), vals, width, label=label_of(name), color=color)
    ax.set_xticks(x)
    ax.set_xticklabels(categories, rotation=60, ha="right")
    ax.grid(axis="y", alpha=0.3)
    ax.set_axisbelow(True)


def plot_error_cdf(cdfs: dict[str, dict[str, Any]], png: Path) -> None:
    """CDF of the per-joint L2 error (both hands pooled), one curve per variant; Acc thresholds marked."""
    fig, ax = _figure((7.5, 4.8))
    for (name, c), color in zip(cdfs.items(), _colors(len(cdfs))):
        if not c["num_joints"]:
            continue
        ax.plot(
            c["grid_mm"],
            c["fraction"],
            color=color,
            lw=1.8,
            label=f"{label_of(name)} (median {c['quantiles_mm']['p50']:.1f} mm)",
        )
    for t in ACC_THRESHOLDS_MM:
        ax.axvline(t, color="0.5", ls="--", lw=0.8)
        ax.text(
            t,
            1.01,
            f"{t:g} mm",
            color="0.35",
            fontsize=8,
            ha="center",
            transform=ax.get_xaxis_transform(),
        )
    ax.set_xlabel("per-joint L2 error (mm)")
    ax.set_ylabel("fraction of predicted joints")
    ax.set_ylim(0, 1.0)
    ax.set_xlim(0, max(c["grid_mm"][-1] for c in cdfs.values()))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Error CDF (both hands, predicted targets)", pad=16)
    _write(fig, png, {"variants": cdfs})


def plot_ade_per_joint(per_joint: dict[str, dict[str, Any]], png: Path) -> None:
    """ADE of each of the 21 joints (:data:`JOINT_NAMES` order), both hands pooled, bars per variant."""
    fig, ax = _figure((13, 4.8))
    _grouped_bars(ax, list(JOINT_NAMES), {n: d["both_mm"] for n, d in per_joint.items()})
    ax.set_ylabel("ADE (mm)")
    ax.set_title("ADE per joint (both hands, predicted targets)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    _write(fig, png, {"joints": list(JOINT_NAMES), "variants": per_joint})


def plot_ade_per_object(per_object: dict[str, dict[str, Any]], png: Path) -> None:
    """ADE of each object (``object_alias``), both hands pooled, bars per variant."""
    objects = next(iter(per_object.values()))["objects"]
    fig, ax = _figure((min(20.0, 3.0 + 0.3 * len(objects) * max(2, len(per_object))), 4.8))
    _grouped_bars(ax, objects, {n: d["ade_mm"] for n, d in per_object.items()})
    ax.set_ylabel("ADE (mm)")
    ax.set_title("ADE per object (both hands, predicted targets)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    _write(fig, png, {"objects": objects, "variants": per_object})
