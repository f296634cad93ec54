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


#: Calls of ``json.dumps`` that write no file the kit hands on: the text of an error message
#: (a value quoted as it was read) and a one-line console summary.
NOT_OUTPUT = {
    "show3d_kit/submission/jsonl_checks.py",
    "show3d_kit/summary.py",
}


def test_every_json_writer_of_the_kit_is_strict() -> None:
    """No ``json.dump``/``json.dumps`` in the package that may write ``NaN`` or ``Infinity``:
    writers go through ``strict_json.dumps`` / ``atomic.write_json`` (or pass
    ``allow_nan=False``), so a non-finite number is an error to catch, never a bare token."""
    import ast

    root = Path(__file__).resolve().parents[1]
    loose = []
    for path in sorted((root / "show3d_kit").rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        if rel == "show3d_kit/strict_json.py" or rel in NOT_OUTPUT:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr in {"dump", "dumps"}
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "json"
                and not any(
                    k.arg == "allow_nan"
                    and isinstance(k.value, ast.Constant)
                    and k.value.value is False
                    for k in node.keywords
                )
            ):
                loose.append(f"{rel}:{node.lineno}")
    assert loose == []
    for rel in NOT_OUTPUT:  # the exemptions name real call sites
        assert "json.dumps(" in (root / rel).read_text(encoding="utf-8"), rel


@pytest.mark.train
def test_a_log_line_with_a_diverging_loss_is_strict_json() -> None:
    """log.jsonl: a NaN loss is null and named in ``non_finite``; the line parses strictly."""
    from show3d_kit.training.tracking import log_json_line

    text = log_json_line({"step": 3, "loss": math.nan, "grad_norm": math.inf, "lr_head": 1e-4})
    assert text.endswith("\n") and text.count("\n") == 1
    assert orjson.loads(text) == {
        "step": 3,
        "loss": None,
        "grad_norm": None,
        "lr_head": 1e-4,
        "non_finite": ["loss", "grad_norm"],
    }
    assert "non_finite" not in orjson.loads(log_json_line({"step": 1, "loss": 0.5}))
