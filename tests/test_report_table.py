"""The report's ablation table as a reader sees it: the paper's headings and numbers from a
known ablation.csv (no raw column names), and the leaderboard page linked from the report."""

from __future__ import annotations

import re
from pathlib import Path

from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.report.ablation_table import HEADINGS, display_table
from show3d_kit.report.index import table_html
from show3d_kit.report.inputs import read_ablation_table
from tests.test_report import setup  # noqa: F401 - the report's hand-made inputs (a fixture)

# The paper's three last rows (mean ADE 16.194, 15.925, 15.740 mm) as train-all writes them,
# with steps of known ΔADE, interval and p; the first row has no step.
KNOWN_CSV = """\
method,key,left_ade_mm,right_ade_mm,mean_ade_mm,acc10_percent,train_seconds,predict_seconds,step_delta_mean_ade_mm,step_ci95_low_mm,step_ci95_high_mm,step_p_value,step_groups
+ Temporal7,temporal7,16.4,15.988,16.194,38.123,100.0,2.0,,,,,
+ Two-view Endpoints,twoview_endpoints,16.1,15.75,15.925,39.5,110.0,2.1,-0.269,-0.4123,-0.1234,0.0312,6
+ Full JSSR,full_jssr,15.9,15.58,15.74,40.25,120.0,2.2,-0.185,-0.333,0.021,0.15625,6
"""


def _cells(html: str, tag: str) -> list[list[str]]:
    rows = re.findall(r"<tr>(.*?)</tr>", html, flags=re.S)
    return [re.findall(rf"<{tag}[^>]*>(.*?)</{tag}>", r) for r in rows if f"<{tag}" in r]


def test_the_table_from_a_known_csv_has_the_papers_headings_and_numbers(tmp_path: Path) -> None:
    (tmp_path / "ablation.csv").write_text(KNOWN_CSV)
    html = table_html(display_table(read_ablation_table(tmp_path)))
    (head,) = _cells(html, "th")
    assert (
        head
        == list(HEADINGS)
        == [
            "Method",
            "Left",
            "Right",
            "Mean ADE (mm)",
            "Acc@10 (%)",
            "ΔADE vs row above (mm)",
            "95 % CI (mm)",
            "p",
        ]
    )
    assert _cells(html, "td") == [
        ["+ Temporal7", "16.400", "15.988", "16.194", "38.12", "", "", ""],
        ["+ Two-view Endpoints", "16.100", "15.750", "15.925", "39.50", "-0.27", "[-0.41, -0.12]", "0.031"],
        ["+ Full JSSR", "15.900", "15.580", "15.740", "40.25", "-0.18", "[-0.33, +0.02]", "0.156"],
    ]  # fmt: skip
    for raw in ("left_ade_mm", "key", "step_p_value", "train_seconds"):
        assert raw not in html
    assert '<td class="num">16.194</td>' in html  # numbers kept on one line, text may wrap


def test_a_csv_without_step_columns_leaves_the_step_cells_empty(tmp_path: Path) -> None:
    (tmp_path / "ablation.csv").write_text(
        "method,left_ade_mm,right_ade_mm,mean_ade_mm,acc10_percent\nDINO-Direct,30,31,30.5,10\n"
    )
    table = display_table(read_ablation_table(tmp_path))
    assert table.to_dict("records") == [
        {"Method": "DINO-Direct", "Left": "30.000", "Right": "31.000", "Mean ADE (mm)": "30.500",
         "Acc@10 (%)": "10.00", "ΔADE vs row above (mm)": "", "95 % CI (mm)": "", "p": ""}
    ]  # fmt: skip


def test_the_report_page_shows_the_headings_not_the_csv_names(setup) -> None:  # noqa: F811
    page = setup["index"].read_text()
    ablation = page.split("<h2>Ablation (train-all)</h2>")[1].split("</table>")[0]
    (head,) = _cells(ablation, "th")
    assert head == list(HEADINGS)
    assert [r[:4] for r in _cells(ablation, "td")] == [
        ["DINO-Direct", "30.000", "31.000", "30.500"],
        ["+ Full JSSR", "20.000", "21.000", "20.500"],
    ]
    assert "key" not in head and "tab:block-ablation" not in page


def test_the_report_links_the_leaderboard_page(setup, tmp_path: Path) -> None:  # noqa: F811
    db = tmp_path / "lb.sqlite"
    pred = setup["results"] / "full_jssr" / "predictions.npz"
    args = ["leaderboard", "add", pred, "--labels", setup["eval"], "--name", "jssr", "--db", db]
    assert CliRunner().invoke(cli, [str(a) for a in args]).exit_code == 0
    out = tmp_path / "report"
    args = ["report", "--results", setup["results"], "--eval", setup["eval"], "--store"]
    args += [setup["store"], "--frames", 0]
    r = CliRunner().invoke(cli, [str(a) for a in [*args, "--out", out, "--leaderboard", db]])
    assert r.exit_code == 0, r.output
    assert 'href="leaderboard.html"' in (out / "index.html").read_text()
    board = (out / "leaderboard.html").read_text()
    assert "<td>jssr</td>" in board and "<th>Mean ADE (mm)</th>" in board
    missing = tmp_path / "missing.sqlite"
    r = CliRunner().invoke(
        cli, [str(a) for a in [*args, "--out", tmp_path / "r2", "--leaderboard", missing]]
    )
    assert r.exit_code == 2 and "no leaderboard database" in r.output
    assert not (tmp_path / "r2").exists() and not missing.exists()
