"""The fast reader of JSON-lines rows: exact results for the common layouts, or None.

A 20,042-row ``predictions.jsonl`` holds 2.5 million numbers; a JSON parser
spends most of its time making a Python float of each. This reader never does:

1. each line's two fields are cut out as byte spans; the rest of the line
   (``sample_id``, ``null``\\ s, braces, with each field replaced by ``[]``) is
   parsed by orjson, which checks it is one JSON object (UTF-8, no ``NaN``);
2. each field span must have exactly the bracket, comma and space layout of a
   (21, 3) array as ``repr``/``json.dumps`` (``[[x, y, z], ...]``) or orjson
   (``[[x,y,z],...]``) write it, with only number characters in between;
3. all numbers are then parsed at once by pyarrow's CSV reader (correctly
   rounded float64, as ``float()``), one number a line: every bracket, comma
   and space becomes a line break, so a number cannot merge with another, and
   the count must be 63 per field.

Anything else returns ``None`` and the caller reads the file with the exact
per-line reader (:mod:`show3d_kit.submission.jsonl_exact`), which is the
authority: it names the line of a problem, and reads every layout the official
reader reads. So this reader never accepts what the exact one refuses: a
duplicate key (each key literal must occur once on its line, and a file with a
backslash, whose strings could spell a key in escapes, is left to the exact
reader), a key other than the three (ignored there, with a warning), a
boolean or string where a number belongs, a non-finite number, a duplicate
``sample_id``.

One difference is left on purpose, for speed: the CSV parser also reads the
number spellings ``.5``, ``1.`` and ``01`` (JSON refuses them; their value is
unambiguous, and no JSON writer produces them), so ``evaluate`` scores such a
file; ``validate`` reads with the exact reader and refuses it. A leading
``+`` (``+1``) is looked for and sent to the exact reader.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import orjson

from show3d_kit.constants import FIELD_KEYS, HANDS, NUM_JOINTS

_NUMBER_CHARS = b"0123456789+-.eE"
_KEY_SAMPLE = b'"sample_id"'
_FIELD_KEYS = tuple((h, f'"{FIELD_KEYS[h]}"'.encode()) for h in HANDS)
_KNOWN = frozenset(["sample_id", *FIELD_KEYS.values()])


def _skeleton(sep: bytes) -> bytes:
    inner = b"[" + sep.join([b""] * 3) + b"]"
    return b"[" + sep.join([inner] * NUM_JOINTS) + b"]"


#: The layouts of a (21, 3) array with its numbers deleted: repr / json.dumps, and orjson.
SKELETONS = frozenset([_skeleton(b", "), _skeleton(b",")])
#: What may follow a field's key: ``": "`` or ``":"`` (other spacing goes to the exact reader).
_COLONS = (b": ", b":")


def _field_span(line: bytes, key: bytes) -> tuple[int, int] | None | bool:
    """``(start, end)`` of the key's array value; ``True`` if its value is ``null``;
    ``None`` when the key is absent; ``False`` when the reader must give up."""
    k = line.find(key)
    if k < 0:
        return None
    i = k + len(key)
    if line.find(key, i) >= 0:
        return False
    for colon in _COLONS:
        if line.startswith(colon, i):
            i += len(colon)
            break
    else:
        return False
    if line.startswith(b"null", i):
        return True
    if not line.startswith(b"[[", i):
        return False
    end = line.find(b"]]", i)
    if end < 0:
        return False
    return i, end + 2


def _parse_line(line: bytes, spans: dict[str, list[bytes]]) -> tuple[str, dict[str, bool]] | None:
    """``(sample_id, present per hand)`` of one line, its field spans appended to ``spans``."""
    k = line.find(_KEY_SAMPLE)
    if k < 0 or line.find(_KEY_SAMPLE, k + 1) >= 0:
        return None
    cuts: list[tuple[int, int, str]] = []
    present: dict[str, bool] = {}
    for hand, key in _FIELD_KEYS:
        span = _field_span(line, key)
        if span is False:
            return None
        present[hand] = isinstance(span, tuple)
        if isinstance(span, tuple):
            cuts.append((span[0], span[1], hand))
    cuts.sort()
    pieces: list[bytes] = []
    last = 0
    for start, end, hand in cuts:
        field = line[start:end]
        if field.translate(None, _NUMBER_CHARS) not in SKELETONS:
            return None
        spans[hand].append(field)
        pieces += [line[last:start], b"[]"]
        last = end
    pieces.append(line[last:])
    try:
        obj: Any = orjson.loads(b"".join(pieces))
    except orjson.JSONDecodeError:
        return None
    if not isinstance(obj, dict) or not _KNOWN.issuperset(obj):
        return None
    sid = obj.get("sample_id")
    if not isinstance(sid, str) or not sid:
        return None
    for hand in HANDS:
        value = obj.get(FIELD_KEYS[hand])
        if value != ([] if present[hand] else None):
            return None
    return sid, present


def lenient_plus(blob: bytes) -> bool:
    """True when a ``+`` stands elsewhere than after an exponent's ``e`` (``+1``: JSON refuses it)."""
    return b"+" in blob and blob.count(b"+") != blob.count(b"e+") + blob.count(b"E+")


#: Every character of a field that is not part of a number becomes a line break,
#: so that a number can never merge with a neighbour across a bracket or a space.
_TOKENS = bytes.maketrans(b"[], ", b"\n\n\n\n")


_PER_FIELD = NUM_JOINTS * 3


def _parse_numbers(blob: bytes, count: int) -> np.ndarray | None:
    """``(count, 63)`` float64 numbers of ``blob`` (one number a line, blank lines skipped), or None."""
    if count == 0:
        return np.zeros((0, _PER_FIELD))
    import pyarrow as pa
    import pyarrow.csv as pcsv

    try:
        table = pcsv.read_csv(
            io.BytesIO(blob),
            read_options=pcsv.ReadOptions(
                column_names=["x"], block_size=1 << 20, use_threads=False
            ),
            parse_options=pcsv.ParseOptions(quote_char=False, escape_char=False),
            convert_options=pcsv.ConvertOptions(
                column_types={"x": pa.float64()},
                null_values=[],
                quoted_strings_can_be_null=False,
            ),
        )
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None
    col = table.column("x")
    if table.num_rows != count * _PER_FIELD or col.null_count:
        return None
    values = column_values(col).reshape(count, _PER_FIELD)
    if not np.isfinite(values).all():
        return None
    return values


def column_values(col: Any) -> np.ndarray:
    """A float64 column without nulls as numpy, read from its buffers (pyarrow's
    ``to_numpy`` imports pandas, half a second of every ``evaluate``)."""
    parts = [
        np.frombuffer(ch.buffers()[1], dtype=np.float64)[ch.offset : ch.offset + len(ch)]
        for ch in col.chunks
    ]
    return np.concatenate(parts) if parts else np.zeros(0)


def fast_rows(
    data: bytes,
) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]] | None:
    """``(sample_ids, fields_mm, present)`` of ``data``, or None when the exact reader must read it."""
    if b"\\" in data or data.startswith(b"\xef\xbb\xbf"):
        return None
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n")
        if b"\r" in data:
            return None
    ids: list[str] = []
    present: dict[str, list[bool]] = {h: [] for h in HANDS}
    spans: dict[str, list[bytes]] = {h: [] for h in HANDS}
    for raw in data.split(b"\n"):
        line = raw.strip()
        if not line:
            continue
        got = _parse_line(line, spans)
        if got is None:
            return None
        ids.append(got[0])
        for hand in HANDS:
            present[hand].append(got[1][hand])
    if not ids or len(set(ids)) != len(ids):
        return None
    blob = b"\n".join(s for h in HANDS for s in spans[h]).translate(_TOKENS)
    if lenient_plus(blob):
        return None
    values = _parse_numbers(blob, sum(len(spans[h]) for h in HANDS))
    if values is None:
        return None
    return _assemble(ids, present, spans, values)


def _assemble(
    ids: list[str],
    present: dict[str, list[bool]],
    spans: dict[str, list[bytes]],
    values: np.ndarray,
) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    n = len(ids)
    fields: dict[str, np.ndarray] = {}
    masks: dict[str, np.ndarray] = {}
    offset = 0
    for hand in HANDS:
        mask = np.asarray(present[hand], dtype=bool)
        k = len(spans[hand])
        field = np.full((n, NUM_JOINTS, 3), np.nan)
        field[mask] = values[offset : offset + k].reshape(k, NUM_JOINTS, 3)
        offset += k
        fields[hand] = field
        masks[hand] = mask
    return np.asarray(ids, dtype=str), fields, masks
