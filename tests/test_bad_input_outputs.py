"""Never destroy what the kit did not make; outputs never alias inputs; outputs get the umask's mode."""

from __future__ import annotations

import os
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from show3d_kit.atomic import atomic_dir, atomic_path, write_text_atomic
from show3d_kit.cli.main import cli
from show3d_kit.errors import KitError
from show3d_kit.ownership import MARKER, claim_folder, is_kit_file, read_marker
from show3d_kit.paths import COMMAND_PATHS, check_distinct
from tests.test_report import setup  # noqa: F401  (the report tests' results, eval and store)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def _one_error_line(result) -> str:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.lower().startswith("error:")]
    assert len(lines) == 1, result.output
    return lines[0]


def test_atomic_path_never_overwrites_a_users_file(tmp_path: Path) -> None:
    mine = tmp_path / "notes.json"
    mine.write_text("my notes")
    with pytest.raises(KitError, match="not written by show3d-kit"):
        write_text_atomic(mine, "{}")
    assert mine.read_text() == "my notes"
    assert [p.name for p in tmp_path.iterdir()] == ["notes.json"]  # no temporary left
    out = tmp_path / "out.json"
    write_text_atomic(out, "1")
    assert is_kit_file(out)
    write_text_atomic(out, "2")  # the kit's own file is replaced
    assert out.read_text() == "2"


def test_atomic_path_refuses_a_folder_and_a_link(tmp_path: Path) -> None:
    (tmp_path / "d").mkdir()
    with pytest.raises(KitError, match="is a folder"):
        write_text_atomic(tmp_path / "d", "x")
    target = tmp_path / "target.txt"
    target.write_text("keep")
    (tmp_path / "link.json").symlink_to(target)
    with pytest.raises(KitError, match="symbolic link"):
        write_text_atomic(tmp_path / "link.json", "x")
    assert target.read_text() == "keep"


def test_read_only_folder_is_one_clear_error(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        # root ignores permission bits: /sys refuses new files even to root
        folder = ro if not os.access(ro, os.W_OK) else Path("/sys")
        with pytest.raises(KitError, match="cannot write in"):
            write_text_atomic(folder / "x.json", "x")
        with pytest.raises(KitError, match="cannot (write in|create the folder)"):
            write_text_atomic(folder / "sub" / "x.json", "x")
    finally:
        ro.chmod(0o755)


def test_outputs_get_the_umask_mode(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "a.json", "x")
        with atomic_dir(tmp_path / "rep", command="report") as tmp:
            (tmp / "index.html").write_text("x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "rep").stat().st_mode & 0o777 == 0o755
    old = os.umask(0o077)
    try:
        write_text_atomic(tmp_path / "b.json", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "b.json").stat().st_mode & 0o777 == 0o600


def test_atomic_dir_replaces_only_its_own_commands_output(tmp_path: Path) -> None:
    mirror = tmp_path / "mirror"
    (mirror / "scenes").mkdir(parents=True)
    (mirror / "scenes" / "video.mp4").write_bytes(b"\x00" * 10)
    before = _snapshot(mirror)
    with pytest.raises(KitError, match="not an output of show3d-kit"):
        with atomic_dir(mirror, command="report") as tmp:
            (tmp / "index.html").write_text("x")
    assert _snapshot(mirror) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mirror"]

    rep = tmp_path / "rep"
    with atomic_dir(rep, command="report") as tmp:
        (tmp / "index.html").write_text("1")
    assert read_marker(rep)["files"] == ["index.html"]
    with atomic_dir(rep, command="report") as tmp:  # its own output: replaced
        (tmp / "index.html").write_text("2")
    assert (rep / "index.html").read_text() == "2"
    with pytest.raises(KitError, match="output of `show3d-kit report`, not of `synth`"):
        with atomic_dir(rep, command="synth"):
            pass
    (rep / "my_notes.txt").write_text("mine")  # a user's file put in the kit's folder
    with pytest.raises(KitError, match="'my_notes.txt' that show3d-kit did not write"):
        with atomic_dir(rep, command="report"):
            pass
    assert (rep / "my_notes.txt").read_text() == "mine"


def test_a_folder_inside_a_kit_folder_is_replaced_only_without_foreign_files(
    tmp_path: Path,
) -> None:
    store = claim_folder(tmp_path / "store", "extract")
    rec = store / "SUB" / "scene"
    with atomic_dir(rec) as tmp:
        (tmp / "headset0.npy").write_bytes(b"1")
    with atomic_dir(rec) as tmp:  # e.g. a re-extraction swapped in
        (tmp / "headset0.npy").write_bytes(b"2")
    assert (rec / "headset0.npy").read_bytes() == b"2"
    legacy = store / "SUB" / "legacy"
    legacy.mkdir()
    (legacy / "frames.json").write_text("[]")  # no mark: not replaced
    with pytest.raises(KitError, match="'frames.json' that show3d-kit did not write"):
        with atomic_dir(legacy):
            pass
    assert (legacy / "frames.json").read_text() == "[]"


def test_claim_folder_refuses_a_users_folder(tmp_path: Path) -> None:
    user = tmp_path / "user"
    user.mkdir()
    (user / "thesis.tex").write_text("x")
    with pytest.raises(KitError, match="not an output of show3d-kit"):
        claim_folder(user, "train")
    assert sorted(p.name for p in user.iterdir()) == ["thesis.tex"]
    run = claim_folder(tmp_path / "run", "train")
    assert read_marker(run)["command"] == "train"
    assert claim_folder(run, "train") == run
    with pytest.raises(KitError, match="is a file"):
        claim_folder(user / "thesis.tex", "train")


def test_report_out_on_a_folder_of_other_files_leaves_them_in_place(setup, tmp_path) -> None:  # noqa: F811
    s = setup
    folder = tmp_path / "mine"
    (folder / "sub").mkdir(parents=True)
    (folder / "a.txt").write_text("a")
    (folder / "sub" / "b.bin").write_bytes(b"\x01\x02")
    (folder / "index.html").write_text("my own page")
    before = _snapshot(folder)
    args = ["report", "--results", str(s["results"]), "--eval", str(s["eval"])]
    args += ["--store", str(s["store"]), "--frames", "0", "--out", str(folder)]
    line = _one_error_line(CliRunner().invoke(cli, args))
    assert "not an output of show3d-kit" in line and str(folder) in line
    assert _snapshot(folder) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # no temporary left
    # An output folder holding an input (here the store itself) is refused too.
    line = _one_error_line(CliRunner().invoke(cli, args[:-1] + [str(s["store"])]))
    assert "same file as the input --store" in line
    line = _one_error_line(CliRunner().invoke(cli, args[:-1] + [str(s["tmp"])]))
    assert "lies inside it" in line
    ok = CliRunner().invoke(cli, args[:-1] + [str(tmp_path / "rep")])
    assert ok.exit_code == 0, ok.output
    again = CliRunner().invoke(cli, args[:-1] + [str(tmp_path / "rep")])
    assert again.exit_code == 0, again.output  # its own report is replaced
    assert (tmp_path / "rep" / MARKER).is_file()


def test_synth_force_never_replaces_a_foreign_folder(tmp_path: Path) -> None:
    folder = tmp_path / "data"
    folder.mkdir()
    (folder / "keep.txt").write_text("keep")
    line = _one_error_line(CliRunner().invoke(cli, ["synth", "--out", str(folder), "--force"]))
    assert "not an output of show3d-kit" in line
    assert (folder / "keep.txt").read_text() == "keep"


def test_clean_outputs_that_alias_inputs_or_each_other_are_refused(tmp_path: Path) -> None:
    raw = tmp_path / "raw.parquet"
    raw.write_bytes(b"not really parquet")
    before = raw.read_bytes()
    cases = [
        (["--out", str(raw), "--out-rejected", str(tmp_path / "r.parquet")], "same file as"),
        (
            [
                "--out",
                str(tmp_path / "c.parquet"),
                "--out-rejected",
                str(tmp_path / "c.parquet"),
            ],
            "--out and --out-rejected are the same file",
        ),
        (
            [
                "--out",
                str(tmp_path / "c.parquet"),
                "--out-rejected",
                str(tmp_path / "r.parquet"),
                "--summary",
                str(tmp_path / "." / "r.parquet"),
            ],
            "are the same file",
        ),
    ]
    for opts, expected in cases:
        line = _one_error_line(CliRunner().invoke(cli, ["clean", str(raw), *opts]))
        assert expected in line, line
    assert raw.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["raw.parquet"]


def test_links_are_resolved(tmp_path: Path) -> None:
    real = tmp_path / "raw.parquet"
    real.write_bytes(b"x")
    (tmp_path / "sym.parquet").symlink_to(real)
    os.link(real, tmp_path / "hard.parquet")
    for alias in ("sym.parquet", "hard.parquet"):
        with pytest.raises(KitError, match="same file as the input RAW"):
            check_distinct([("RAW", real)], [("--out", tmp_path / alias)])
    with pytest.raises(KitError, match="lies inside it"):
        check_distinct([("--config", tmp_path / "sub" / "c.toml")], [], [("--out", tmp_path)])
    check_distinct([("RAW", real)], [("--out", tmp_path / "other.parquet")])


def test_every_command_with_an_output_is_in_the_table() -> None:
    for name, cmd in cli.commands.items():
        paths = [
            p.name
            for p in cmd.params
            if isinstance(p.type, click.Path) and p.name and ("out" in p.name or "json" in p.name)
        ]
        if paths:
            assert name in COMMAND_PATHS, name
        spec = COMMAND_PATHS.get(name)
        if spec is not None:
            known = {p.name for p in cmd.params}
            for param in (*spec.inputs, *spec.outputs, *spec.replaced_folders, *spec.folders):
                assert param in known, (name, param)


def test_predict_out_equal_to_its_manifest_is_refused(tmp_path: Path) -> None:
    manifest = tmp_path / "m.parquet"
    manifest.write_bytes(b"x")
    args = ["predict", "--checkpoint", str(tmp_path / "c.pt"), "--manifest", str(manifest)]
    args += ["--store", str(tmp_path), "--out", str(manifest)]
    line = _one_error_line(CliRunner().invoke(cli, args))
    assert "--out" in line and "same file as the input --manifest" in line
    assert manifest.read_bytes() == b"x"


def test_atomic_path_leaves_nothing_on_failure(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "x.npz") as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
