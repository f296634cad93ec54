"""House rules checked over the whole tree: light command start-up, module and function sizes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Libraries that cost tenths of a second to import: only the commands that use them load them.
HEAVY = ("torch", "pandas", "pyarrow", "cv2", "matplotlib", "scipy", "timm", "numpy", "av", "tqdm")

_HELP_EVERYWHERE = """
import json, sys
from show3d_kit.cli.main import cli
names = sorted(cli.commands)
for argv in [["--help"], ["--version"]] + [[name, "--help"] for name in names]:
    code = cli.main(argv, standalone_mode=False)
    assert code in (None, 0), (argv, code)
print(json.dumps({"commands": names, "modules": sorted(sys.modules)}))
"""


def test_help_of_every_command_imports_nothing_heavy():
    out = subprocess.run(
        [sys.executable, "-c", _HELP_EVERYWHERE],
        cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "PATH": ""},
        capture_output=True,
        text=True,
        check=True,
    )
    result = json.loads(out.stdout.splitlines()[-1])
    assert {"validate", "train", "report", "evaluate"} <= set(result["commands"])
    loaded = {m.split(".")[0] for m in result["modules"]}
    assert sorted(loaded & set(HEAVY)) == []


def test_version_is_the_one_in_pyproject():
    import tomllib

    import show3d_kit

    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert show3d_kit.__version__ == pyproject["project"]["version"]
    assert show3d_kit._read_version() == pyproject["project"]["version"]


def test_logging_levels_of_v_and_q(capsys):
    import logging

    from show3d_kit.cli.main import configure_logging

    log = logging.getLogger("show3d_kit.somewhere")
    kit = logging.getLogger("show3d_kit")
    try:
        for verbosity, shown in [
            (0, {"info", "warning"}),
            (1, {"debug", "info", "warning"}),
            (-1, {"warning"}),
            (-2, set()),
        ]:
            configure_logging(verbosity)
            log.debug("debug")
            log.info("info")
            log.warning("warning")
            err = capsys.readouterr().err.splitlines()
            assert {line.rsplit(" ", 1)[-1] for line in err} == shown, (verbosity, err)
            assert len([h for h in kit.handlers if type(h).__name__ == "_StderrHandler"]) == 1
        configure_logging(0)
        log.warning("careful")
        assert capsys.readouterr().err == "warning: careful\n"
    finally:
        kit.handlers = [h for h in kit.handlers if type(h).__name__ != "_StderrHandler"]
        kit.setLevel(logging.NOTSET)


# --- sizes: no function over 100 lines, no module over 400 (BRIEF, "How we write it") ---

MAX_FUNCTION_LINES = 100
MAX_MODULE_LINES = 400

#: Paths allowed over a limit while they are being split on another branch (none today:
#: training/loop.py and synth/motion.py were split, issue 12).
KNOWN_OFFENDERS: set[str] = set()


def size_offenders() -> list[str]:
    """``path: what`` for every module and function of the package over its limit."""
    import ast

    out = []
    for path in sorted((ROOT / "show3d_kit").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        text = path.read_text(encoding="utf-8")
        n_lines = len(text.splitlines())
        if n_lines > MAX_MODULE_LINES:
            out.append(f"{rel}: module of {n_lines} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    out.append(f"{rel}: {node.name} of {length} lines (line {node.lineno})")
    return out


def test_no_function_over_100_lines_no_module_over_400():
    assert size_offenders() == []


def test_no_new_size_offenders():
    new = [o for o in size_offenders() if o.split(":")[0] not in KNOWN_OFFENDERS]
    assert new == []


def test_the_report_leaves_matplotlib_global_state_alone(tmp_path):
    """Plots draw on Figure objects: importing and drawing neither loads pyplot nor picks a backend."""
    code = f"""
import sys
import matplotlib
before = matplotlib.rcParams._get_backend_or_none()
from pathlib import Path
from show3d_kit.report.plots import plot_ade_per_joint
from show3d_kit.constants import NUM_JOINTS
plot_ade_per_joint({{"a": {{"both_mm": [1.0] * NUM_JOINTS}}}}, Path({str(tmp_path)!r}) / "x.png")
assert (Path({str(tmp_path)!r}) / "x.png").stat().st_size > 0
assert "matplotlib.pyplot" not in sys.modules
assert matplotlib.rcParams._get_backend_or_none() == before
"""
    subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "PATH": "", "MPLCONFIGDIR": str(tmp_path)},
        check=True,
    )


def test_the_rehearsal_uses_the_makefiles_full_scale_store():
    """`make rehearse-full` rehearses the store that `make ... SCALE=full` builds."""
    import re

    from show3d_kit.rehearse import FULL_STORE_ARGS

    makefile = (Path(__file__).resolve().parents[1] / "Makefile").read_text()

    def full_value(var: str) -> str:
        m = re.search(
            rf"^{var}\s*\?=\s*\$\(if \$\(filter full,\$\(SCALE\)\),([^,]+),", makefile, re.M
        )
        assert m, f"{var} of SCALE=full not found in the Makefile"
        return m.group(1)

    args = dict(zip(FULL_STORE_ARGS[::2], FULL_STORE_ARGS[1::2]))
    assert args == {"--max-side": full_value("MAX_SIDE"), "--format": full_value("STORE_FORMAT")}
