"""The exact per-line reader of JSON-lines rows: the official reader's rules, plus the kit's strictness.

The official starter kit reads ``predictions.jsonl`` and ``labels.jsonl`` as a
text file (UTF-8), line by line (``\\n``, ``\\r\\n`` and ``\\r`` end a line),
strips each line, skips an empty one and parses the rest with ``json.loads``
as one JSON object. So these are refused here as there:

- a UTF-8 byte-order mark (``json.loads`` refuses it);
- two objects on one line (``Extra data``);
- an object spread over several lines (each line alone is not JSON);
- a line that is not an object, a row without a non-empty ``sample_id`` string,
  a duplicate ``sample_id``, bytes that are not UTF-8.

Keys other than ``sample_id`` and the two fields are ignored, as there (a
warning names them). Where the official reader accepts something suspicious,
the kit refuses it and says so in the problem: ``NaN``/``Infinity`` (not JSON;
``json.loads`` takes them), booleans used as numbers (read there as 1.0/0.0),
strings used as numbers (converted there by numpy), a key that appears twice
(the last one wins there), and a field whose shape is not (21, 3).

:func:`scan_rows` collects **every** problem with its line number; it is what
``validate`` uses, and the authority the fast reader falls back to.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from show3d_kit.constants import FIELD_KEYS, HANDS, NUM_JOINTS
from show3d_kit.errors import KitError

KEYS: tuple[str, ...] = ("sample_id", *(FIELD_KEYS[h] for h in HANDS))
BOM = "\ufeff"


class _Duplicate(ValueError):
    pass


class _NonFinite(ValueError):
    pass


def _pairs_no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _Duplicate(
                f"key {k!r} appears twice (the official reader would keep the last one; refused)"
            )
        out[k] = v
    return out


def _reject_constant(name: str) -> float:
    raise _NonFinite(
        f"non-finite number {name}: not JSON (the official reader would accept it; refused)"
    )


def _number_problem(x: Any) -> str | None:
    if isinstance(x, bool):
        return (
            f"holds {json.dumps(x)} where a number belongs "
            f"(the official reader would read it as {float(x)}; refused)"
        )
    if isinstance(x, str):
        return (
            f"holds the string {json.dumps(x)[:40]} where a number belongs "
            "(the official reader would convert it; refused)"
        )
    if not isinstance(x, (int, float)):
        return f"holds {json.dumps(x)[:40]}, expected numbers"
    try:
        if math.isfinite(float(x)):
            return None
    except OverflowError:
        pass
    return "holds a non-finite number"


def field_problem(value: Any) -> str | None:
    """Why ``value`` is not a (21, 3) array of finite numbers, or None."""
    if not isinstance(value, list):
        return f"must be a (21, 3) array or null, got {type(value).__name__}"
    rows_ok = all(isinstance(r, list) for r in value)
    if rows_ok and value and all(len(r) == len(value[0]) for r in value):
        shape: tuple[int, ...] = (len(value), len(value[0]))
    else:
        shape = (len(value),)
    if shape != (NUM_JOINTS, 3):
        return f"has shape {shape}, expected ({NUM_JOINTS}, 3)"
    for r in value:
        for x in r:
            why = _number_problem(x)
            if why:
                return why
    return None


def split_lines(data: bytes) -> list[bytes]:
    """Lines as the official reader's text mode sees them (``\\n``, ``\\r\\n``, ``\\r``)."""
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    return data.split(b"\n")


def _load_line(text: str) -> dict[str, Any] | str:
    """The line's object, or why it is refused."""
    if text.startswith(BOM):
        return (
            "starts with a UTF-8 byte-order mark (the official reader refuses it; save without BOM)"
        )
    try:
        obj = json.loads(
            text, object_pairs_hook=_pairs_no_duplicates, parse_constant=_reject_constant
        )
    except (_Duplicate, _NonFinite) as err:
        return str(err)
    except RecursionError:
        return "is nested too deeply to be a row"
    except ValueError as err:
        if isinstance(err, json.JSONDecodeError) and err.msg == "Extra data":
            return "holds more than one JSON value: one object per line (the official reader refuses it)"
        return (
            f"is not one complete JSON object ({err}); a row spread over several lines "
            "is refused by the official reader, which reads one object per line"
        )
    if not isinstance(obj, dict):
        return f"must be a JSON object, got {type(obj).__name__}"
    return obj


class _Collector:
    """Good rows, problems and warnings of one file, as :func:`scan_rows` gathers them."""

    def __init__(self, path: str | Path):
        self.path = path
        self.problems: list[str] = []
        self.warnings: list[str] = []
        self.ids: list[str] = []
        self.lines: list[int] = []
        self.values: dict[str, list[list[Any] | None]] = {h: [] for h in HANDS}
        self.seen: dict[str, int] = {}
        self.ignored_keys: dict[str, int] = {}

    def problem(self, lineno: int, msg: str) -> None:
        self.problems.append(str(KitError(msg, path=self.path, where=f"line {lineno}")))

    def add(self, lineno: int, obj: dict[str, Any]) -> None:
        for k in obj:
            if k not in KEYS:
                self.ignored_keys.setdefault(k, lineno)
        sid = obj.get("sample_id")
        if not isinstance(sid, str) or not sid:
            self.problem(lineno, "has no sample_id string")
            return
        if sid in self.seen:
            self.problem(lineno, f"duplicate sample_id {sid!r} (first on line {self.seen[sid]})")
            return
        row: dict[str, list[Any] | None] = {}
        for hand in HANDS:
            value = obj.get(FIELD_KEYS[hand])
            why = None if value is None else field_problem(value)
            if why:
                self.problem(lineno, f"sample {sid!r}: {FIELD_KEYS[hand]} {why}")
                return
            row[hand] = value
        self.seen[sid] = lineno
        self.ids.append(sid)
        self.lines.append(lineno)
        for hand in HANDS:
            self.values[hand].append(row[hand])


def scan_rows(
    data: bytes, path: str | Path, *, max_problems: int | None = None
) -> tuple[Any, list[str], list[str]]:
    """Read line by line; return ``(good rows, every problem, warnings)`` (one line each)."""
    from show3d_kit.submission.jsonl import Rows

    col = _Collector(path)
    for lineno, raw in enumerate(split_lines(data), 1):
        if max_problems is not None and len(col.problems) >= max_problems:
            break
        try:
            text = raw.decode("utf-8").strip()
        except UnicodeDecodeError:
            col.problem(lineno, "is not UTF-8 (the official reader refuses the file)")
            continue
        if not text:
            continue
        obj = _load_line(text)
        if isinstance(obj, str):
            col.problem(lineno, obj)
        else:
            col.add(lineno, obj)
    if not col.seen and not col.problems:
        col.problems.append(str(KitError("empty file: no JSON rows", path=path)))
    for key, lineno in col.ignored_keys.items():
        col.warnings.append(
            str(
                KitError(
                    f"key {key!r} is not read (the official reader ignores it; "
                    f"expected {', '.join(KEYS)})",
                    path=path,
                    where=f"line {lineno}",
                )
            )
        )
    n = len(col.ids)
    fields = {h: np.full((n, NUM_JOINTS, 3), np.nan) for h in HANDS}
    present = {h: np.zeros(n, dtype=bool) for h in HANDS}
    for hand in HANDS:
        for i, v in enumerate(col.values[hand]):
            if v is not None:
                fields[hand][i] = np.asarray(v, dtype=np.float64)
                present[hand][i] = True
    ids = np.asarray(col.ids, dtype=str)
    rows = Rows(ids, fields, present, np.asarray(col.lines, dtype=np.int64))
    return rows, col.problems, col.warnings
