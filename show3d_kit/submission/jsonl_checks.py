"""Why a line of the official JSON-lines rows is refused: the checks behind the one reader,
:mod:`show3d_kit.submission.jsonl` (its docstring has the line rules).

orjson refuses a line, or a row's quick check (``_Scan.add``) finds it suspect; these
say why, in the official reader's terms where it reads the line otherwise.
"""

from __future__ import annotations

import json
from typing import Any

from show3d_kit.constants import NUM_JOINTS

BOM = "\ufeff"
_FIELD_SHAPE = (NUM_JOINTS, 3)


class _Refused(ValueError):
    """A key twice or a non-finite constant: json.loads would take them, the kit does not."""


def _pairs_no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _Refused(
                f"key {k!r} appears twice (the official reader would keep the last one; refused)"
            )
        out[k] = v
    return out


def _reject_constant(name: str) -> float:
    raise _Refused(
        f"non-finite number {name}: not JSON (the official reader would accept it; refused)"
    )


def why_not_strict(text: str, err: Exception) -> str:
    """Why orjson refused ``text``, told by the official reader's ``json.loads`` where it can."""
    if text.startswith(BOM):
        return (
            "starts with a UTF-8 byte-order mark (the official reader refuses it; save without BOM)"
        )
    try:
        json.loads(text, object_pairs_hook=_pairs_no_duplicates, parse_constant=_reject_constant)
    except _Refused as why:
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


def why_duplicate_key(text: str) -> str | None:
    """Why ``text`` (already parsed by orjson, which keeps a key's last value) holds a key twice."""
    try:
        json.loads(text, object_pairs_hook=_pairs_no_duplicates)
    except _Refused as why:
        return str(why)
    except (ValueError, RecursionError):
        pass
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
    if isinstance(x, (int, float)):
        return None  # finite: orjson refuses NaN, Infinity and what overflows to them
    return f"holds {json.dumps(x)[:40]}, expected numbers"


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
