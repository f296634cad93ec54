"""The local leaderboard: concurrent recording, a kill mid-transaction, schema versions,
changed labels, one entry per (predictions, labels), intervals equal to ``compare``'s, and
local against server. Every test runs on SQLite and on a real PostgreSQL server that the
session starts (tests/postgres_server.py); the PostgreSQL ones skip with one stated reason
only where no server can start."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.constants import make_sample_id
from show3d_kit.evaluation.compare import compare
from show3d_kit.evaluation.reference_labels import write_labels
from show3d_kit.leaderboard.schema import SCHEMA_VERSION, open_leaderboard
from show3d_kit.submission.predfile import write_predictions
from tests import postgres_server
from tests.test_evaluate import HANDS, make_frames, make_manifest

REPO = Path(__file__).resolve().parents[1]
TOL_MM = 1e-9


@pytest.fixture(scope="session")
def pg_server():
    server, why = postgres_server.start()
    if server is None:
        pytest.skip(f"PostgreSQL: {why}")
    yield server
    server.stop()


@pytest.fixture(params=["sqlite", "postgresql"])
def db(request, tmp_path: Path) -> str:
    """A new, empty leaderboard: a SQLite file (not there yet) or a new PostgreSQL database."""
    if request.param == "sqlite":
        return str(tmp_path / "lb.sqlite")
    return request.getfixturevalue("pg_server").new_database()


@pytest.fixture()
def files(tmp_path: Path) -> dict:
    """Labels of 6 clips (parquet with clip ids, and labels.jsonl) and predictions of growing
    noise, every target predicted; ``fewer`` predicts fewer left hands."""
    rng = np.random.default_rng(11)
    frames = make_frames(n_scenes=6, per_scene=8)
    n = len(frames)
    ids = np.asarray([make_sample_id(*f) for f in frames])
    gt = {h: rng.normal(0, 50, (n, 21, 3)) for h in HANDS}
    has = {h: rng.random(n) < 0.85 for h in HANDS}
    manifest = tmp_path / "eval.parquet"
    make_manifest(manifest, frames, gt, has)
    jsonl = tmp_path / "labels.jsonl"
    write_labels(manifest, jsonl)
    every = {h: np.ones(n, dtype=bool) for h in HANDS}
    out: dict = {"tmp": tmp_path, "manifest": manifest, "jsonl": jsonl, "preds": []}
    for k, sigma in enumerate((12.0, 14.0, 17.0, 21.0)):
        path = tmp_path / f"p{k}.npz"
        fields = {h: gt[h] + rng.normal(0, sigma, (n, 21, 3)) for h in HANDS}
        write_predictions(path, ids, fields, every, {"made_by": "test", "variant": f"v{k}"})
        out["preds"].append(path)
    fewer = {"left": rng.random(n) < 0.7, "right": every["right"]}
    out["fewer"] = tmp_path / "fewer.npz"
    write_predictions(out["fewer"], ids, fields, fewer, {"made_by": "test"})
    return out


def kit(*args: object) -> tuple[int, str]:
    r = CliRunner().invoke(cli, [str(a) for a in args])
    return r.exit_code, r.output


def show_json(db: str, labels: Path, tmp: Path, *extra: object) -> dict:
    out = tmp / "board.json"
    code, text = kit("leaderboard", "show", "--labels", labels, "--db", db, "--json", out, *extra)
    assert code == 0, text
    return json.loads(out.read_text())


def count(db: str, table: str) -> int:
    conn = open_leaderboard(db, create=False)
    try:
        return int(conn.execute(f"SELECT COUNT(*) FROM {table}")[0][0])
    finally:
        conn.close()


def one_error_line(code: int, text: str, *needles: str) -> None:
    lines = [line for line in text.splitlines() if line.strip()]
    assert code == 2, text
    assert len(lines) == 1 and lines[0].startswith("error: "), text
    assert "Traceback" not in text
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def _kit_process(*args: object) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), *sys.path[1:]])}
    return subprocess.Popen(
        [sys.executable, "-m", "show3d_kit.cli.main", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )


def test_two_evaluate_record_processes_at_once_both_land_with_compare_intervals(
    db: str, files: dict
) -> None:
    labels, (p0, p1) = files["manifest"], files["preds"][:2]
    procs = [
        _kit_process(
            "evaluate", p, "--labels", labels, "--by", "none", "--record", name, "--db", db
        )
        for p, name in ((p1, "second"), (p0, "first"))
    ]
    outputs = [p.communicate(timeout=300)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outputs
    assert all("recorded '" in out for out in outputs), outputs
    board = show_json(db, labels, files["tmp"])
    assert [e["name"] for e in board["entries"]] == ["first", "second"]  # lower noise ranks first
    assert board["by"] == "clip"
    want = compare(p0, p1, labels)  # the same defaults: clips, 2000 resamples, seed 0
    got = board["entries"][1]["against_best"]
    assert abs(got["delta_mean_ade_mm"] - want["delta_mean_ade_mm"]) <= TOL_MM
    assert np.allclose(got["ci95_mean_ade_mm"], want["ci95_mean_ade_mm"], rtol=0, atol=TOL_MM)
    assert got["p_value"] == want["p_value"] and got["groups"] == want["groups"] == 6
    for key, f in want["fields"].items():
        assert np.allclose(got["fields"][key]["ci95_ade_mm"], f["ci95_ade_mm"], rtol=0, atol=TOL_MM)
    # on recordings, and from labels.jsonl (recordings only), the same holds
    for lab, by in ((labels, "recording"), (files["jsonl"], None)):
        for p, name in ((p0, "first"), (p1, "second")):
            assert kit("leaderboard", "add", p, "--labels", lab, "--name", name, "--db", db)[0] == 0
        extra = ("--by", by) if by else ()
        got = show_json(db, lab, files["tmp"], *extra)["entries"][1]["against_best"]
        want = compare(p0, p1, lab, by="recording")
        assert np.allclose(got["ci95_mean_ade_mm"], want["ci95_mean_ade_mm"], rtol=0, atol=TOL_MM)


def _record_at_once(db: str, labels: str, pred: str, name: str, barrier) -> None:
    from show3d_kit.leaderboard.record import record_entry, score_entry

    _, entry = score_entry(name, pred, labels)
    barrier.wait(timeout=120)  # every process opens the new database at the same moment
    conn = open_leaderboard(db, create=True)
    try:
        record_entry(conn, entry)
    finally:
        conn.close()


def test_four_processes_creating_and_recording_at_the_same_moment_all_land(
    db: str, files: dict
) -> None:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(4)
    procs = [
        ctx.Process(
            target=_record_at_once,
            args=(db, str(files["manifest"]), str(p), f"e{k}", barrier),
        )
        for k, p in enumerate(files["preds"])
    ]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=300)
    assert [p.exitcode for p in procs] == [0, 0, 0, 0]
    assert count(db, "entries") == 4 and count(db, "schema_version") == 1


KILLER = """
import os, signal, sys
import show3d_kit.leaderboard.record as record
write = record._write_group_sums
def write_then_die(db, entry):
    write(db, entry)  # the entry, its labels, metrics and group sums are written, not committed
    os.kill(os.getpid(), signal.SIGKILL)
record._write_group_sums = write_then_die
from show3d_kit.cli.main import cli
cli(sys.argv[1:])
"""


def test_sigkill_inside_the_transaction_leaves_no_partial_entry(db: str, files: dict) -> None:
    labels, (p0, p1) = files["manifest"], files["preds"][:2]
    assert kit("leaderboard", "add", p0, "--labels", labels, "--name", "kept", "--db", db)[0] == 0
    before = {t: count(db, t) for t in ("entries", "metrics", "group_sums", "labels")}
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), *sys.path[1:]])}
    args = ["leaderboard", "add", str(p1), "--labels", str(labels), "--name", "killed"]
    child = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(KILLER), *args, "--db", db],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert child.returncode == -signal.SIGKILL, child.stderr
    assert {t: count(db, t) for t in before} == before  # readable, nothing of "killed"
    board = show_json(db, labels, files["tmp"])
    assert [e["name"] for e in board["entries"]] == ["kept"]
    # the next process records it whole (SQLite: the dead writer's WAL frames are discarded)
    assert kit("leaderboard", "add", p1, "--labels", labels, "--name", "again", "--db", db)[0] == 0
    assert [e["name"] for e in show_json(db, labels, files["tmp"])["entries"]] == ["kept", "again"]


def test_a_newer_schema_is_refused_in_one_line(db: str, files: dict) -> None:
    labels, p0 = files["manifest"], files["preds"][0]
    assert kit("leaderboard", "add", p0, "--labels", labels, "--name", "a", "--db", db)[0] == 0
    conn = open_leaderboard(db, create=False)
    with conn.transaction():
        conn.execute("UPDATE schema_version SET version = ?", (SCHEMA_VERSION + 1,))
    conn.close()
    newer = f"schema version {SCHEMA_VERSION + 1} is newer than this kit's {SCHEMA_VERSION}"
    for args in (
        ("leaderboard", "show", "--labels", labels),
        ("leaderboard", "add", files["preds"][1], "--labels", labels, "--name", "b"),
        ("evaluate", files["preds"][1], "--labels", labels, "--record", "b", "--by", "none"),
    ):
        code, text = kit(*args, "--db", db)
        one_error_line(code, text, newer, "upgrade show3d-kit")


def test_a_changed_labels_file_is_never_ranked_as_the_same_labels(db: str, files: dict) -> None:
    labels, p0 = files["jsonl"], files["preds"][0]
    assert kit("leaderboard", "add", p0, "--labels", labels, "--name", "old", "--db", db)[0] == 0
    lines = labels.read_text().splitlines()
    row = json.loads(lines[0])
    hand = "left_to_object" if row["left_to_object"] is not None else "right_to_object"
    row[hand][0][0] += 1.0  # same path, other bytes
    labels.write_text("\n".join([json.dumps(row), *lines[1:]]) + "\n")
    board = show_json(db, labels, files["tmp"])
    assert board["entries"] == [] and board["entries_on_other_labels_at_this_path"] == 1
    code, text = kit("leaderboard", "show", "--labels", labels, "--db", db)
    assert code == 0 and "recorded on another version of" in text and "not ranked" in text
    assert kit("leaderboard", "add", p0, "--labels", labels, "--name", "new", "--db", db)[0] == 0
    board = show_json(db, labels, files["tmp"])
    assert [e["name"] for e in board["entries"]] == ["new"] and count(db, "entries") == 2


def test_the_same_predictions_twice_are_one_entry(db: str, files: dict) -> None:
    labels, p0 = files["manifest"], files["preds"][0]
    first = kit("evaluate", p0, "--labels", labels, "--by", "none", "--record", "a", "--db", db)
    assert first[0] == 0 and "recorded 'a'" in first[1]
    code, text = kit("leaderboard", "add", p0, "--labels", labels, "--name", "b", "--db", db)
    assert code == 0 and "already recorded" in text and "'a'" in text
    copy = files["tmp"] / "copy.npz"  # the same bytes under another path: the same entry
    copy.write_bytes(p0.read_bytes())
    assert (
        "already recorded"
        in kit("leaderboard", "add", copy, "--labels", labels, "--name", "c", "--db", db)[1]
    )
    assert count(db, "entries") == 1
    board = show_json(db, labels, files["tmp"])
    (e,) = board["entries"]
    assert e["provenance"]["variant"] == "v0" and len(e["predictions_sha256"]) == 64
    assert e["mean_ade_mm"] == pytest.approx(compare(p0, p0, labels)["mean_ade_a_mm"], abs=1e-12)
    scored = kit(
        "evaluate", p0, "--labels", labels, "--by", "none", "--json", files["tmp"] / "m.json"
    )
    assert scored[0] == 0
    official = json.loads((files["tmp"] / "m.json").read_text())
    for name in (
        "fields.left_to_object.acc@50mm",
        "mean_recall",
        "paper.acc@10_percent",
        "acc_m_s2",
    ):
        section, *rest = name.split(".")
        want = official[section]
        for part in rest:
            want = want[part]
        assert e["metrics"][name] == want, name  # every official metric, stored exactly


def test_other_targets_are_not_paired_and_the_row_says_so(db: str, files: dict) -> None:
    labels = files["manifest"]
    for p, name in ((files["preds"][0], "all"), (files["fewer"], "fewer")):
        assert kit("leaderboard", "add", p, "--labels", labels, "--name", name, "--db", db)[0] == 0
    board = show_json(db, labels, files["tmp"])
    fewer = next(e for e in board["entries"] if e["name"] == "fewer")
    assert fewer["against_best"]["ci95_mean_ade_mm"] is None
    assert "compare" in fewer["against_best"]["note"]


def test_package_and_server_numbers_give_the_rank_correlation(db: str, files: dict) -> None:
    labels, tmp = files["manifest"], files["tmp"]
    server_ade = [30.0, 29.0, 35.0]  # the server swaps the order of the first two
    for k, p in enumerate(files["preds"][:3]):
        assert (
            kit("evaluate", p, "--labels", labels, "--by", "none", "--record", f"e{k}", "--db", db)[
                0
            ]
            == 0
        )
        z = tmp / "submissions" / f"e{k}.zip"
        code, text = kit("package", p, "--manifest", labels, "--out", z, "--db", db)
        assert code == 0 and "zip recorded against 1 entry" in text, text
        code, text = kit(
            "leaderboard", "server", z, "--mean-ade", server_ade[k], "--acc10", 40 + k, "--db", db
        )
        assert code == 0, text
    board = show_json(db, labels, tmp)
    lvs = board["local_vs_server"]
    local = [e["mean_ade_mm"] for e in board["entries"]]
    assert [e["server"]["mean_ade_mm"] for e in board["entries"]] == server_ade
    assert lvs["entries_with_both"] == 3
    assert lvs["spearman_rho"] == pytest.approx(0.5) and lvs["kendall_tau"] == pytest.approx(1 / 3)
    assert lvs["mean_offset_mm"] == pytest.approx(np.mean(np.subtract(server_ade, local)))
    html = tmp / "board.html"
    code, text = kit("leaderboard", "show", "--labels", labels, "--db", db, "--html", html)
    assert code == 0 and "Spearman rho 0.500" in text
    page = html.read_text()
    for heading in ("Mean ADE (mm)", "ΔADE vs best (mm)", "95 % CI", "Server ADE (mm)"):
        assert f"<th>{heading}</th>" in page


def test_server_numbers_of_a_zip_known_only_by_its_package_report(db: str, files: dict) -> None:
    labels, tmp, p0 = files["manifest"], files["tmp"], files["preds"][0]
    z = tmp / "late.zip"
    assert kit("package", p0, "--manifest", labels, "--out", z)[0] == 0  # no database yet
    assert kit("leaderboard", "add", p0, "--labels", labels, "--name", "late", "--db", db)[0] == 0
    code, text = kit("leaderboard", "server", z, "--mean-ade", 31.5, "--db", db)
    assert code == 0 and "'late'" in text
    assert show_json(db, labels, tmp)["entries"][0]["server"]["mean_ade_mm"] == 31.5


def test_bad_input_is_one_line_and_writes_nothing(db: str, files: dict) -> None:
    labels, tmp, p0 = files["manifest"], files["tmp"], files["preds"][0]
    bad = tmp / "bad.npz"
    bad.write_bytes(b"not a zip")
    one_error_line(*kit("leaderboard", "add", bad, "--labels", labels, "--name", "x", "--db", db))
    if not db.startswith("postgresql"):
        assert not Path(db).exists()  # refused before the database was opened
        one_error_line(
            *kit("leaderboard", "show", "--labels", labels, "--db", db), "no leaderboard database"
        )
    assert kit("leaderboard", "add", p0, "--labels", labels, "--name", "ok", "--db", db)[0] == 0
    one_error_line(
        *kit("leaderboard", "add", p0, "--labels", labels, "--name", "  ", "--db", db),
        "non-empty name",
    )
    one_error_line(
        *kit("leaderboard", "show", "--labels", tmp / "nope.jsonl", "--db", db), "not found"
    )
    stray = tmp / "stray.zip"
    stray.write_bytes(b"PK")
    one_error_line(*kit("leaderboard", "server", stray, "--mean-ade", 3, "--db", db), "unknown to")
    one_error_line(*kit("leaderboard", "server", stray, "--mean-ade", -1, "--db", db), "--mean-ade")
    one_error_line(
        *kit("leaderboard", "server", stray, "--mean-ade", 3, "--acc10", 101, "--db", db), "--acc10"
    )
    code, text = kit(
        "evaluate", p0, "--labels", labels, "--record", "s", "--subjects", "AAA001", "--db", db
    )
    one_error_line(code, text, "--subjects")
    assert count(db, "entries") == 1 and count(db, "submissions") == 0


def test_a_file_that_is_no_database_is_refused(tmp_path: Path, files: dict) -> None:
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is no database" * 100)
    code, text = kit("leaderboard", "show", "--labels", files["manifest"], "--db", junk)
    one_error_line(code, text, "junk.sqlite")
    assert junk.read_bytes() == b"this is no database" * 100


def test_the_leaderboard_runs_on_the_core_install(tmp_path: Path, files: dict) -> None:
    """No torch, no module of any extra: add, show and server work (SQLite is the standard
    library's), and a PostgreSQL --db names the extra to install."""
    from tests.test_core_install import EXTRA_MODULES, _kit

    db, labels = tmp_path / "core.sqlite", files["manifest"]
    for k, p in enumerate(files["preds"][:2]):
        r = _kit(
            [
                "leaderboard",
                "add",
                str(p),
                "--labels",
                str(labels),
                "--name",
                f"c{k}",
                "--db",
                str(db),
            ],
            tmp_path,
            EXTRA_MODULES,
        )
        assert r.returncode == 0, r.stderr
    r = _kit(
        ["leaderboard", "show", "--labels", str(labels), "--db", str(db)], tmp_path, EXTRA_MODULES
    )
    assert r.returncode == 0 and "[+" in r.stdout, r.stderr
    r = _kit(
        ["leaderboard", "show", "--labels", str(labels), "--db", "postgresql://kit@127.0.0.1:1/x"],
        tmp_path,
        [*EXTRA_MODULES, "psycopg"],
    )
    assert r.returncode == 2 and "pip install 'show3d-kit[postgres]'" in r.stderr, r.stderr
