"""The one reader (and writer) of the official JSON-lines rows: ``predictions.jsonl``, ``labels.jsonl``.

docs/format.md "The submission": one JSON object per line,
``{"sample_id": "<subject>/<scene>:<frame, 6 digits>", "left_to_object": [[x, y, z] x 21],
"right_to_object": [...]}``, world frame, millimetres, lines in any order. A
missing field or ``null`` is a hand without a value (not predicted / no target).
Reference labels (``labels.jsonl``) use the same rows. ``evaluate``, ``validate``,
``ensemble``, ``package`` and ``compare`` all read them with :func:`scan_rows`.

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

Writing (:func:`format_rows`): orjson's shortest round-trip text of every float64
(it reads back the same), compact, ``null`` for an absent hand; same arrays, same bytes.
"""

from __future__ import annotations

import dataclasses
import gc
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from show3d_kit.atomic import atomic_path
from show3d_kit.constants import FIELD_KEYS, HANDS, NUM_JOINTS
from show3d_kit.errors import KitError
from show3d_kit.submission.jsonl_checks import field_problem, why_duplicate_key, why_not_strict

KEYS: tuple[str, ...] = ("sample_id", *(FIELD_KEYS[h] for h in HANDS))
_KEYSET = frozenset(KEYS)
_FIELD_NAMES = tuple(FIELD_KEYS[h] for h in HANDS)
_FIELD_SHAPE = (NUM_JOINTS, 3)
_LEFT, _RIGHT = _FIELD_NAMES
_ABSENT = object()  # a key not in the row
#: Bytes of the numbers and arrays of a row (none of them in ``"``, ``\\``, null, true, false).
_NUMBER_BYTES = b"0123456789.,-[] "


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


def split_lines(data: bytes) -> list[bytes]:
    """Lines as the official reader's text mode sees them (``\\n``, ``\\r\\n``, ``\\r``)."""
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    return data.split(b"\n")


def _as_fields(values: list[Any]) -> np.ndarray | None:
    """``(M, 21, 3)`` float64 of parsed fields, or None when one is not a (21, 3) array of numbers.

    A list of another length or depth, or an object, fails here; a string, a boolean or
    ``null`` where a number belongs, which numpy would convert, was looked for line by
    line before (``_Scan.add``).
    """
    if not values:
        return np.zeros((0, *_FIELD_SHAPE))
    joints, xyz = _FIELD_SHAPE
    try:
        # Every field 21 lists of 3, then their numbers read in one pass: a third less time
        # than np.array's discovery of the nesting (a list or null where a number belongs
        # fails the float conversion; every list's length is checked first, so the count
        # cannot come out right by accident).
        joint_lists = list(chain.from_iterable(values))
        if set(map(len, values)) != {joints} or set(map(len, joint_lists)) != {xyz}:
            return None
        count = len(joint_lists) * xyz
        flat = np.fromiter(chain.from_iterable(joint_lists), dtype=np.float64, count=count)
    except (ValueError, TypeError, OverflowError):
        return None
    arr = flat.reshape(len(values), *_FIELD_SHAPE)
    if not np.isfinite(arr).all():
        return None
    return arr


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
        self._left, self._right = (self.values[h] for h in HANDS)
        self._left_rows, self._right_rows = (self.rows_of[h] for h in HANDS)

    def problem(self, lineno: int, msg: str) -> None:
        self.problems.append((lineno, msg))

    def add(self, lineno: int, text: bytes, obj: dict[str, Any]) -> None:
        """Line ``lineno``, its UTF-8 ``text`` parsed as ``obj``."""
        get = obj.get
        left, right = get(_LEFT, _ABSENT), get(_RIGHT, _ABSENT)
        n = len(obj)
        plain = n == 3 and left is not _ABSENT and right is not _ABSENT  # the three keys
        extra = [] if plain else [k for k in obj if k not in _KEYSET]
        # Without a backslash every string is spelled out: a line with the quotes its keys and
        # sample_id need holds no key twice (orjson keeps the last) nor a string as a number;
        # with as many nulls as null hands, no null as a number; numpy would take a boolean as
        # a number. A line that may hold any of them is checked value by value. (These ASCII
        # bytes never occur inside another character's UTF-8 bytes.) The numbers' bytes are
        # dropped first: what is left is short, holds every one of those tokens the line
        # holds, and at most some more (made by the drop), which only make a line suspect.
        rest = text.translate(None, _NUMBER_BYTES)
        suspect = (
            b"\\" in rest
            or rest.count(b'"') != 2 * n + 2
            or rest.count(b"null") != (left is None) + (right is None)
            or b"true" in rest
            or b"false" in rest
        )
        if suspect:
            why = why_duplicate_key(text)
            if why:
                self.problem(lineno, why)
                return
        sid = get("sample_id")
        if type(sid) is not str or not sid:
            self.problem(lineno, "has no sample_id string")
            return
        seen = self.seen
        if sid in seen:
            self.problem(lineno, f"duplicate sample_id {sid!r} (first on line {seen[sid]})")
            return
        left = None if left is _ABSENT else left
        right = None if right is _ABSENT else right
        if suspect:
            for key, value in ((_LEFT, left), (_RIGHT, right)):
                why = None if value is None else field_problem(value)
                if why:
                    self.problem(lineno, f"sample {sid!r}: {key} {why}")
                    return
        for k in extra:
            self.ignored.setdefault(k, [0, lineno])[0] += 1
        row = len(self.ids)
        seen[sid] = lineno
        self.ids.append(sid)
        self.lines.append(lineno)
        if left is not None:
            self._left.append(left)
            self._left_rows.append(row)
        if right is not None:
            self._right.append(right)
            self._right_rows.append(row)

    def fields(self) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
        """``(keep, fields, present)``: the good rows' arrays; a row with a bad field is dropped
        (its problem recorded)."""
        n = len(self.ids)
        keep = np.ones(n, dtype=bool)
        fields: dict[str, np.ndarray] = {}
        present: dict[str, np.ndarray] = {}
        for hand in HANDS:
            rows = np.asarray(self.rows_of[hand], dtype=np.int64)
            arr = _as_fields(self.values[hand])
            if arr is None:  # some field is not (21, 3) numbers: find which, line by line
                arr = np.full((rows.size, *_FIELD_SHAPE), np.nan)
                for i, (value, row) in enumerate(zip(self.values[hand], rows.tolist())):
                    why = field_problem(value)
                    if why is None:
                        arr[i] = np.asarray(value, dtype=np.float64)
                        continue
                    keep[row] = False
                    where = f"sample {self.ids[row]!r}: {FIELD_KEYS[hand]} {why}"
                    self.problem(self.lines[row], where)
            present[hand] = np.zeros(n, dtype=bool)
            present[hand][rows] = True
            if rows.size == n:  # every row has this field, in row order: no copy
                fields[hand] = arr
                continue
            fields[hand] = np.full((n, *_FIELD_SHAPE), np.nan)
            fields[hand][rows] = arr
        if keep.all():
            return keep, fields, present
        return (
            keep,
            {h: f[keep] for h, f in fields.items()},
            {h: m[keep] for h, m in present.items()},
        )


def _slow_line(scan: _Scan, lineno: int, raw: bytes) -> tuple[Any, bytes | None]:
    """A line orjson refused as it is: decoded and stripped as the official reader does, then
    parsed again: ``(object, its text)``, or ``(None, None)`` when empty or refused (its
    problem recorded)."""
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        scan.problem(lineno, "is not UTF-8 (the official reader refuses the file)")
        return None, None
    if not text:
        return None, None
    try:
        return orjson.loads(text), text.encode("utf-8")
    except orjson.JSONDecodeError as err:
        scan.problem(lineno, why_not_strict(text, err))
        return None, None


def scan_rows(
    data: bytes, path: str | Path, *, max_problems: int | None = None
) -> tuple[Rows, list[str], list[str]]:
    """Read every line (module docstring); return ``(good rows, problems, warnings)``, one line
    each, problems in line order. ``max_problems`` stops reading lines once that many are found."""
    scan = _Scan(path)
    collecting = gc.isenabled()
    gc.disable()  # millions of new floats and lists, no cycle: 2.3 s, not 3.1 (20,042 rows)
    try:
        loads, decode_error = orjson.loads, orjson.JSONDecodeError
        for lineno, raw in enumerate(split_lines(data), 1):
            if max_problems is not None and len(scan.problems) >= max_problems:
                break
            try:  # orjson checks the UTF-8 and skips JSON's white space, which str.strip strips
                obj = loads(raw)
            except decode_error:  # a line as the official reader sees it, and why it fails
                obj, raw = _slow_line(scan, lineno, raw)
                if raw is None:
                    continue
            if type(obj) is not dict:
                scan.problem(lineno, f"must be a JSON object, got {type(obj).__name__}")
                continue
            scan.add(lineno, raw, obj)
    finally:
        if collecting:
            gc.enable()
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
