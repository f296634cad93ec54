"""Step-wise paired comparisons of a table's rows: each row against the row above
(``show3d-kit compare`` on their eval predictions), shared by ``science`` and ``train-all``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from show3d_kit.evaluation.compare import DEFAULT_N_BOOT


def step_comparisons(
    predictions: list[Path],
    names: list[str],
    eval_manifest: str | Path,
    *,
    n_boot: int = DEFAULT_N_BOOT,
    seed: int = 0,
) -> list[dict[str, Any] | None]:
    """``[None, compare(p0, p1), compare(p1, p2), ...]``: ΔADE = ADE(row) − ADE(row above) with
    its 95 % BCa CI by bootstrap over clips (or recordings when the labels carry no clip ids)
    and the sign-flip p-value."""
    from show3d_kit.evaluation.compare import clip_ids_of, compare_predictions
    from show3d_kit.evaluation.reference_labels import read_labels
    from show3d_kit.submission.predfile import read_predictions

    labels = read_labels(eval_manifest)
    clips = clip_ids_of(eval_manifest, labels.sample_ids)
    preds = [read_predictions(p) for p in predictions]
    out: list[dict[str, Any] | None] = [None]
    for i in range(1, len(preds)):
        out.append(
            compare_predictions(
                preds[i - 1],
                preds[i],
                labels,
                clip_ids=clips,
                n_boot=n_boot,
                seed=seed,
                names=(names[i - 1], names[i]),
            )
        )
    return out


def row_comparisons(
    predictions: dict[str, Path],
    pairs: list[tuple[str, str]],
    eval_manifest: str | Path,
    *,
    n_boot: int = DEFAULT_N_BOOT,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """``compare(predictions[a], predictions[b])`` for each ``(a, b)`` of ``pairs`` (row keys):
    ΔADE = ADE(b) − ADE(a) with its BCa CI and sign-flip p-value over clips."""
    from show3d_kit.evaluation.compare import clip_ids_of, compare_predictions
    from show3d_kit.evaluation.reference_labels import read_labels
    from show3d_kit.submission.predfile import read_predictions

    labels = read_labels(eval_manifest)
    clips = clip_ids_of(eval_manifest, labels.sample_ids)
    cache = {k: read_predictions(predictions[k]) for k in {k for pair in pairs for k in pair}}
    return [
        compare_predictions(
            cache[a], cache[b], labels, clip_ids=clips, n_boot=n_boot, seed=seed, names=(a, b)
        )
        for a, b in pairs
    ]


def step_cells(step: dict[str, Any] | None) -> tuple[str, str, str]:
    """``(ΔADE, 95 % CI, p)`` table cells of a step (empty for the first row); ``p``: the
    two-sided sign-flip p-value over groups."""
    if not step:
        return ("", "", "")
    ci = step["ci95_mean_ade_mm"]
    p = step["p_value"]
    return (
        f"{step['delta_mean_ade_mm']:+.2f}",
        "-" if ci is None else f"[{ci[0]:+.2f}, {ci[1]:+.2f}]",
        "-" if p is None else f"{p:.3f}",
    )


def step_csv(step: dict[str, Any] | None) -> list[Any]:
    """``[ΔADE, CI low, CI high, p-value, groups]`` CSV cells of a step (empty for the first row)."""
    if not step:
        return ["", "", "", "", ""]
    ci = step["ci95_mean_ade_mm"] or ["", ""]
    return [step["delta_mean_ade_mm"], ci[0], ci[1], step["p_value"], step["groups"]]


#: CSV column names of :func:`step_csv`.
STEP_CSV_COLUMNS: tuple[str, ...] = (
    "step_delta_mean_ade_mm",
    "step_ci95_low_mm",
    "step_ci95_high_mm",
    "step_p_value",
    "step_groups",
)
