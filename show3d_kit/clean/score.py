"""``show3d-kit clean-score``: the rejected set against a synthetic mirror's truth file.

The truth file (``synth_truth.json``, written by ``show3d-kit synth``; no other
stage reads it) lists the inconsistencies the mirror planted:
``{"inconsistencies": [{"sample_id", "subject_id", "scene_id", "frame_index",
"scope": "left"|"right"|"frame", "kind"}]}``.

A truth entry is found, and a rejected row is matched, when both share the
``sample_id`` and either the same scope or one of the two scopes is ``frame``.
Precision is matched rejected rows / rejected rows; recall is found truth entries /
truth entries, counting only entries whose frame is in the raw manifest when one
is given.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from show3d_kit.clean.arrays import FRAME, SCOPES
from show3d_kit.constants import HANDS
from show3d_kit.data.official_mirror import load_json
from show3d_kit.data.schema import label_column, read_manifest
from show3d_kit.errors import KitError

TRUTH_KEYS = ("sample_id", "scope", "kind")


@dataclass(frozen=True)
class CleanScore:
    precision: float
    recall: float
    rejected_rows: int
    matched_rows: int
    truth_entries: int
    found_entries: int
    per_kind: dict[str, dict[str, float]] = field(default_factory=dict)
    per_reason: dict[str, dict[str, float]] = field(default_factory=dict)
    not_in_raw: int = 0
    without_target: int = 0

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def read_truth(path: str | Path) -> list[dict[str, Any]]:
    """The truth entries, each checked for its keys and scope."""
    path = Path(path)
    doc = load_json(path, "truth file")
    entries = doc.get("inconsistencies") if isinstance(doc, dict) else None
    if not isinstance(entries, list):
        raise KitError('expected an object with an "inconsistencies" list', path=path)
    for k, e in enumerate(entries):
        if not isinstance(e, dict) or any(key not in e for key in TRUTH_KEYS):
            raise KitError(f"entry {k}: expected keys {', '.join(TRUTH_KEYS)}", path=path)
        if e["scope"] not in SCOPES:
            raise KitError(
                f"entry {k}: scope {e['scope']!r} is not one of {', '.join(SCOPES)}", path=path
            )
    return entries


def _matches(scope_a: str, scope_b: str) -> bool:
    return scope_a == scope_b or FRAME in (scope_a, scope_b)


def score_rejected(
    rejected_path: str | Path, truth_path: str | Path, raw_path: str | Path | None = None
) -> CleanScore:
    """Precision and recall of ``rejected_path`` against ``truth_path`` (overall, per kind, per reason)."""
    rejected = read_manifest(rejected_path, "rejected")
    truth = read_truth(truth_path)
    not_in_raw = 0
    without_target = 0
    if raw_path is not None:
        raw = read_manifest(raw_path, "raw")
        in_raw = set(raw["sample_id"].astype(str))
        has_target: dict[str, dict[str, bool]] = {}
        for hand in HANDS:
            has_target[hand] = dict(
                zip(raw["sample_id"].astype(str), raw[label_column(hand)].notna())
            )
        kept = []
        for e in truth:
            if e["sample_id"] not in in_raw:
                not_in_raw += 1
                continue
            hands = HANDS if e["scope"] == FRAME else (e["scope"],)
            if not any(has_target[h][e["sample_id"]] for h in hands):
                without_target += 1
            kept.append(e)
        truth = kept

    truth_by_sample: dict[str, list[int]] = defaultdict(list)
    for k, e in enumerate(truth):
        truth_by_sample[e["sample_id"]].append(k)
    found = np.zeros(len(truth), dtype=bool)
    matched = np.zeros(len(rejected), dtype=bool)
    ids = rejected["sample_id"].astype(str).to_numpy()
    scopes = rejected["reject_scope"].astype(str).to_numpy()
    for r, (sid, scope) in enumerate(zip(ids, scopes)):
        for k in truth_by_sample.get(sid, []):
            if _matches(scope, truth[k]["scope"]):
                matched[r] = True
                found[k] = True

    per_kind: dict[str, dict[str, float]] = {}
    kinds = pd.Series([e["kind"] for e in truth], dtype=object)
    for kind in sorted(set(kinds)):
        m = (kinds == kind).to_numpy()
        per_kind[kind] = {
            "entries": int(m.sum()),
            "found": int(found[m].sum()),
            "recall": float(found[m].mean()),
        }
    per_reason: dict[str, dict[str, float]] = {}
    reasons = [sorted({c.split(":", 1)[-1] for c in rs}) for rs in rejected["reject_reasons"]]
    for reason in sorted({r for rs in reasons for r in rs}):
        m = np.array([reason in rs for rs in reasons])
        per_reason[reason] = {
            "rows": int(m.sum()),
            "matched": int(matched[m].sum()),
            "precision": float(matched[m].mean()),
        }
    return CleanScore(
        precision=float(matched.mean()) if len(matched) else 1.0,
        recall=float(found.mean()) if len(found) else 1.0,
        rejected_rows=int(len(matched)),
        matched_rows=int(matched.sum()),
        truth_entries=int(len(found)),
        found_entries=int(found.sum()),
        per_kind=per_kind,
        per_reason=per_reason,
        not_in_raw=not_in_raw,
        without_target=without_target,
    )


def format_score(score: CleanScore) -> str:
    """Both numbers, then recall per kind and precision per reason code."""
    lines = [
        f"precision {score.precision:.4f}  ({score.matched_rows}/{score.rejected_rows} rejected rows match the truth)",
        f"recall    {score.recall:.4f}  ({score.found_entries}/{score.truth_entries} truth entries found)",
    ]
    if score.not_in_raw or score.without_target:
        lines.append(
            f"(truth entries not in the raw manifest, not counted: {score.not_in_raw}; "
            f"counted but without a target to reject: {score.without_target})"
        )
    lines += ["", f"{'kind':<28}{'entries':>8}{'found':>8}{'recall':>8}"]
    for kind, c in score.per_kind.items():
        lines.append(f"{kind:<28}{c['entries']:>8}{c['found']:>8}{c['recall']:>8.3f}")
    lines += ["", f"{'reason':<28}{'rows':>8}{'matched':>8}{'prec.':>8}"]
    for reason, c in score.per_reason.items():
        lines.append(f"{reason:<28}{c['rows']:>8}{c['matched']:>8}{c['precision']:>8.3f}")
    return "\n".join(lines)
