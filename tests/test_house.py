"""House rules checked over the whole tree: light command start-up, module and function sizes,
no import cycle (between modules or rooms), models/ free of data/, at most 10 parameters."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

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


@pytest.mark.train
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


def _make_value(*args: str) -> str:
    """``make`` run on the repository's Makefile (dry run or a variable printed), its stdout."""
    out = subprocess.run(
        ["make", "-s", "--no-print-directory", f"PYTHON={sys.executable}", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.strip()


@pytest.mark.parametrize("scale", ["smoke", "full"])
def test_the_makefile_and_the_rehearsal_read_one_store_settings_file(scale: str) -> None:
    """`make ... SCALE=full` and `show3d-kit rehearse` extract the store of pipelines/store.toml."""
    from show3d_kit.fullscale.settings import load_store_settings

    settings = load_store_settings(scale)
    printed = _make_value(
        "--eval", "print-%: ; @echo $($*)", "print-MAX_SIDE", "print-STORE_FORMAT", f"SCALE={scale}"
    )
    assert printed.split() == [str(settings.max_side_px), settings.format]
    if scale == "full":
        from show3d_kit.fullscale.rehearse import stages

        extract = dict(stages(ROOT / "work" / "r", global_batch=1, shrink=False))["extract"]
        assert " ".join(settings.extract_args()) in " ".join(extract)
        assert (settings.max_side_px, settings.format) == (640, "jpeg")  # 512x512 never upsampled


def test_store_settings_refuse_unknown_keys_and_scales(tmp_path: Path) -> None:
    from show3d_kit.errors import KitError
    from show3d_kit.fullscale.settings import load_store_settings

    path = tmp_path / "store.toml"
    body = '[smoke]\nmax_side_px = 256\nformat = "npy"\n[full]\nmax_side_px = 640\n'
    path.write_text(body + 'format = "jpeg"\nquality = 90\n')
    with pytest.raises(KitError, match="unknown config key 'quality'"):
        load_store_settings("full", path)
    path.write_text(body + 'format = "webp"\n')
    with pytest.raises(KitError, match="format 'webp'"):
        load_store_settings("full", path)
    path.write_text(body + 'format = "jpeg"\n')
    with pytest.raises(KitError, match="unknown scale 'huge'"):
        load_store_settings("huge", path)


def test_make_rehearse_full_drives_the_cli() -> None:
    assert _make_value("-n", "rehearse-full", "STAMP=").split()[1:4] == [
        "rehearse",
        "--run",
        "work/rehearse",
    ]


# --- imports: no cycle between modules or between rooms; models/ imports nothing of data/ ---

#: Module cycles still to be removed: none since the one reader of the official rows
#: (issue 19). A cycle not listed fails, and so does a listed one that is gone (the set
#: only shrinks).
KNOWN_MODULE_CYCLES: set[frozenset[str]] = set()


def module_name(path: Path, package_root: Path) -> str:
    parts = list(path.relative_to(package_root.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(package_root: Path) -> dict[str, set[str]]:
    """Every module of the package and the package modules it imports: every ``import`` and
    ``from ... import`` of its AST (inside functions and ``if TYPE_CHECKING:`` included)."""
    paths = {module_name(p, package_root): p for p in sorted(package_root.rglob("*.py"))}
    top = package_root.name

    def owner(name: str) -> str | None:  # the module a dotted name lies in
        while name and name not in paths:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for mod, path in paths.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    here = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
                    here = here[: len(here) - node.level + 1]
                    base = ".".join([*here, *([node.module] if node.module else [])])
                names = [f"{base}.{a.name}" for a in node.names] or [base]
            for name in names:
                target = owner(name) if name.split(".")[0] == top else None
                if target and target not in (mod, top):
                    deps.add(target)
        graph[mod] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> set[frozenset[str]]:
    """The strongly connected components of more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: set[frozenset[str]] = set()
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.get(root, ()))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.add(frozenset(component))
    return found


def room_of(module: str) -> str:
    """``show3d_kit.training.loop`` is in room ``training``; a top-level module is its own room."""
    return module.split(".")[1]


def room_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    rooms: dict[str, set[str]] = {}
    for mod, deps in graph.items():
        if mod.count("."):
            mine = rooms.setdefault(room_of(mod), set())
            mine |= {room_of(d) for d in deps if d.count(".") and room_of(d) != room_of(mod)}
    return rooms


def test_the_graph_sees_imports_in_functions_and_type_checking(tmp_path: Path) -> None:
    """The checks below can fail: a cycle made only by an import inside a function, one made
    by a ``TYPE_CHECKING`` import, and a cycle between two rooms are all found."""
    pkg = tmp_path / "kit"
    for rel, text in {
        "__init__.py": "",
        "a/__init__.py": "",
        "a/x.py": "def f():\n    from kit.a.y import g\n",
        "a/y.py": "from kit.a import x\nimport kit.b.z\n",
        "b/__init__.py": "",
        "b/z.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .w import W\n",
        "b/w.py": "from ..a.x import f\nfrom kit.b.z import *\n",
    }.items():
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text(text)
    graph = import_graph(pkg)
    assert graph["kit.a.x"] == {"kit.a.y"} and graph["kit.a.y"] == {"kit.a.x", "kit.b.z"}
    assert graph["kit.b.z"] == {"kit.b.w"} and graph["kit.b.w"] == {"kit.a.x", "kit.b.z"}
    assert cycles(graph) == {frozenset({"kit.a.x", "kit.a.y", "kit.b.z", "kit.b.w"})}
    assert cycles(room_graph(graph)) == {frozenset({"a", "b"})}


def test_no_import_cycle_between_modules() -> None:
    found = cycles(import_graph(ROOT / "show3d_kit"))
    assert sorted(map(sorted, found - KNOWN_MODULE_CYCLES)) == [], "new import cycles"
    assert sorted(map(sorted, KNOWN_MODULE_CYCLES - found)) == [], "gone: remove from the set"


def test_no_import_cycle_between_rooms() -> None:
    assert cycles(room_graph(import_graph(ROOT / "show3d_kit"))) == set()


def test_models_import_nothing_of_data() -> None:
    graph = import_graph(ROOT / "show3d_kit")
    used = {
        (mod, dep)
        for mod, deps in graph.items()
        if mod.startswith("show3d_kit.models.")
        for dep in deps
        if dep.startswith(("show3d_kit.data.", "show3d_kit.features.")) or dep == "show3d_kit.data"
    }
    assert used == set()


# --- calls that name their arguments: at most 10 parameters outside the CLI's click functions ---

MAX_PARAMETERS = 10

#: Functions still over the limit: none since the request objects of issue 19 (train,
#: train_all, predict, finetune, finetune_all, make_plan, extract). A function not listed
#: over the limit fails, and so does a listed one that is no longer over it.
KNOWN_PARAMETER_OFFENDERS: set[str] = set()


def _is_click_function(rel: str, node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """A command of the CLI: in cli/, decorated by click (its options are its parameters)."""
    return rel.startswith("show3d_kit/cli/") and any(
        ast.unparse(d).startswith("click.") for d in node.decorator_list
    )


def parameter_counts(root: Path) -> dict[str, int]:
    """``path:qualified name`` of every function outside the click commands and its parameter
    count (``self``, ``*args`` and ``**kwargs`` included)."""
    out: dict[str, int] = {}

    def visit(node: ast.AST, rel: str, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if not _is_click_function(rel, child):
                    a = child.args
                    n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
                    n += (a.vararg is not None) + (a.kwarg is not None)
                    key = f"{rel}:{prefix}{child.name}"  # a property's setter shares its name
                    out[key] = max(n, out.get(key, 0))
                visit(child, rel, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, rel, f"{prefix}{child.name}.")
            else:
                visit(child, rel, prefix)

    for path in sorted((root / "show3d_kit").rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        visit(ast.parse(path.read_text(encoding="utf-8")), rel, "")
    return out


def test_parameter_counts_see_methods_and_star_args_but_not_click_commands() -> None:
    counts = parameter_counts(ROOT)
    assert counts["show3d_kit/fullscale/settings.py:StoreSettings.extract_args"] == 1
    assert counts["show3d_kit/cli/main.py:_StderrHandler.stream"] == 2  # the setter's (self, value)
    assert "show3d_kit/cli/fullscale.py:rehearse_cmd" not in counts  # a click command
    assert counts["show3d_kit/paths.py:guard_paths"] == 1


def test_no_function_takes_more_than_10_parameters() -> None:
    over = {name for name, n in parameter_counts(ROOT).items() if n > MAX_PARAMETERS}
    assert sorted(over - KNOWN_PARAMETER_OFFENDERS) == [], "new functions over 10 parameters"
    assert sorted(KNOWN_PARAMETER_OFFENDERS - over) == [], "no longer over: remove from the set"
