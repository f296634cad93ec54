"""The bulk reader: a file whose every row has the first row's layout, read without a Python loop.

A complete submission (every row with both hands, written by one writer) has
one layout on every line: the same keys in the same order, the same spacing,
63 numbers per field. This reader takes the first line as the template and
reads the whole file as one CSV table, in C:

1. every ``[`` and ``]`` becomes a comma, so each line splits into the same
   pieces as the template: gaps (empty or one space), numbers (with the
   template's spaces around them), constant pieces (keys, braces) and the
   piece holding the ``sample_id``;
2. pyarrow's CSV reader parses it with a type per column: gaps must stay
   empty (null type), numbers are float64 (correctly rounded, as ``float()``;
   the parser trims spaces around a number and refuses one inside it),
   constant pieces must equal the template's, the ``sample_id`` piece must have
   its prefix and suffix; a line with another number of pieces fails;
3. with the numbers deleted, the file must equal the template's skeleton
   with each row's ``sample_id`` put in: this checks every bracket, comma,
   space and quote, so each line is one JSON object of the template's shape
   (a number cannot hide in a gap: gaps are null columns; nor merge with
   another across a space: the parser refuses ``1 2``).

``None`` means "not this reader's case" (a ``null`` hand, mixed layouts, a
backslash, a ``\\r``, an odd first line, ...): the caller goes on with the
per-line fast reader and then the exact one. Non-finite values, duplicate
``sample_id`` values and a leading ``+`` also give ``None``; the number
spellings ``.5``, ``1.``, ``01`` are read by value here (see
:mod:`show3d_kit.submission.jsonl_fast`).
"""

from __future__ import annotations

import dataclasses
import io
from typing import Any

import numpy as np
import orjson

from show3d_kit.constants import FIELD_KEYS, HANDS, NUM_JOINTS
from show3d_kit.submission.jsonl_fast import column_values, lenient_plus

_NUMBER_CHARS = b"0123456789+-.eE"
_DELIMS = bytes.maketrans(b"[]", b",,")
_PER_FIELD = NUM_JOINTS * 3


@dataclasses.dataclass(frozen=True)
class _Template:
    kinds: list[str]  # per column: "gap", "number", "const", "sid"
    consts: dict[int, bytes]
    sid_column: int
    sid_prefix: bytes
    sid_suffix: bytes
    numbers: dict[str, list[int]]  # hand -> its 63 number columns
    skeleton_pre: bytes
    skeleton_post: bytes


def _is_number(piece: bytes) -> bool:
    piece = piece.strip(b" ")
    if not piece or piece.translate(None, _NUMBER_CHARS):
        return False
    try:
        float(piece)
    except ValueError:
        return False
    return True


def _template(line: bytes) -> _Template | None:
    try:
        obj: Any = orjson.loads(line)
    except orjson.JSONDecodeError:
        return None
    if not isinstance(obj, dict) or set(obj) != {"sample_id", *FIELD_KEYS.values()}:
        return None
    sid = obj["sample_id"]
    if not isinstance(sid, str) or not sid or any(obj[FIELD_KEYS[h]] is None for h in HANDS):
        return None
    quoted = orjson.dumps(sid)
    kinds: list[str] = []
    consts: dict[int, bytes] = {}
    numbers: dict[str, list[int]] = {h: [] for h in HANDS}
    keys = {f'"{FIELD_KEYS[h]}"'.encode(): h for h in HANDS}
    hand: str | None = None
    sid_at = (-1, b"", b"")
    for i, piece in enumerate(line.translate(_DELIMS).split(b",")):
        if not piece.strip(b" "):
            kinds.append("gap")
        elif _is_number(piece):
            if hand is None:
                return None
            kinds.append("number")
            numbers[hand].append(i)
        elif quoted in piece and sid_at[0] < 0:
            k = piece.index(quoted)
            kinds.append("sid")
            sid_at = (i, piece[: k + 1], piece[k + len(quoted) - 1 :])
        else:
            kinds.append("const")
            consts[i] = piece
            hand = next((h for k, h in keys.items() if k in piece), hand)
    skeleton = line.translate(None, _NUMBER_CHARS)
    sid_skeleton = quoted.translate(None, _NUMBER_CHARS)
    if sid_at[0] < 0 or skeleton.count(sid_skeleton) != 1:
        return None
    if any(len(numbers[h]) != _PER_FIELD for h in HANDS):
        return None
    pre, post = skeleton.split(sid_skeleton)
    return _Template(kinds, consts, sid_at[0], sid_at[1], sid_at[2], numbers, pre, post)


def _read_table(text: bytes, tpl: _Template) -> Any:
    import pyarrow as pa
    import pyarrow.csv as pcsv

    names = [f"c{i}" for i in range(len(tpl.kinds))]
    types = {
        "gap": pa.null(),
        "number": pa.float64(),
        "const": pa.string(),
        "sid": pa.string(),
    }
    try:
        return pcsv.read_csv(
            io.BytesIO(text),
            read_options=pcsv.ReadOptions(
                column_names=names, block_size=1 << 20, use_threads=False
            ),
            parse_options=pcsv.ParseOptions(quote_char=False, escape_char=False),
            convert_options=pcsv.ConvertOptions(
                column_types={n: types[k] for n, k in zip(names, tpl.kinds)},
                null_values=["", " "],
                strings_can_be_null=False,
            ),
        )
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError):
        return None


def _sample_ids(table: Any, tpl: _Template) -> list[str] | None:
    """The ``sample_id`` of each row, or None when a constant piece differs from the template's.

    Plain Python over the columns' lists: importing pyarrow.compute costs more (0.2 s).
    """
    for i, const in tpl.consts.items():
        if set(table.column(i).to_pylist()) != {const.decode()}:
            return None
    pre, post = tpl.sid_prefix.decode(), tpl.sid_suffix.decode()
    pieces = table.column(tpl.sid_column).to_pylist()
    if not all(p.startswith(pre) and p.endswith(post) for p in pieces):
        return None
    stop = len(post)
    return [p[len(pre) : len(p) - stop] for p in pieces]


def bulk_rows(
    data: bytes,
) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]] | None:
    """``(sample_ids, fields_mm, present)`` of ``data`` (module docstring), or None."""
    if b"\\" in data or b"\r" in data or data.startswith(b"\xef\xbb\xbf"):
        return None
    if not data.endswith(b"\n"):
        data += b"\n"
    tpl = _template(data[: data.find(b"\n")])
    if tpl is None:
        return None
    table = _read_table(data.translate(_DELIMS), tpl)
    if table is None or table.num_rows == 0:
        return None
    ids = _sample_ids(table, tpl)
    if ids is None or len(set(ids)) != len(ids):
        return None
    expected = b"".join(
        [
            tpl.skeleton_pre + orjson.dumps(s).translate(None, _NUMBER_CHARS) + tpl.skeleton_post
            for s in ids
        ]
    )
    if data.translate(None, _NUMBER_CHARS + b"\n") != expected:
        return None
    if lenient_plus(data):
        return None
    fields: dict[str, np.ndarray] = {}
    for hand in HANDS:
        if any(table.column(i).null_count for i in tpl.numbers[hand]):
            return None  # an empty slot: "[[, 1, 2], ...]"
        cols = [column_values(table.column(i)) for i in tpl.numbers[hand]]
        field = np.stack(cols, axis=1).reshape(-1, NUM_JOINTS, 3)
        if not np.isfinite(field).all():
            return None
        fields[hand] = field
    present = {h: np.ones(len(ids), dtype=bool) for h in HANDS}
    return np.asarray(ids, dtype=str), fields, present
