"""JSON that leaves the kit is strict JSON: never a bare ``NaN``, ``Infinity`` or ``-Infinity``.

Python's ``json.dumps`` writes non-finite floats as those tokens by default,
which no strict parser (orjson, the kit's own reader, most JSON libraries)
accepts. Two tools, one rule:

- :func:`dumps` (and :func:`show3d_kit.atomic.write_json`, which writes with it):
  ``json.dumps(..., allow_nan=False)``; a
  non-finite number is a :class:`~show3d_kit.errors.KitError` naming where it
  is, so a writer that forgot to say what a non-finite value means cannot
  write a file at all;
- :func:`finite_or_null`: for documents whose numbers may be non-finite
  legitimately (metrics of a prediction of ``1e308``, whose errors overflow to
  infinity, as the official evaluator's do), every non-finite float becomes
  ``null`` and its path is returned, so that the document can say which values
  were not finite (``evaluate`` writes them in ``non_finite_metrics``).
"""

from __future__ import annotations

import json
import math
from typing import Any

from show3d_kit.errors import KitError


def finite_or_null(doc: Any, prefix: str = "") -> tuple[Any, list[str]]:
    """A copy of ``doc`` (dicts, lists, tuples, scalars) with every non-finite float as ``None``,
    and the dotted paths of those values (``fields.left_to_object.ade_mm``, ``by_joint.3``)."""
    paths: list[str] = []

    def walk(value: Any, where: str) -> Any:
        if isinstance(value, float):
            if math.isfinite(value):
                return value
            paths.append(where)
            return None
        if isinstance(value, dict):
            return {k: walk(v, f"{where}.{k}" if where else str(k)) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [walk(v, f"{where}.{i}" if where else str(i)) for i, v in enumerate(value)]
        return value

    return walk(doc, prefix), paths


def dumps(
    doc: Any,
    *,
    indent: int | None = 2,
    sort_keys: bool = False,
    default: Any = None,
    separators: tuple[str, str] | None = None,
) -> str:
    """``json.dumps`` that refuses non-finite numbers with one line naming the first one's path."""
    try:
        return json.dumps(
            doc,
            indent=indent,
            sort_keys=sort_keys,
            default=default,
            separators=separators,
            allow_nan=False,
        )
    except ValueError as err:
        _, paths = finite_or_null(doc)
        where = f" at {paths[0]}" if paths else ""
        raise KitError(
            f"refusing to write JSON holding a non-finite number{where} ({err}); "
            "not valid JSON: write null and say why"
        ) from None
