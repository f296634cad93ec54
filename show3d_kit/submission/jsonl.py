"""Reading and writing the official JSON-lines rows: ``predictions.jsonl`` and ``labels.jsonl``.

FORMAT.md "Submission": one JSON object per line,
``{"sample_id": "<subject>/<scene>:<frame, 6 digits>", "left_to_object": [[x, y, z] x 21],
"right_to_object": [...]}``, world frame, millimetres, lines in any order. A
missing field or ``null`` is a hand without a value (not predicted / no target).
Reference labels (``labels.jsonl``) use the same rows.

Reading follows the official reader (one object per stripped line; no BOM;
other keys ignored) and refuses, besides, what it accepts quietly (NaN,
booleans or strings as numbers, a key twice): the rules are in
:mod:`show3d_kit.submission.jsonl_exact`, whose :func:`scan_rows` lists every
problem with its line. :func:`parse_rows` reads a file of one layout in bulk
(:mod:`show3d_kit.submission.jsonl_bulk`), else the common layouts line by
line (:mod:`show3d_kit.submission.jsonl_fast`), both with the exact reader's
results, and otherwise with the exact reader, raising its first problem.

Writing (:func:`format_rows`): orjson's shortest round-trip text of every
float64 (it reads back as the same float64), compact separators, ``null`` for
an absent hand; the same arrays always give the same bytes.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from show3d_kit.atomic import atomic_path
from show3d_kit.constants import FIELD_KEYS, HANDS
from show3d_kit.errors import KitError
from show3d_kit.submission.jsonl_exact import KEYS, scan_rows

__all__ = ["KEYS", "Rows", "format_rows", "parse_rows", "scan_rows", "write_rows"]


@dataclasses.dataclass(frozen=True)
class Rows:
    """Rows of a JSON-lines file: ids, fields (NaN where absent), presence, line numbers."""

    sample_ids: np.ndarray  # (N,) str
    fields_mm: dict[str, np.ndarray]  # hand -> (N, 21, 3) float64
    present: dict[str, np.ndarray]  # hand -> (N,) bool
    line_numbers: (
        np.ndarray | None
    )  # (N,) int64, 1-based; None from the bulk reader (no problem to report)

    def __len__(self) -> int:
        return int(self.sample_ids.shape[0])


def parse_rows(data: bytes, path: str | Path) -> Rows:
    """Parse a whole JSON-lines file; the first problem raises one :class:`KitError` naming its line."""
    from show3d_kit.submission.jsonl_bulk import bulk_rows
    from show3d_kit.submission.jsonl_fast import fast_rows

    if not data.strip():
        raise KitError("empty file: no JSON rows", path=path)
    got = bulk_rows(data)
    if got is None:
        got = fast_rows(data)
    if got is not None:
        return Rows(got[0], got[1], got[2], None)
    rows, problems, _ = scan_rows(data, path, max_problems=1)
    if problems:
        raise KitError(problems[0])
    return rows


def format_rows(
    sample_ids: Any, fields_mm: dict[str, np.ndarray], present: dict[str, np.ndarray]
) -> bytes:
    """JSON-lines bytes of the rows (module docstring). Refuses a non-finite value where present."""
    import orjson

    ids = [str(s) for s in np.asarray(sample_ids).tolist()]
    fields: dict[str, np.ndarray] = {}
    masks: dict[str, list[bool]] = {}
    for hand in HANDS:
        field = np.ascontiguousarray(fields_mm[hand], dtype=np.float64)
        mask = np.asarray(present[hand], dtype=bool)
        bad = mask & ~np.isfinite(field).all(axis=(1, 2))
        if bad.any():
            raise KitError(
                f"sample {ids[int(np.argmax(bad))]!r}: {FIELD_KEYS[hand]} is not finite; refusing to write"
            )
        fields[hand], masks[hand] = field, mask.tolist()
    kl, kr = (FIELD_KEYS[h] for h in HANDS)
    left, right = (fields[h] for h in HANDS)
    ml, mr = (masks[h] for h in HANDS)
    dumps, opt = orjson.dumps, orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_APPEND_NEWLINE
    out = [
        dumps(
            {"sample_id": sid, kl: left[i] if ml[i] else None, kr: right[i] if mr[i] else None},
            option=opt,
        )
        for i, sid in enumerate(ids)
    ]
    return b"".join(out)


def write_rows(
    path: str | Path,
    sample_ids: Any,
    fields_mm: dict[str, np.ndarray],
    present: dict[str, np.ndarray],
) -> None:
    """Write rows to a ``.jsonl`` file atomically."""
    data = format_rows(sample_ids, fields_mm, present)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
