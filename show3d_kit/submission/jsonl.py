"""The one reader (and writer) of the official JSON-lines rows: ``predictions.jsonl``, ``labels.jsonl``.

FORMAT.md "Submission": one JSON object per line,
``{"sample_id": "<subject>/<scene>:<frame, 6 digits>", "left_to_object": [[x, y, z] x 21],
"right_to_object": [...]}``, world frame, millimetres, lines in any order. A
missing field or ``null`` is a hand without a value (not predicted / no target).
Reference labels (``labels.jsonl``) use the same rows. ``evaluate``, ``validate``,
``ensemble``, ``package`` and ``compare`` all read rows here, through
:func:`scan_rows`, so they accept exactly the same lines.

Line rules, the official reader's (the starter kit opens the file as UTF-8
text, strips each line, skips an empty one and ``json.loads`` the rest as one
object): lines end at ``\\n``, ``\\r\\n`` or ``\\r``; each is stripped as
``str.strip`` does; what is left must be exactly one JSON object. So these are
refused as there: bytes that are not UTF-8, a UTF-8 byte-order mark, two
objects on one line, an object spread over several lines, a line that is not
an object, and every number JSON does not allow (``.5``, ``1.``, ``01``, ``+1``).

Each line is parsed by orjson, a strict JSON parser. Refused besides, where the
official reader takes them quietly (each message says so): ``NaN``,
``Infinity`` and numbers too large for a float64 (``1e309``; it would read
them as non-finite floats), booleans, strings or ``null`` where a number
belongs (read there as 1.0/0.0, converted, NaN), a key twice (the last wins
there), a field whose shape is not (21, 3), a row without a non-empty
``sample_id`` string, a ``sample_id`` twice. Keys other than the three are
ignored, as there, and counted (:attr:`Rows.ignored_keys`;
:func:`ignored_keys_warning` is the one warning line that names them).

Writing (:func:`format_rows`): orjson's shortest round-trip text of every
float64 (it reads back as the same float64), compact separators, ``null`` for
an absent hand; the same arrays always give the same bytes.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from show3d_kit.atomic import atomic_path
from show3d_kit.constants import FIELD_KEYS, HANDS, NUM_JOINTS
from show3d_kit.errors import KitError

KEYS: tuple[str, ...] = ("sample_id", *(FIELD_KEYS[h] for h in HANDS))
BOM = "\ufeff"
_KEY_LITERALS = tuple(f'"{k}"' for k in KEYS)
_FIELD_SHAPE = (NUM_JOINTS, 3)

__all__ = [
    "KEYS",
    "Rows",
    "format_rows",
    "ignored_keys_warning",
    "parse_rows",
    "scan_rows",
    "write_rows",
]


@dataclasses.dataclass(frozen=True)
class Rows:
    """The good rows of a JSON-lines file: ids, fields (NaN where absent), presence, line numbers."""

    sample_ids: np.ndarray  # (N,) str
    fields_mm: dict[str, np.ndarray]  # hand -> (N, 21, 3) float64
    present: dict[str, np.ndarray]  # hand -> (N,) bool
    line_numbers: np.ndarray  # (N,) int64, 1-based
    #: Keys not read: ``{key: (rows holding it, first line)}``, in the order first seen.
    ignored_keys: dict[str, tuple[int, int]] = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.sample_ids.shape[0])


# --------------------------------------------------------------------------
# why a line is refused (only ever run on a line that is refused, or suspect)
# --------------------------------------------------------------------------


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


def _why_not_strict(text: str, err: Exception) -> str:
    """Why orjson refused ``text``, told by the official reader's ``json.loads`` where it can."""
    if text.startswith(BOM):
        return (
            "starts with a UTF-8 byte-order mark (the official reader refuses it; save without BOM)"
        )
    try:
        json.loads(text, object_pairs_hook=_pairs_no_duplicates, parse_constant=_reject_constant)
    except (_Duplicate, _NonFinite) as why:
        return str(why)
    except RecursionError:
        return "is nested too deeply to be a row"
    except json.JSONDecodeError as why:
        if why.msg == "Extra data":
            return "holds more than one JSON value: one object per line (the official reader refuses it)"
        if why.pos >= len(text):
            return (
                f"ends before its JSON value does ({why.msg}); a row spread over several lines "
                "is refused by the official reader, which reads one object per line"
            )
        return (
            f"is not valid JSON ({why.msg} at column {why.colno}; the official reader refuses it)"
        )
    return (
        f"is not strict JSON ({err}): the official reader's json.loads would take it (a number "
        "too large for float64 as infinity, an unpaired surrogate as it is); refused"
    )


def _duplicate_key(text: str) -> str | None:
    """Why ``text`` (already parsed by orjson, which keeps a key's last value) holds a key twice."""
    try:
        json.loads(text, object_pairs_hook=_pairs_no_duplicates)
    except _Duplicate as why:
        return str(why)
    except (ValueError, RecursionError):
        return None
    return None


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
    if x is None:
        return "holds null where a number belongs (the official reader would read NaN; refused)"
    if not isinstance(x, (int, float)):
        return f"holds {json.dumps(x)[:40]}, expected numbers"
    try:
        if math.isfinite(float(x)):
            return None
    except OverflowError:
        pass
    return "holds a non-finite number"


def field_problem(value: Any) -> str | None:
    """Why ``value`` (a parsed field, not ``null``) is not a (21, 3) array of finite numbers, or None."""
    if not isinstance(value, list):
        return f"must be a (21, 3) array or null, got {type(value).__name__}"
    rows_ok = all(isinstance(r, list) for r in value)
    if rows_ok and value and all(len(r) == len(value[0]) for r in value):
        shape: tuple[int, ...] = (len(value), len(value[0]))
    else:
        shape = (len(value),)
    if shape != _FIELD_SHAPE:
        return f"has shape {shape}, expected ({NUM_JOINTS}, 3)"
    for r in value:
        for x in r:
            why = _number_problem(x)
            if why:
                return why
    return None


# --------------------------------------------------------------------------
# the reader
# --------------------------------------------------------------------------


def split_lines(data: bytes) -> list[bytes]:
    """Lines as the official reader's text mode sees them (``\\n``, ``\\r\\n``, ``\\r``)."""
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    return data.split(b"\n")


def _as_fields(values: list[Any]) -> np.ndarray | None:
    """``(M, 21, 3)`` float64 of parsed fields, or None when one is not a (21, 3) array of numbers.

    numpy reads nested lists of numbers as numbers, and anything else (a string,
    ``null``, a list of another length) as another dtype or shape; booleans,
    which it would take as numbers, are looked for before (:func:`scan_rows`).
    """
    if not values:
        return np.zeros((0, *_FIELD_SHAPE))
    try:
        arr = np.array(values)
    except (ValueError, TypeError, OverflowError):
        return None
    if arr.shape != (len(values), *_FIELD_SHAPE) or arr.dtype.kind not in "fiu":
        return None
    arr = arr.astype(np.float64, copy=False)
    return arr if np.isfinite(arr).all() else None


class _Scan:
    """What :func:`scan_rows` gathers: good rows, problems by line, ignored keys."""

    def __init__(self, path: str | Path):
        self.path = path
        self.problems: list[tuple[int, str]] = []
        self.ids: list[str] = []
        self.lines: list[int] = []
        self.values: dict[str, list[Any]] = {h: [] for h in HANDS}
        self.rows_of: dict[str, list[int]] = {h: [] for h in HANDS}
        self.seen: dict[str, int] = {}
        self.ignored: dict[str, list[int]] = {}

    def problem(self, lineno: int, msg: str) -> None:
        self.problems.append((lineno, msg))

    def add(self, lineno: int, text: str, obj: dict[str, Any]) -> None:
        extra = [k for k in obj if k not in KEYS] if len(obj) > 0 else []
        if "\\" in text or extra or any(text.count(k) > 1 for k in _KEY_LITERALS):
            # A key could be there twice (orjson keeps the last): ask the pairs.
            why = _duplicate_key(text)
            if why:
                self.problem(lineno, why)
                return
        sid = obj.get("sample_id")
        if type(sid) is not str or not sid:
            self.problem(lineno, "has no sample_id string")
            return
        if sid in self.seen:
            self.problem(lineno, f"duplicate sample_id {sid!r} (first on line {self.seen[sid]})")
            return
        check_each = "true" in text or "false" in text  # numpy would take a boolean as a number
        row = len(self.ids)
        got: list[tuple[str, Any]] = []
        for hand in HANDS:
            value = obj.get(FIELD_KEYS[hand])
            if value is None:
                continue
            why = field_problem(value) if check_each else None
            if why:
                self.problem(lineno, f"sample {sid!r}: {FIELD_KEYS[hand]} {why}")
                return
            got.append((hand, value))
        for k in extra:
            self.ignored.setdefault(k, [0, lineno])[0] += 1
        self.seen[sid] = lineno
        self.ids.append(sid)
        self.lines.append(lineno)
        for hand, value in got:
            self.values[hand].append(value)
            self.rows_of[hand].append(row)

    def fields(self) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
        """``(keep, fields, present)``: the good rows' arrays; a row with a bad field is dropped
        (its problem recorded)."""
        n = len(self.ids)
        keep = np.ones(n, dtype=bool)
        arrays: dict[str, np.ndarray] = {}
        for hand in HANDS:
            arr = _as_fields(self.values[hand])
            if arr is None:  # some field is not (21, 3) numbers: find which, line by line
                ok = []
                for value, row in zip(self.values[hand], self.rows_of[hand]):
                    why = field_problem(value)
                    if why:
                        keep[row] = False
                        self.problem(
                            self.lines[row], f"sample {self.ids[row]!r}: {FIELD_KEYS[hand]} {why}"
                        )
                    ok.append(why is None)
                good = [v for v, g in zip(self.values[hand], ok) if g]
                arr = np.full((len(ok), *_FIELD_SHAPE), np.nan)
                if good:
                    arr[np.asarray(ok)] = np.asarray(good, dtype=np.float64)
            arrays[hand] = arr
        fields: dict[str, np.ndarray] = {}
        present: dict[str, np.ndarray] = {}
        for hand in HANDS:
            rows = np.asarray(self.rows_of[hand], dtype=np.int64)
            field = np.full((n, *_FIELD_SHAPE), np.nan)
            field[rows] = arrays[hand]
            mask = np.zeros(n, dtype=bool)
            mask[rows] = True
            fields[hand] = field[keep]
            present[hand] = mask[keep]
        return keep, fields, present


def scan_rows(
    data: bytes, path: str | Path, *, max_problems: int | None = None
) -> tuple[Rows, list[str], list[str]]:
    """Read every line (module docstring); return ``(good rows, problems, warnings)``, one line
    each, problems in line order. ``max_problems`` stops reading lines once that many are found."""
    scan = _Scan(path)
    loads, decode_error = orjson.loads, orjson.JSONDecodeError
    for lineno, raw in enumerate(split_lines(data), 1):
        if max_problems is not None and len(scan.problems) >= max_problems:
            break
        try:
            text = raw.decode("utf-8").strip()
        except UnicodeDecodeError:
            scan.problem(lineno, "is not UTF-8 (the official reader refuses the file)")
            continue
        if not text:
            continue
        try:
            obj = loads(text)
        except decode_error as err:
            scan.problem(lineno, _why_not_strict(text, err))
            continue
        if type(obj) is not dict:
            scan.problem(lineno, f"must be a JSON object, got {type(obj).__name__}")
            continue
        scan.add(lineno, text, obj)
    keep, fields, present = scan.fields()
    problems = [
        str(KitError(msg, path=path, where=f"line {lineno}"))
        for lineno, msg in sorted(scan.problems, key=lambda p: p[0])
    ]
    if not scan.seen and not problems:
        problems.append(str(KitError("empty file: no JSON rows", path=path)))
    ignored = {k: (c, first) for k, (c, first) in scan.ignored.items()}
    rows = Rows(
        sample_ids=np.asarray(scan.ids, dtype=str)[keep],
        fields_mm=fields,
        present=present,
        line_numbers=np.asarray(scan.lines, dtype=np.int64)[keep],
        ignored_keys=ignored,
    )
    warning = ignored_keys_warning(ignored, path)
    return rows, problems, [warning] if warning else []


def parse_rows(data: bytes, path: str | Path) -> Rows:
    """The rows of a whole JSON-lines file; the first problem raises one :class:`KitError` naming its line."""
    rows, problems, _ = scan_rows(data, path, max_problems=1)
    if problems:
        raise KitError(problems[0])
    return rows


def ignored_keys_warning(ignored: dict[str, tuple[int, int]], path: str | Path) -> str | None:
    """One line naming and counting the keys not read, or None when every key was read."""
    if not ignored:
        return None
    parts = [
        f"{k!r} ({count} row{'s' if count != 1 else ''}, first on line {first})"
        for k, (count, first) in ignored.items()
    ]
    return str(
        KitError(
            f"{len(ignored)} unknown key{'s' if len(ignored) != 1 else ''} not read "
            f"(the official reader ignores them; rows hold {', '.join(KEYS)}): " + ", ".join(parts),
            path=path,
        )
    )


# --------------------------------------------------------------------------
# the writer
# --------------------------------------------------------------------------


def format_rows(
    sample_ids: Any, fields_mm: dict[str, np.ndarray], present: dict[str, np.ndarray]
) -> bytes:
    """JSON-lines bytes of the rows (module docstring). Refuses a non-finite value where present."""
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
