"""Reading and writing the official JSON-lines rows: ``predictions.jsonl`` and ``labels.jsonl``.

FORMAT.md "Submission": one JSON object per line,
``{"sample_id": "<subject>/<scene>:<frame, 6 digits>", "left_to_object": [[x, y, z] x 21],
"right_to_object": [...]}``, world frame, millimetres, lines in any order. A
missing field or ``null`` is a hand without a value (not predicted / no target).
Reference labels (``labels.jsonl``) use the same rows.

Two readers share one set of rules:

- :func:`parse_rows` is the fast one: the whole file is parsed in bulk by
  pyarrow's JSON reader into flat arrays, then every rule is checked on those
  arrays at once (vectorised). It is what ``evaluate`` and ``read_any_predictions`` use.
- :func:`scan_rows` is the plain per-line reader (``json.loads`` a line at a
  time). It collects **every** problem with its line number; ``validate`` uses
  it, and :func:`parse_rows` falls back to it to name the line of the first
  problem when the bulk pass finds one.

Rules (both readers): UTF-8; blank lines are skipped; each non-blank line is a
JSON object with only the keys ``sample_id`` (a non-empty string),
``left_to_object`` and ``right_to_object``; a field is ``null``, absent, or a
(21, 3) array of finite numbers (``NaN``/``Infinity`` are not JSON and are
refused, although Python's ``json`` would accept them); ``sample_id`` values are
unique; at least one row.

Writing (:func:`format_rows`) prints every number with Python's ``repr``, the
shortest text that reads back as the same float64 (round trip).
"""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.json as pj

from show3d_kit.atomic import atomic_path
from show3d_kit.constants import FIELD_KEYS, HANDS, NUM_JOINTS
from show3d_kit.errors import KitError

KEYS: tuple[str, ...] = ("sample_id", *(FIELD_KEYS[h] for h in HANDS))
_LIST = pa.list_(pa.list_(pa.float64()))
_SCHEMA = pa.schema([("sample_id", pa.string()), *((FIELD_KEYS[h], _LIST) for h in HANDS)])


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


# --------------------------------------------------------------------------
# the plain per-line reader (every problem, with line numbers)
# --------------------------------------------------------------------------


class _Duplicate(ValueError):
    pass


def _pairs_no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _Duplicate(f"key {k!r} appears twice")
        out[k] = v
    return out


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name} (not valid JSON)")


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _field_problem(value: Any) -> str | None:
    """Why ``value`` is not a (21, 3) array of finite numbers, or None."""
    if not isinstance(value, list):
        return f"must be a (21, 3) array or null, got {type(value).__name__}"
    rows_ok = all(isinstance(r, list) for r in value)
    if rows_ok and all(len(r) == len(value[0]) for r in value) and value:
        shape: tuple[int, ...] = (len(value), len(value[0]))
    else:
        shape = (len(value),)
    if shape != (NUM_JOINTS, 3):
        return f"has shape {shape}, expected ({NUM_JOINTS}, 3)"
    for r in value:
        for x in r:
            if not _is_number(x):
                return f"holds {json.dumps(x)}, expected numbers"
    arr = np.asarray(value, dtype=np.float64)
    if not np.isfinite(arr).all():
        return "holds a non-finite number"
    return None


def scan_rows(
    data: bytes, path: str | Path, *, max_problems: int | None = None
) -> tuple[Rows, list[str]]:
    """Read line by line; return the good rows and **every** problem found (one line each)."""
    problems: list[str] = []
    ids: list[str] = []
    lines: list[int] = []
    vals: dict[str, list[np.ndarray | None]] = {h: [] for h in HANDS}
    seen: dict[str, int] = {}

    def problem(lineno: int, msg: str) -> None:
        problems.append(str(KitError(msg, path=path, where=f"line {lineno}")))

    for lineno, raw in enumerate(data.split(b"\n"), 1):
        if max_problems is not None and len(problems) >= max_problems:
            break
        if not raw.strip():
            continue
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            problem(lineno, "is not UTF-8")
            continue
        try:
            obj = json.loads(
                text, object_pairs_hook=_pairs_no_duplicates, parse_constant=_reject_constant
            )
        except _Duplicate as err:
            problem(lineno, str(err))
            continue
        except ValueError as err:
            msg = str(err)
            problem(lineno, msg if msg.startswith("non-finite") else f"is not valid JSON ({msg})")
            continue
        if not isinstance(obj, dict):
            problem(lineno, f"must be a JSON object, got {type(obj).__name__}")
            continue
        unknown = [k for k in obj if k not in KEYS]
        if unknown:
            problem(lineno, f"unknown key {unknown[0]!r} (expected {', '.join(KEYS)})")
            continue
        sid = obj.get("sample_id")
        if not isinstance(sid, str) or not sid:
            problem(lineno, "has no sample_id string")
            continue
        if sid in seen:
            problem(lineno, f"duplicate sample_id {sid!r} (first on line {seen[sid]})")
            continue
        bad = False
        row: dict[str, np.ndarray | None] = {}
        for hand in HANDS:
            value = obj.get(FIELD_KEYS[hand])
            if value is None:
                row[hand] = None
                continue
            why = _field_problem(value)
            if why:
                problem(lineno, f"sample {sid!r}: {FIELD_KEYS[hand]} {why}")
                bad = True
                break
            row[hand] = np.asarray(value, dtype=np.float64)
        if bad:
            continue
        seen[sid] = lineno
        ids.append(sid)
        lines.append(lineno)
        for hand in HANDS:
            vals[hand].append(row[hand])
    if not seen and not problems:
        problems.append(str(KitError("empty file: no JSON rows", path=path)))
    n = len(ids)
    fields = {h: np.full((n, NUM_JOINTS, 3), np.nan) for h in HANDS}
    present = {h: np.zeros(n, dtype=bool) for h in HANDS}
    for hand in HANDS:
        for i, v in enumerate(vals[hand]):
            if v is not None:
                fields[hand][i] = v
                present[hand][i] = True
    rows = Rows(np.asarray(ids, dtype=str), fields, present, np.asarray(lines, dtype=np.int64))
    return rows, problems


# --------------------------------------------------------------------------
# the fast bulk reader
# --------------------------------------------------------------------------


def _first_problem(data: bytes, path: str | Path, fallback: str) -> KitError:
    _, problems = scan_rows(data, path, max_problems=1)
    if problems:
        return KitError(problems[0])
    return KitError(fallback, path=path)


def _column_field(col: pa.ChunkedArray, n: int) -> tuple[np.ndarray, np.ndarray] | None:
    """``(field (N,21,3), present (N,))`` from a list<list<double>> column, or None if a rule fails."""
    arr = col.combine_chunks() if col.num_chunks != 1 else col.chunk(0)
    present = arr.is_valid().to_numpy(zero_copy_only=False)
    lengths = pc.list_value_length(arr).fill_null(0).to_numpy(zero_copy_only=False)
    if (lengths[present] != NUM_JOINTS).any():
        return None
    inner = arr.flatten()
    if inner.null_count:
        return None
    inner_len = pc.list_value_length(inner).to_numpy(zero_copy_only=False)
    if (inner_len != 3).any():
        return None
    values = inner.flatten()
    if values.null_count:
        return None
    flat = values.to_numpy(zero_copy_only=False)
    if not np.isfinite(flat).all():
        return None
    field = np.full((n, NUM_JOINTS, 3), np.nan)
    field[present] = flat.reshape(-1, NUM_JOINTS, 3)
    return field, present


def parse_rows(data: bytes, path: str | Path) -> Rows:
    """Parse a whole JSON-lines file in bulk; the first problem raises one :class:`KitError` naming its line."""
    if not data:
        raise KitError("empty file: no JSON rows", path=path)
    try:
        table = pj.read_json(
            io.BytesIO(data),
            read_options=pj.ReadOptions(block_size=1 << 23),
            parse_options=pj.ParseOptions(
                explicit_schema=_SCHEMA, unexpected_field_behavior="error"
            ),
        )
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as err:
        if not data.strip():
            raise KitError("empty file: no JSON rows", path=path) from None
        raise _first_problem(data, path, f"is not valid JSON lines ({err})") from None
    n = table.num_rows
    if n == 0:
        raise KitError("empty file: no JSON rows", path=path)
    sid_col = table.column("sample_id")
    if sid_col.null_count:
        raise _first_problem(data, path, "a row has no sample_id")
    try:
        ids = np.asarray(sid_col.to_pylist(), dtype=str)
    except UnicodeDecodeError:  # pyarrow leaves strings undecoded until here
        raise _first_problem(data, path, "is not UTF-8 text") from None
    fields: dict[str, np.ndarray] = {}
    present: dict[str, np.ndarray] = {}
    for hand in HANDS:
        got = _column_field(table.column(FIELD_KEYS[hand]), n)
        if got is None:
            raise _first_problem(
                data, path, f"a {FIELD_KEYS[hand]} value is not a (21, 3) array of finite numbers"
            )
        fields[hand], present[hand] = got
    if (np.strings.str_len(ids) == 0).any() or len(set(ids.tolist())) != n:
        raise _first_problem(data, path, "empty or duplicate sample_id")
    return Rows(ids, fields, present, None)


# --------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------


def format_rows(
    sample_ids: Any, fields_mm: dict[str, np.ndarray], present: dict[str, np.ndarray]
) -> bytes:
    """JSON-lines text of the rows (``null`` for an absent hand; numbers by ``repr``, round trip).

    Refuses a non-finite value where present: it is not valid JSON.
    """
    ids = [str(s) for s in np.asarray(sample_ids).tolist()]
    cols: dict[str, list[Any]] = {}
    for hand in HANDS:
        field = np.asarray(fields_mm[hand], dtype=np.float64)
        mask = np.asarray(present[hand], dtype=bool)
        bad = mask & ~np.isfinite(field).all(axis=(1, 2))
        if bad.any():
            raise KitError(
                f"sample {ids[int(np.argmax(bad))]!r}: {FIELD_KEYS[hand]} is not finite; refusing to write"
            )
        nested = field.tolist()
        cols[hand] = [repr(nested[i]) if m else "null" for i, m in enumerate(mask.tolist())]
    left, right = cols[HANDS[0]], cols[HANDS[1]]
    kl, kr = FIELD_KEYS[HANDS[0]], FIELD_KEYS[HANDS[1]]
    out = [
        f'{{"sample_id": {json.dumps(sid)}, "{kl}": {left[i]}, "{kr}": {right[i]}}}\n'
        for i, sid in enumerate(ids)
    ]
    return "".join(out).encode("utf-8")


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
