"""strict_json: the kit writes no bare NaN or Infinity (issue 20)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import orjson
import pytest

from show3d_kit.atomic import write_json
from show3d_kit.errors import KitError
from show3d_kit.strict_json import dumps, finite_or_null


def test_finite_or_null_names_every_non_finite_value() -> None:
    doc = {"a": 1.5, "b": {"c": math.inf, "d": [0.0, -math.inf, math.nan]}, "e": None, "n": 3}
    out, paths = finite_or_null(doc)
    assert out == {"a": 1.5, "b": {"c": None, "d": [0.0, None, None]}, "e": None, "n": 3}
    assert paths == ["b.c", "b.d.1", "b.d.2"]
    assert doc["b"]["c"] == math.inf  # the input is left as it was


def test_dumps_refuses_non_finite_numbers_and_names_where(tmp_path: Path) -> None:
    with pytest.raises(KitError, match=r"non-finite number at x\.1"):
        dumps({"x": [1.0, math.nan]})
    out = tmp_path / "m.json"
    with pytest.raises(KitError, match=rf"{out}: .*non-finite number at y"):
        write_json(out, {"y": math.inf})
    assert not out.exists()  # nothing half-written
    write_json(out, {"y": 2.5, "z": None})
    assert orjson.loads(out.read_bytes()) == {"y": 2.5, "z": None}
    assert json.loads(out.read_text()) == {"y": 2.5, "z": None}
