"""Local against server: which zip was packaged from which predictions, and the challenge
server's numbers for a zip (``package --db``, ``leaderboard server``).

A zip is known by its sha256. ``package`` records it against the sha256 of the predictions
it was made from; a zip packaged without a database is still known through the report
``NAME.json`` that ``package`` writes beside it, when that report names this zip's sha256.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from show3d_kit.errors import KitError
from show3d_kit.leaderboard.db import Database
from show3d_kit.leaderboard.record import now_utc
from show3d_kit.provenance import file_sha256


def link_submission(
    db: Database, zip_sha256: str, predictions_sha256: str, zip_path: str | Path
) -> int:
    """Record that the zip was packaged from those predictions; how many entries they have."""
    with db.transaction():
        if not db.execute("SELECT 1 FROM submissions WHERE zip_sha256 = ?", (zip_sha256,)):
            db.execute(
                "INSERT INTO submissions (zip_sha256, predictions_sha256, zip_path, packaged_utc) "
                "VALUES (?, ?, ?, ?)",
                (zip_sha256, predictions_sha256, str(zip_path), now_utc()),
            )
        rows = db.execute(
            "SELECT COUNT(*) FROM entries WHERE predictions_sha256 = ?", (predictions_sha256,)
        )
    return int(rows[0][0])


def _from_package_report(zip_path: Path, zip_sha256: str) -> str | None:
    """The predictions sha256 that ``package``'s NAME.json beside the zip names for it."""
    report = zip_path.with_suffix(".json")
    try:
        doc = json.loads(report.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("sha256") != zip_sha256:
        return None
    sha = (doc.get("predictions") or {}).get("sha256")
    return sha if isinstance(sha, str) else None


def _check_number(value: float, flag: str, low: float, high: float) -> None:
    if not (math.isfinite(value) and low <= value <= high):
        raise KitError(f"{flag} {value}: expected a number in [{low:g}, {high:g}]")


def record_server_score(
    db: Database, zip_path: str | Path, mean_ade_mm: float, acc10_percent: float | None
) -> tuple[str, list[str]]:
    """Store the server's numbers for the zip (a later call replaces them): its sha256 and
    the names of the entries made from the same predictions."""
    zip_path = Path(zip_path)
    _check_number(mean_ade_mm, "--mean-ade", 0.0, math.inf)
    if acc10_percent is not None:
        _check_number(acc10_percent, "--acc10", 0.0, 100.0)
    if not zip_path.is_file():
        raise KitError("not found", path=zip_path)
    sha = file_sha256(zip_path)
    with db.transaction():
        rows = db.execute("SELECT predictions_sha256 FROM submissions WHERE zip_sha256 = ?", (sha,))
        pred_sha = str(rows[0][0]) if rows else _from_package_report(zip_path, sha)
        if pred_sha is None:
            raise KitError(
                f"zip sha256 {sha[:12]}... is unknown to {db.name}: package it with "
                "`show3d-kit package ... --db` (or keep the NAME.json package wrote beside it)",
                path=zip_path,
            )
        if not rows:
            db.execute(
                "INSERT INTO submissions (zip_sha256, predictions_sha256, zip_path, packaged_utc) "
                "VALUES (?, ?, ?, ?)",
                (sha, pred_sha, str(zip_path), now_utc()),
            )
        names = [
            str(r[0])
            for r in db.execute(
                "SELECT name FROM entries WHERE predictions_sha256 = ? ORDER BY recorded_utc",
                (pred_sha,),
            )
        ]
        if not names:
            raise KitError(
                "its predictions have no entry: record them first "
                "(`evaluate PRED --labels L --record NAME` or `leaderboard add`)",
                path=zip_path,
            )
        db.execute("DELETE FROM server_scores WHERE zip_sha256 = ?", (sha,))
        db.execute(
            "INSERT INTO server_scores (zip_sha256, mean_ade_mm, acc10_percent, recorded_utc) "
            "VALUES (?, ?, ?, ?)",
            (sha, float(mean_ade_mm), acc10_percent, now_utc()),
        )
    return sha, names
