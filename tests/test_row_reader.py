"""One reader of the official rows: ``evaluate`` and ``validate`` accept and refuse the same lines,
and both agree with the official-like reader (tests/official_reference.py) except where the kit
refuses, on purpose and saying so, what the official reader takes quietly (issue 19)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import orjson
import pytest
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.errors import KitError
from show3d_kit.submission.jsonl import format_rows, parse_rows, scan_rows
from tests.official_reference import KEYS, official_like

IDS = [f"AAA001/mug_drinking_0a1b:{12 * k:06d}" for k in range(3)]
FIRST = 12.5  # the first number of the first row, the one a case rewrites


def _row(sid: str, value: float = 3.25) -> dict:
    return {
        "sample_id": sid,
        **{k: [[value, value + 1, value + 2] for _ in range(21)] for k in KEYS},
    }


def _lines() -> list[str]:
    rows = [_row(s) for s in IDS]
    rows[0][KEYS[0]][0][0] = FIRST
    return [json.dumps(r) for r in rows]


def _first_number(text: str) -> str:
    """The lines with the first row's first number written as ``text``."""
    lines = _lines()
    lines[0] = lines[0].replace(str(FIRST), text, 1)
    return "\n".join(lines) + "\n"


def _joints(count: int) -> str:
    lines = _lines()
    row = json.loads(lines[0])
    row[KEYS[0]] = (row[KEYS[0]] * 2)[:count]
    lines[0] = json.dumps(row)
    return "\n".join(lines) + "\n"


def _numbers(extra: int) -> str:
    """The first joint of the first row with one number fewer (-1) or one more (+1): 62 or 64."""
    lines = _lines()
    row = json.loads(lines[0])
    joint = row[KEYS[0]][0]
    row[KEYS[0]][0] = joint[:2] if extra < 0 else [*joint, 1.0]
    lines[0] = json.dumps(row)
    return "\n".join(lines) + "\n"


def _numbers_moved() -> str:
    """The first row's first joint with 2 numbers and its second with 4: 63 in all."""
    lines = _lines()
    row = json.loads(lines[0])
    a, b = row[KEYS[0]][:2]
    row[KEYS[0]][:2] = [a[:2], [*b, a[2]]]
    lines[0] = json.dumps(row)
    return "\n".join(lines) + "\n"


def _joined(sep: str) -> str:
    lines = _lines()
    return sep.join(lines[:2]) + "\n" + lines[2] + "\n"


GOOD = "\n".join(_lines()) + "\n"

#: name -> (file text, official reader accepts, kit accepts)
CASES: dict[str, tuple[str, bool, bool]] = {
    "good": (GOOD, True, True),
    ".5": (_first_number(".5"), False, False),
    "1.": (_first_number("1."), False, False),
    "01": (_first_number("01"), False, False),
    "+1": (_first_number("+1"), False, False),
    "1e308": (_first_number("1e308"), True, True),
    "-0.0": (_first_number("-0.0"), True, True),
    "1E-5": (_first_number("1E-5"), True, True),
    "integer 7": (_first_number("7"), True, True),
    "NaN": (_first_number("NaN"), True, False),
    "Infinity": (_first_number("Infinity"), True, False),
    "-Infinity": (_first_number("-Infinity"), True, False),
    "1e309 (overflows)": (_first_number("1e309"), True, False),
    "true": (_first_number("true"), True, False),
    "string": (_first_number('"12.5"'), True, False),
    "null number": (_first_number("null"), True, False),
    "object as a number": (_first_number("{}"), False, False),
    "list as a number": (_first_number("[12.5]"), False, False),
    "BOM": ("\ufeff" + GOOD, False, False),
    "two rows on one line": (_joined(" "), False, False),
    "row over two lines": (GOOD.replace(f', "{KEYS[1]}"', f',\n"{KEYS[1]}"', 1), False, False),
    "62 numbers": (_numbers(-1), False, False),
    "64 numbers": (_numbers(+1), False, False),
    "2 and 4 numbers (63 in all)": (_numbers_moved(), False, False),
    "20 joints": (_joints(20), False, False),
    "22 joints": (_joints(22), False, False),
    "key twice": (GOOD.replace(f'"{KEYS[1]}"', f'"{KEYS[0]}"', 1), True, False),
    "key twice, escaped": (
        GOOD.replace(f'"{KEYS[1]}"', '"left_to_objec\\u0074"', 1),
        True,
        False,
    ),
    "not an object": ("[1, 2]\n" + GOOD, False, False),
    "sample_id twice": (GOOD + _lines()[0] + "\n", False, False),
    "CRLF and blank lines": (GOOD.replace("\n", "\r\n\r\n"), True, True),
    "CR only": (GOOD.replace("\n", "\r"), True, True),
    "no final newline": (GOOD.rstrip("\n"), True, True),
    "tabs and NBSP around (str.strip)": (
        "\n".join(f"\t\u00a0{s}\x1f " for s in _lines()) + "\n",
        True,
        True,
    ),
    "an unknown key": (GOOD.replace("{", '{"confidence": [true, "x"], ', 1), True, True),
    "an unknown key, null": (GOOD.replace("{", '{"note": null, ', 1), True, True),
    "null hand": (GOOD.replace(f'"{KEYS[1]}": [[', f'"{KEYS[1]}": null, "x": [[', 1), True, True),
}


def _official_accepts(pred: Path, labels: Path) -> bool:
    try:
        with np.errstate(over="ignore"):
            official_like(labels, pred)
    except (ValueError, TypeError, UnicodeDecodeError):
        return False
    return True


def _manifest(tmp: Path) -> Path:
    path = tmp / "manifest.jsonl"
    rows = [
        {
            "sample_id": s,
            "subject_id": s.split("/")[0],
            "scene_id": s.split("/")[1].split(":")[0],
            "frame_index": int(s.rsplit(":")[1]),
            "object_alias": "mug",
        }
        for s in IDS
    ]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


@pytest.mark.parametrize("name", list(CASES))
def test_evaluate_validate_and_the_official_reader_agree(tmp_path: Path, name: str) -> None:
    text, official_ok, kit_ok = CASES[name]
    labels = tmp_path / "labels.jsonl"
    labels.write_text("\n".join(json.dumps(_row(s, 1.0)) for s in IDS) + "\n")
    pred = tmp_path / "predictions.jsonl"
    pred.write_bytes(text.encode("utf-8"))
    assert _official_accepts(pred, labels) == official_ok, name
    runner = CliRunner()
    ev = runner.invoke(cli, ["evaluate", str(pred), "--labels", str(labels), "--by", "none"])
    va = runner.invoke(
        cli, ["validate", str(pred), "--manifest", str(_manifest(tmp_path)), "--allow-incomplete"]
    )
    assert "Traceback" not in ev.output + va.output
    assert (ev.exit_code == 0) == kit_ok, (name, ev.output)
    assert ev.exit_code in (0, 2), ev.output
    assert (va.exit_code == 0) == kit_ok, (name, va.output)
    assert va.exit_code in (0, 1), va.output
    if not kit_ok:  # refused by both with a line that names the file and the line
        assert f"{pred}: line " in ev.output or "empty file" in ev.output, ev.output
        assert f"{pred}: line " in va.output, va.output
    if official_ok and not kit_ok:  # a kit refusal must say the official reader takes it
        assert "official reader" in ev.output and "refused" in ev.output.lower(), ev.output


def test_the_first_problem_is_the_earliest_line_and_validate_lists_all() -> None:
    lines = _lines()
    bad_shape = json.loads(lines[0])
    bad_shape[KEYS[1]] = bad_shape[KEYS[1]][:20]
    text = "\n".join([json.dumps(bad_shape), lines[1], lines[2].replace("[[", "[[.5, ", 1)])
    _, problems, _ = scan_rows(text.encode(), "x")
    assert [p.split(": ")[1] for p in problems] == ["line 1", "line 3"]
    with pytest.raises(KitError, match=r"x: line 1: .*shape \(20, 3\)"):
        parse_rows(text.encode(), "x")


def test_rows_read_back_exactly_as_written() -> None:
    rng = np.random.default_rng(4)
    n = 40
    ids = np.asarray([f"AAA001/mug_x_00:{k:06d}" for k in range(n)])
    fields = {
        h: rng.normal(0, 80, (n, 21, 3)) * 10.0 ** rng.integers(-300, 300, (n, 21, 3))
        for h in ("left", "right")
    }
    present = {"left": rng.random(n) < 0.7, "right": np.ones(n, bool)}
    fields["left"][0, 0, 0] = -0.0
    for data in (
        format_rows(ids, fields, present),
        "".join(  # the official writer's layout: json.dumps, sorted keys
            json.dumps(
                {
                    "sample_id": s,
                    KEYS[0]: fields["left"][i].tolist() if present["left"][i] else None,
                    KEYS[1]: fields["right"][i].tolist(),
                },
                sort_keys=True,
            )
            + "\n"
            for i, s in enumerate(ids.tolist())
        ).encode(),
    ):
        rows = parse_rows(data, "x")
        assert rows.sample_ids.tolist() == ids.tolist()
        for h in ("left", "right"):
            assert (rows.present[h] == present[h]).all()
            got, want = rows.fields_mm[h][present[h]], fields[h][present[h]]
            assert got.tobytes() == want.tobytes()  # bit for bit, -0.0 included
            assert np.isnan(rows.fields_mm[h][~present[h]]).all()


def test_unknown_keys_are_named_and_counted_once(tmp_path: Path) -> None:
    lines = [s.replace("{", '{"confidence": 0.5, ', 1) for s in _lines()]
    lines[2] = lines[2].replace("{", '{"model": "a", ', 1)
    pred = tmp_path / "predictions.jsonl"
    pred.write_text("\n".join(lines) + "\n")
    labels = tmp_path / "labels.jsonl"
    labels.write_text("\n".join(json.dumps(_row(s, 1.0)) for s in IDS) + "\n")
    out = tmp_path / "m.json"
    r = CliRunner().invoke(
        cli, ["evaluate", str(pred), "--labels", str(labels), "--by", "none", "--json", str(out)]
    )
    assert r.exit_code == 0, r.output
    warnings = [line for line in r.output.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1, r.output
    assert "2 unknown keys not read" in warnings[0]
    assert "'confidence' (3 rows, first on line 1)" in warnings[0]
    assert "'model' (1 row, first on line 3)" in warnings[0]
    meta = json.loads(out.read_text())["prediction_metadata"]
    assert meta["ignored_keys"] == {"confidence": 3, "model": 1}


def test_a_prediction_of_1e308_gives_strict_json_with_null_and_a_reason(tmp_path: Path) -> None:
    pred = tmp_path / "predictions.jsonl"
    pred.write_text(_first_number("1e308"))
    labels = tmp_path / "labels.jsonl"
    labels.write_text("\n".join(json.dumps(_row(s, 1.0)) for s in IDS) + "\n")
    out = tmp_path / "m.json"
    r = CliRunner().invoke(
        cli, ["evaluate", str(pred), "--labels", str(labels), "--json", str(out)]
    )
    assert r.exit_code == 0, r.output
    assert "RuntimeWarning" not in r.output
    doc = orjson.loads(out.read_bytes())  # a strict parser: no NaN, no Infinity
    left = doc["fields"][KEYS[0]]
    assert left["ade_mm"] is None and doc["mean_ade_mm"] is None
    assert left["acc@10mm"] is not None and left["recall"] == 1.0  # the finite ones stay
    assert doc["fields"][KEYS[1]]["ade_mm"] == pytest.approx(np.sqrt(3) * 2.25)
    bad = doc["non_finite_metrics"]
    assert f"fields.{KEYS[0]}.ade_mm" in bad["metrics"] and "mean_ade_mm" in bad["metrics"]
    assert "not finite" in bad["reason"] and "null" in bad["reason"]
    assert "metric(s) shown as - are not finite" in r.output
