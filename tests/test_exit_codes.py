"""Exit codes (show3d_kit/exit_codes.py, README "Exit codes"): 0 ok, 1 a check that ran and
failed (validate, split-check, clean-score), 2 bad input or usage."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from click.testing import CliRunner

from show3d_kit.clean.split import SplitConfig, split_manifest
from show3d_kit.cli.main import cli
from show3d_kit.constants import HANDS
from show3d_kit.data.schema import read_manifest, write_manifest
from show3d_kit.errors import KitError
from show3d_kit.exit_codes import BAD_INPUT, BUG, CHECK_FAILED, OK
from show3d_kit.submission.jsonl import write_rows
from tests import test_clean, test_split
from tests.test_submission import _small_manifest


def _run(*args: str) -> int:
    return CliRunner().invoke(cli, list(args)).exit_code


def test_the_three_codes() -> None:
    assert (OK, CHECK_FAILED, BAD_INPUT) == (0, 1, 2)
    assert KitError("x").exit_code == BAD_INPUT


def test_usage_errors_are_bad_input(tmp_path: Path) -> None:
    assert _run("no-such-command") == BAD_INPUT
    assert _run("validate", "--no-such-option") == BAD_INPUT
    assert _run("validate", str(tmp_path / "x.zip")) == BAD_INPUT  # --manifest missing
    assert _run("split-check", str(tmp_path / "absent.parquet"), str(tmp_path / "b")) == BAD_INPUT


def _zeros_predictions(tmp_path: Path) -> tuple[Path, Path, list[str]]:
    """A small test manifest and a valid predictions.jsonl of zeros for it."""
    manifest = tmp_path / "test_manifest.jsonl"
    ids = _small_manifest(manifest)
    jl = tmp_path / "predictions.jsonl"
    n = len(ids)
    write_rows(
        jl, ids, {h: np.zeros((n, 21, 3)) for h in HANDS}, {h: np.ones(n, bool) for h in HANDS}
    )
    return manifest, jl, ids


def test_validate(tmp_path: Path) -> None:
    manifest, jl, ids = _zeros_predictions(tmp_path)
    n = len(ids)
    assert _run("validate", str(jl), "--manifest", str(manifest)) == OK
    write_rows(
        jl,
        ids[:-1],
        {h: np.zeros((n - 1, 21, 3)) for h in HANDS},
        {h: np.ones(n - 1, bool) for h in HANDS},
    )
    assert _run("validate", str(jl), "--manifest", str(manifest)) == CHECK_FAILED
    assert (
        _run("validate", str(tmp_path / "absent.zip"), "--manifest", str(manifest)) == CHECK_FAILED
    )
    bad_manifest = tmp_path / "bad.jsonl"
    bad_manifest.write_text("{not json\n")
    assert _run("validate", str(jl), "--manifest", str(bad_manifest)) == BAD_INPUT


def test_split_check(tmp_path: Path) -> None:
    clean = test_split.write_clean(test_split.make_df(), tmp_path / "clean.parquet")
    out = tmp_path / "split"
    split_manifest(clean, out, SplitConfig(holdout_fraction=0.3))
    train, evals = out / "train.parquet", out / "eval.parquet"
    assert _run("split-check", str(train), str(evals)) == OK
    df = read_manifest(train, "train")
    leaked = tmp_path / "leaked.parquet"
    write_manifest(
        pd.concat([df, read_manifest(evals, "eval").iloc[[0]]], ignore_index=True),
        leaked,
        "train",
        view_rule="headset0",
        provenance=df.attrs["provenance"],
    )
    assert _run("split-check", str(leaked), str(evals)) == CHECK_FAILED
    assert _run("split-check", str(evals), str(evals)) == BAD_INPUT  # EVAL given as TRAIN


def test_clean_score(tmp_path: Path) -> None:
    df = test_clean.make_df()
    test_clean._jump(df)
    raw = test_clean.write_raw(df, tmp_path / "raw.parquet")
    rejected = tmp_path / "r.parquet"
    args = ["--out", str(tmp_path / "c.parquet"), "--out-rejected", str(rejected)]
    assert _run("clean", str(raw), *args) == OK
    entry = {"subject_id": "SUB000", "scene_id": "x", "scope": "right", "kind": "temporal_jump"}
    planted = [
        {**entry, "sample_id": df.at[test_clean.MID, "sample_id"], "frame_index": 90},
        {**entry, "sample_id": df.at[3, "sample_id"], "frame_index": int(df.at[3, "frame_index"])},
    ]
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps({"inconsistencies": planted}))  # recall 1/2, precision 1
    score = ["clean-score", "--rejected", str(rejected), "--truth", str(truth), "--raw", str(raw)]
    assert _run(*score) == OK
    assert _run(*score, "--min-precision", "1.0", "--min-recall", "0.5") == OK
    assert _run(*score, "--min-recall", "0.6") == CHECK_FAILED
    assert _run(*score, "--min-recall", "1.5") == BAD_INPUT
    truth.write_text('{"nope": []}')
    assert _run(*score) == BAD_INPUT


def _boom(*_args, **_kwargs):
    raise RuntimeError("boom")


def test_a_bug_exits_with_its_own_code_and_says_where_the_traceback_is(
    tmp_path: Path, monkeypatch
) -> None:
    import tempfile

    import show3d_kit.submission.validate as validate_module

    monkeypatch.setattr(validate_module, "validate_submission", _boom)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    args = ["validate", str(tmp_path / "x.zip"), "--manifest", str(tmp_path / "m.jsonl")]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == BUG and BUG not in (OK, CHECK_FAILED, BAD_INPUT)
    (line,) = res.stderr.splitlines()
    assert line.startswith("bug: ") and "RuntimeError: boom" in line
    (trace,) = tmp_path.glob("show3d-kit-bug-*.txt")
    assert str(trace) in line
    assert "Traceback" in trace.read_text() and "_boom" in trace.read_text()
    # -v (before or after the command): the traceback on stderr, no file
    trace.unlink()
    for argv in (["-v", *args], [*args, "-v"]):
        res = CliRunner().invoke(cli, argv)
        assert res.exit_code == BUG
        assert "Traceback" in res.stderr and "in _boom" in res.stderr
        assert res.stderr.splitlines()[-1].startswith("bug: ")
    assert list(tmp_path.glob("show3d-kit-bug-*.txt")) == []


def test_v_and_q_work_after_the_command(tmp_path: Path) -> None:
    import logging

    manifest, jl, _ids = _zeros_predictions(tmp_path)
    kit = logging.getLogger("show3d_kit")
    try:
        for argv, level in [
            (["validate", str(jl), "--manifest", str(manifest), "-q"], logging.WARNING),
            (["-q", "validate", str(jl), "--manifest", str(manifest), "-q"], logging.ERROR),
            (["-v", "validate", "-q", str(jl), "--manifest", str(manifest)], logging.INFO),
            (["validate", str(jl), "--manifest", str(manifest), "-v"], logging.DEBUG),
        ]:
            assert CliRunner().invoke(cli, argv).exit_code == OK, argv
            assert kit.level == level, argv
        assert _run("evaluate", str(jl), "--labels", str(jl), "-q") == OK
    finally:
        kit.handlers = [h for h in kit.handlers if type(h).__name__ != "_StderrHandler"]
        kit.setLevel(logging.NOTSET)


def test_help_lists_the_commands_by_stage() -> None:
    from show3d_kit.cli.main import STAGES

    staged = [name for _stage, names in STAGES for name in names]
    assert sorted(staged) == sorted(cli.commands)  # each command in exactly one stage
    text = CliRunner().invoke(cli, ["--help"]).output
    headings = [line for line in text.splitlines() if line.endswith("commands:")]
    assert headings == [f"{stage} commands:" for stage, _names in STAGES]
    assert text.index("  synth ") < text.index("  train ") < text.index("  package ")


def test_one_meaning_per_option_name() -> None:
    """An option name means one thing: the same help wherever it appears, for the names
    that once meant several (--weights: a checkpoint, a backbone file, a list of numbers)."""
    import click

    by_name: dict[str, set[str]] = {}
    for command in cli.commands.values():
        for param in command.params:
            if isinstance(param, click.Option):
                for opt in param.opts:
                    by_name.setdefault(opt, set()).add(command.name or "")
    assert "--weights" not in by_name
    assert by_name["--init-checkpoint"] == {"train"}
    assert by_name["--input-weights"] == {"ensemble"}
    assert {"models", "features", "train", "train-all"} <= by_name["--backbone-weights"]
    assert by_name["--resnet-weights"] == {"train-all"}
    # the main output is --out wherever a command writes one
    for name in ("clean", "split", "package", "ensemble", "labels", "baseline", "predict"):
        assert "--out" in {o for p in cli.commands[name].params for o in p.opts}, name
