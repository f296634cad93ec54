"""``show3d-kit clean``: drop geometrically inconsistent annotations from a raw manifest.

The paper removes "535 geometrically inconsistent annotations" before its split
(Experiments, "Protocol"); this stage is that step, with every threshold in
``pipelines/clean.toml``. Granularity:

- a hand whose annotation fails a hand check has its label nulled in the clean
  manifest (scope ``left`` / ``right``);
- a frame that fails a frame check (object pose, calibration, the two hands
  coinciding or swapped) is dropped from the clean manifest (scope ``frame``);
- only rows and hands that have a target are rejected (nothing to clean
  otherwise); ``rejected.parquet`` has one row per rejected (frame, scope) with
  the reason codes and the measured value behind each. A rejected frame's row
  also lists the hand reasons of that frame, as ``<hand>:<reason>``.
"""

from __future__ import annotations

import logging
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from show3d_kit.atomic import write_json
from show3d_kit.clean.arrays import FRAME, Finding, FrameArrays, frame_arrays
from show3d_kit.clean.checks import STATIC_CHECKS, TEMPORAL_CHECKS, without_flagged
from show3d_kit.clean.checks_label import make_vertex_check
from show3d_kit.clean.config import CleanConfig
from show3d_kit.config import to_dict
from show3d_kit.constants import HANDS
from show3d_kit.data.schema import label_column, read_manifest, write_manifest
from show3d_kit.errors import KitError
from show3d_kit.provenance import provenance

log = logging.getLogger(__name__)

Check = Callable[[FrameArrays, CleanConfig], list[Finding]]


def run_checks(
    arr: FrameArrays,
    config: CleanConfig,
    static: Sequence[Check] = STATIC_CHECKS,
    temporal: Sequence[Check] = TEMPORAL_CHECKS,
) -> list[Finding]:
    """Every finding of every check, shapes verified: the static checks first, then the
    temporal ones on the annotations the static ones left unflagged."""

    def run(checks: Sequence[Check], a: FrameArrays) -> list[Finding]:
        out: list[Finding] = []
        for check in checks:
            for f in check(a, config):
                if f.values.shape != (arr.n,) or f.flags.shape != (arr.n,):
                    raise AssertionError(
                        f"check {check.__name__} returned a finding of the wrong shape"
                    )
                out.append(f)
        return out

    first = run(static, arr)
    return first + run(temporal, without_flagged(arr, first))


def decide(
    arr: FrameArrays, findings: list[Finding]
) -> list[tuple[int, str, list[str], list[float]]]:
    """``(row, scope, reasons, values)`` for every rejected (frame, scope), in row order.

    Frame findings count on frames with at least one target, hand findings on
    hands with a target; a rejected frame absorbs its hands' reasons."""
    any_target = np.zeros(arr.n, dtype=bool)
    for hand in HANDS:
        any_target |= arr.has_target[hand]
    per: dict[tuple[int, str], list[tuple[str, float]]] = defaultdict(list)
    for f in findings:
        mask = f.flags & (any_target if f.scope == FRAME else arr.has_target[f.scope])
        for i in np.flatnonzero(mask):
            per[(int(i), f.scope)].append((f.reason, float(f.values[i])))
    out = []
    for i in sorted({i for i, _ in per}):
        if (i, FRAME) in per:
            items = list(per[(i, FRAME)])
            for hand in HANDS:
                items += [(f"{hand}:{r}", v) for r, v in per.get((i, hand), [])]
            out.append((i, FRAME, [r for r, _ in items], [v for _, v in items]))
            continue
        for hand in HANDS:
            if (i, hand) in per:
                items = per[(i, hand)]
                out.append((i, hand, [r for r, _ in items], [v for _, v in items]))
    return out


def _base_reason(code: str) -> str:
    return code.split(":", 1)[1] if ":" in code else code


def clean_manifest(
    raw_path: str | Path,
    out_clean: str | Path,
    out_rejected: str | Path,
    config: CleanConfig,
    *,
    meshes_dir: str | Path | None = None,
    summary_path: str | Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Check ``raw_path`` (a raw manifest), write the clean and rejected manifests, return the summary.

    With ``meshes_dir`` the label check is exact: every endpoint must be a vertex of
    ``<meshes_dir>/<alias>.glb`` posed by the frame's pose (docs/format.md "The label rule")."""
    raw_path = Path(raw_path)
    df = read_manifest(raw_path, "raw").reset_index(drop=True)
    if df.empty:
        raise KitError("the raw manifest holds no frames (0 rows): nothing to clean", path=raw_path)
    view_rule = df.attrs["view_rule"]
    arr = frame_arrays(df)
    static: list[Check] = list(STATIC_CHECKS)
    if meshes_dir is not None:
        meshes_dir = Path(meshes_dir)
        if not meshes_dir.is_dir():
            raise KitError("meshes folder not found", path=meshes_dir)
        static.append(make_vertex_check(meshes_dir))
    if progress:
        log.info("clean: %d checks on %d frames", len(static) + len(TEMPORAL_CHECKS), arr.n)
    findings = run_checks(arr, config, static, TEMPORAL_CHECKS)
    decisions = decide(arr, findings)

    # clean: drop rejected frames, null rejected hands' labels
    dropped = np.zeros(arr.n, dtype=bool)
    nulled = {hand: np.zeros(arr.n, dtype=bool) for hand in HANDS}
    for i, scope, _, _ in decisions:
        if scope == FRAME:
            dropped[i] = True
        else:
            nulled[scope][i] = True
    clean = df.copy()
    for hand in HANDS:
        col = clean[label_column(hand)].to_numpy(dtype=object).copy()
        col[nulled[hand]] = None
        clean[label_column(hand)] = col
    clean = clean[~dropped].reset_index(drop=True)

    rows = [i for i, _, _, _ in decisions]
    rejected = df.iloc[rows].reset_index(drop=True).copy()
    rejected["reject_scope"] = [s for _, s, _, _ in decisions]
    rejected["reject_reasons"] = [r for _, _, r, _ in decisions]
    rejected["reject_values"] = [v for _, _, _, v in decisions]

    cfg_dict = to_dict(config)
    prov = provenance(
        {"clean": cfg_dict, "meshes_dir": str(meshes_dir) if meshes_dir else None},
        {"raw": raw_path},
    )
    mirror_root = df.attrs.get("mirror_root") or None
    write_manifest(
        clean, out_clean, "clean", view_rule=view_rule, mirror_root=mirror_root, provenance=prov
    )
    write_manifest(
        rejected,
        out_rejected,
        "rejected",
        view_rule=view_rule,
        mirror_root=mirror_root,
        provenance=prov,
    )

    summary = summarize(df, arr, decisions)
    summary.update(
        {
            "raw": str(raw_path),
            "clean": str(out_clean),
            "rejected": str(out_rejected),
            "view_rule": view_rule,
            "meshes_dir": str(meshes_dir) if meshes_dir else None,
            "config": cfg_dict,
        }
    )
    if summary_path is not None:
        write_json(summary_path, summary, sort_keys=False)
    return summary


def summarize(
    df: pd.DataFrame, arr: FrameArrays, decisions: list[tuple[int, str, list[str], list[float]]]
) -> dict[str, Any]:
    """Counts per reason, per scope, per subject and per object; kept and rejected targets."""
    targets_per_row = sum(arr.has_target[h].astype(int) for h in HANDS)
    subjects = df["subject_id"].astype(str).to_numpy()
    objects = df["object_alias"].astype(str).to_numpy()
    by_reason: Counter[str] = Counter()
    by_scope: Counter[str] = Counter()
    rejected_targets = np.zeros(arr.n, dtype=np.int64)
    for i, scope, reasons, _ in decisions:
        by_scope[scope] += 1
        for r in sorted({_base_reason(r) for r in reasons}):
            by_reason[r] += 1
        rejected_targets[i] += targets_per_row[i] if scope == FRAME else 1

    def group(keys: np.ndarray) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        rows_per_key: Counter[str] = Counter(keys[i] for i, _, _, _ in decisions)
        for key in sorted(set(keys)):
            m = keys == key
            out[key] = {
                "targets": int(targets_per_row[m].sum()),
                "rejected_rows": int(rows_per_key.get(key, 0)),
                "rejected_targets": int(rejected_targets[m].sum()),
            }
        return out

    targets_in = int(targets_per_row.sum())
    n_rejected = int(rejected_targets.sum())
    return {
        "frames_in": int(arr.n),
        "targets_in": targets_in,
        "frames_dropped": int(by_scope.get(FRAME, 0)),
        "hands_nulled": int(sum(by_scope.get(h, 0) for h in HANDS)),
        "rejected_rows": len(decisions),
        "targets_rejected": n_rejected,
        "targets_kept": targets_in - n_rejected,
        "by_reason": dict(sorted(by_reason.items(), key=lambda kv: (-kv[1], kv[0]))),
        "by_scope": {s: int(by_scope.get(s, 0)) for s in (*HANDS, FRAME)},
        "by_subject": group(subjects),
        "by_object": group(objects),
    }


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as a small text table."""
    lines = [
        f"frames in {summary['frames_in']:>8}   targets in {summary['targets_in']:>8}",
        f"targets kept {summary['targets_kept']:>6}   targets rejected {summary['targets_rejected']:>6}"
        f"   (frames dropped {summary['frames_dropped']}, hands nulled {summary['hands_nulled']})",
        "",
        f"{'reason':<28}{'rows':>8}",
    ]
    for reason, count in summary["by_reason"].items():
        lines.append(f"{reason:<28}{count:>8}")
    for title, key in (("subject", "by_subject"), ("object", "by_object")):
        lines += ["", f"{title:<28}{'targets':>8}{'rejected':>10}"]
        for name, c in summary[key].items():
            if c["rejected_rows"]:
                lines.append(f"{name:<28}{c['targets']:>8}{c['rejected_targets']:>10}")
    return "\n".join(lines)
