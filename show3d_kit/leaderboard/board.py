"""``leaderboard show``: the entries scored on one labels file, ranked, with the paired
statistics of ``compare`` computed from their stored group sums, and local against server.

Ranking: by mean ADE (the official ``mean_ade_mm``), lowest first. Each entry below the
best has ΔADE = ADE(entry) − ADE(best) with the BCa 95 % interval and the sign-flip p-value
of :func:`show3d_kit.evaluation.compare.bootstrap`, on the groups of ``--by`` (default, as
``compare``: clips when the labels carry them, else recordings): ``compare BEST ENTRY``
gives the same numbers. An entry that predicts other targets than the best (another
``targets_sha256``) cannot be paired from group sums; its interval is empty and the row
says to run ``compare`` on the two files.

Local against server: an entry's server numbers are those stored for a zip packaged from
its predictions (the latest, if several). Once :data:`MIN_ENTRIES_FOR_RANK` entries have
both, the Spearman and Kendall rank correlations of local and server mean ADE and the mean
offset (server − local) say whether the local split predicts the server's order.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from show3d_kit.constants import HANDS
from show3d_kit.errors import KitError
from show3d_kit.leaderboard.db import Database
from show3d_kit.provenance import file_sha256

MIN_ENTRIES_FOR_RANK = 3
_ENTRY_COLUMNS = (
    "entry_id",
    "name",
    "recorded_utc",
    "predictions_sha256",
    "predictions_path",
    "provenance",
    "targets_sha256",
    "left_ade_mm",
    "right_ade_mm",
    "mean_ade_mm",
    "acc10_percent",
    "mean_recall",
)


def _entries(db: Database, labels_sha256: str) -> list[dict[str, Any]]:
    rows = db.execute(
        f"SELECT {', '.join(_ENTRY_COLUMNS)} FROM entries WHERE labels_sha256 = ?",
        (labels_sha256,),
    )
    entries = [dict(zip(_ENTRY_COLUMNS, r)) for r in rows]
    for e in entries:
        e["provenance"] = json.loads(e["provenance"])
        e["metrics"] = {
            str(name): None if value is None else float(value)
            for name, value in db.execute(
                "SELECT metric, value FROM metrics WHERE entry_id = ? ORDER BY metric",
                (e["entry_id"],),
            )
        }
    # lowest mean ADE first; an entry without one (nothing predicted) last; ties by time
    entries.sort(
        key=lambda e: (e["mean_ade_mm"] is None, e["mean_ade_mm"] or 0.0, e["recorded_utc"])
    )
    return entries


def group_sums_of(db: Database, entry_id: str, grouping: str) -> tuple[np.ndarray, dict, dict]:
    """``(groups, error sums per hand, joint counts per hand)`` stored for an entry."""
    rows = db.execute(
        "SELECT hand, group_index, group_name, error_sum_mm, num_joints FROM group_sums "
        "WHERE entry_id = ? AND grouping = ? ORDER BY hand, group_index",
        (entry_id, grouping),
    )
    by_hand: dict[str, list[tuple]] = {h: [] for h in HANDS}
    for hand, _i, group, err, joints in rows:
        by_hand[str(hand)].append((str(group), float(err), float(joints)))
    groups = np.asarray([g for g, _, _ in by_hand[HANDS[0]]], dtype=str)
    err = {h: np.asarray([e for _, e, _ in by_hand[h]], dtype=np.float64) for h in HANDS}
    joints = {h: np.asarray([j for _, _, j in by_hand[h]], dtype=np.float64) for h in HANDS}
    return groups, err, joints


def _groupings(db: Database, entry_id: str) -> set[str]:
    rows = db.execute("SELECT DISTINCT grouping FROM group_sums WHERE entry_id = ?", (entry_id,))
    return {str(r[0]) for r in rows}


def _server_numbers(db: Database, predictions_sha256: str) -> dict[str, Any] | None:
    rows = db.execute(
        "SELECT s.zip_sha256, s.zip_path, v.mean_ade_mm, v.acc10_percent, v.recorded_utc "
        "FROM submissions s JOIN server_scores v ON v.zip_sha256 = s.zip_sha256 "
        "WHERE s.predictions_sha256 = ? ORDER BY v.recorded_utc DESC",
        (predictions_sha256,),
    )
    if not rows:
        return None
    sha, path, ade, acc, when = rows[0]
    return {
        "zip_sha256": sha,
        "zip": path,
        "mean_ade_mm": float(ade),
        "acc10_percent": None if acc is None else float(acc),
        "recorded_utc": when,
    }


def local_vs_server(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """Rank correlations and mean offset of local and server mean ADE, over the entries with both."""
    pairs = [
        (e["mean_ade_mm"], e["server"]["mean_ade_mm"])
        for e in entries
        if e.get("server") and e["mean_ade_mm"] is not None
    ]
    out: dict[str, Any] = {"entries_with_both": len(pairs), "min_entries": MIN_ENTRIES_FOR_RANK}
    if len(pairs) < MIN_ENTRIES_FOR_RANK:
        return out
    from scipy import stats

    local, server = np.asarray(pairs, dtype=np.float64).T
    rho, rho_p = stats.spearmanr(local, server)
    tau, tau_p = stats.kendalltau(local, server)

    def num(v: float) -> float | None:
        return float(v) if np.isfinite(v) else None

    return out | {
        "spearman_rho": num(rho),
        "spearman_p": num(rho_p),
        "kendall_tau": num(tau),
        "kendall_p": num(tau_p),
        "mean_offset_mm": float(np.mean(server - local)),
    }


def _delta_against(
    db: Database,
    best: dict[str, Any],
    entry: dict[str, Any],
    grouping: str,
    n_boot: int,
    seed: int,
) -> dict[str, Any]:
    from show3d_kit.evaluation.compare import bootstrap
    from show3d_kit.evaluation.paired_stats import PairedSums

    if entry["targets_sha256"] != best["targets_sha256"]:
        return {
            "delta_mean_ade_mm": None,
            "ci95_mean_ade_mm": None,
            "p_value": None,
            "note": "predicts other targets than the best: not paired from group sums "
            "(run `show3d-kit compare` on the two files)",
        }
    groups, err_best, joints = group_sums_of(db, best["entry_id"], grouping)
    _, err_entry, _ = group_sums_of(db, entry["entry_id"], grouping)
    result = bootstrap(PairedSums(groups, err_best, err_entry, joints), n_boot, seed)
    return {
        "delta_mean_ade_mm": result["delta_mean_ade_mm"],
        "ci95_mean_ade_mm": result["ci95_mean_ade_mm"],
        "p_value": result["p_value"],
        "fields": result["fields"],
        "groups": int(sum(1 for i in range(len(groups)) if any(joints[h][i] > 0 for h in HANDS))),
    }


def show(
    db: Database,
    labels_path: str | Path,
    *,
    by: str | None = None,
    n_boot: int | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """The leaderboard on ``labels_path`` (the module docstring); the dict ``--json`` writes."""
    from show3d_kit.evaluation.compare import DEFAULT_N_BOOT, GROUPINGS

    n_boot = DEFAULT_N_BOOT if n_boot is None else n_boot
    if n_boot < 1:
        raise KitError(f"--n-boot must be at least 1, got {n_boot}")
    if by is not None and by not in ("clip", "recording"):
        raise KitError(f"--by {by!r}: expected clip or recording (the groupings an entry keeps)")
    assert by is None or by in GROUPINGS
    labels_path = Path(labels_path)
    if not labels_path.is_file():
        raise KitError("labels file not found", path=labels_path)
    sha = file_sha256(labels_path)
    entries = _entries(db, sha)
    other = db.execute(
        "SELECT COUNT(*), COUNT(DISTINCT labels_sha256) FROM entries "
        "WHERE labels_path = ? AND labels_sha256 <> ?",
        (str(labels_path), sha),
    )
    out: dict[str, Any] = {
        "labels": {"path": str(labels_path), "sha256": sha},
        "db": db.name,
        "n_boot": int(n_boot),
        "seed": int(seed),
        "by": None,
        "entries": entries,
        "entries_on_other_labels_at_this_path": int(other[0][0]),
    }
    if not entries:
        out["local_vs_server"] = local_vs_server([])
        return out
    best = entries[0]
    have = _groupings(db, best["entry_id"])
    grouping = by or ("clip" if "clip" in have else "recording")
    if grouping not in have:
        raise KitError(f"--by {grouping}: these labels carry no clip ids (use --by recording)")
    out["by"] = grouping
    for rank, e in enumerate(entries, start=1):
        e["rank"] = rank
        e["server"] = _server_numbers(db, e["predictions_sha256"])
        if e is not best and e["mean_ade_mm"] is not None and best["mean_ade_mm"] is not None:
            e["against_best"] = _delta_against(db, best, e, grouping, n_boot, seed)
    out["local_vs_server"] = local_vs_server(entries)
    return out
