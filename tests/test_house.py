"""House rules checked over the whole tree: light command start-up, long modules and functions
that say why they are one topic, rooms of at most 15 modules with one name for one thing and a
docstring of what they may import, no import cycle (between modules or rooms), models/ free of
data/, scoring free of torch, at most 10 parameters."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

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


# --- sizes: a module over 400 lines or a function over 100 says why it is one topic ---

MAX_FUNCTION_LINES = 100
MAX_MODULE_LINES = 400
#: What a long module's (or function's) docstring says: why it is one topic, not several.
ONE_TOPIC = "One topic:"

#: The modules over 400 lines (package paths), each with ``One topic: ...`` in its
#: docstring. A long module not listed fails, and so does a listed one that is not long.
LONG_MODULES: set[str] = {"show3d_kit/datasets/field_dataset.py"}

#: The functions over 100 lines (``path:qualified name``), each with ``One topic: ...`` in
#: its docstring; the same two-way check.
LONG_FUNCTIONS: set[str] = set()


def long_modules(root: Path) -> dict[str, bool]:
    """Every module of ``root/show3d_kit`` over the line limit, and whether its docstring
    says why it is one topic."""
    out = {}
    for path in sorted((root / "show3d_kit").rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        if len(text.splitlines()) > MAX_MODULE_LINES:
            doc = ast.get_docstring(ast.parse(text)) or ""
            out[path.relative_to(root).as_posix()] = ONE_TOPIC in doc
    return out


def functions_of(root: Path) -> Iterator[tuple[str, str, ast.FunctionDef | ast.AsyncFunctionDef]]:
    """Every function of ``root/show3d_kit`` (methods and nested ones too): its module's path,
    its qualified name and its node."""

    def visit(node: ast.AST, rel: str, prefix: str) -> Iterator[tuple[str, str, Any]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield rel, f"{prefix}{child.name}", child
                yield from visit(child, rel, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                yield from visit(child, rel, f"{prefix}{child.name}.")
            else:
                yield from visit(child, rel, prefix)

    for path in sorted((root / "show3d_kit").rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        yield from visit(ast.parse(path.read_text(encoding="utf-8")), rel, "")


def long_functions(root: Path) -> dict[str, bool]:
    """``path:qualified name`` of every function over the line limit, and whether its
    docstring says why it is one topic."""
    return {
        f"{rel}:{name}": ONE_TOPIC in (ast.get_docstring(node) or "")
        for rel, name, node in functions_of(root)
        if node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES
    }


def test_the_size_checks_see_long_modules_and_functions(tmp_path: Path) -> None:
    """A long module or function is found, and so is whether it says why it is one topic."""
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    texts = {
        "short.py": '"""Short."""\n',
        "long_said.py": f'"""Long. {ONE_TOPIC} one table."""\n' + "y = 1\n" * MAX_MODULE_LINES,
        "long_silent.py": '"""Long."""\n' + "y = 1\n" * MAX_MODULE_LINES,
        "funcs.py": (
            f'class A:\n    def f(self):\n        """{ONE_TOPIC} one loop."""\n'
            + body.replace("    ", "        ")
            + "\n\ndef g():\n"
            + body
            + "\n"
        ),
    }
    for name, text in texts.items():
        (tmp_path / "show3d_kit" / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "show3d_kit" / name).write_text(text)
    assert long_modules(tmp_path) == {
        "show3d_kit/long_said.py": True,
        "show3d_kit/long_silent.py": False,
    }
    assert long_functions(tmp_path) == {
        "show3d_kit/funcs.py:A.f": True,
        "show3d_kit/funcs.py:g": False,
    }


def test_a_long_module_says_why_it_is_one_topic() -> None:
    found = long_modules(ROOT)
    assert sorted(set(found) - LONG_MODULES) == [], "long modules: list them in LONG_MODULES"
    assert sorted(LONG_MODULES - set(found)) == [], "no longer long: remove from LONG_MODULES"
    assert sorted(p for p, said in found.items() if not said) == [], (
        f"docstring lacks {ONE_TOPIC!r}"
    )


def test_a_long_function_says_why_it_is_one_topic() -> None:
    found = long_functions(ROOT)
    assert sorted(set(found) - LONG_FUNCTIONS) == [], "long functions: list them in LONG_FUNCTIONS"
    assert sorted(LONG_FUNCTIONS - set(found)) == [], "no longer long: remove from LONG_FUNCTIONS"
    assert sorted(p for p, said in found.items() if not said) == [], (
        f"docstring lacks {ONE_TOPIC!r}"
    )


# --- rooms: at most 15 modules each, one name for one thing, a docstring that says what
# --- the room holds and what it may import (docs/development.md, "Layout") ---

MAX_ROOM_MODULES = 15


def rooms(package_root: Path) -> dict[str, list[str]]:
    """Each room (a package, sub-rooms included, the top level too) and its own modules."""
    out: dict[str, list[str]] = {}
    for init in sorted(package_root.rglob("__init__.py")):
        room = init.parent.relative_to(package_root.parent).as_posix()
        out[room] = sorted(p.stem for p in init.parent.glob("*.py") if p.name != "__init__.py")
    return out


def test_no_room_holds_more_than_15_modules() -> None:
    sizes = {room: len(mods) for room, mods in rooms(ROOT / "show3d_kit").items()}
    assert {room: n for room, n in sizes.items() if n > MAX_ROOM_MODULES} == {}


#: Names that two modules (or a module and a room) share because they are one concept in
#: parallel rooms: the name -> the paths that share it, and why. A new sharing fails, and
#: so does a listed one that is gone. Besides these, ``cli/<area>.py`` may share its name
#: with the room ``<area>/`` whose commands it holds (the CLI is a parallel room of thin
#: faces, one module per area: cli/data.py, cli/training.py, cli/synth.py, ...).
SHARED_NAMES: dict[str, tuple[set[str], str]] = {
    "page": (
        {"show3d_kit/leaderboard/page.py", "show3d_kit/report/page.py"},
        "each room's HTML page (the board's and the report's), in the report's one style",
    ),
    "schema": (
        {"show3d_kit/data/schema.py", "show3d_kit/leaderboard/schema.py"},
        "each room's stored format: the parquet manifests' columns, the leaderboard's tables",
    ),
    "config": (
        {
            "show3d_kit/config.py",
            "show3d_kit/clean/config.py",
            "show3d_kit/data/synth/config.py",
            "show3d_kit/science/config.py",
            "show3d_kit/training/config.py",
        },
        "configuration from a pipelines/ TOML file: the top-level module loads any config "
        "into a frozen dataclass that refuses unknown keys, each room's config.py is its "
        "dataclass and default file",
    ),
    "clean": (
        {"show3d_kit/clean/", "show3d_kit/clean/clean.py"},
        "the room's main stage (`show3d-kit clean`) named as its room",
    ),
    "report": (
        {"show3d_kit/report/", "show3d_kit/report/report.py", "show3d_kit/cli/report.py"},
        "the room's main stage (make_report) named as its room; cli/report.py its command",
    ),
    "plan": (
        {"show3d_kit/planning/plan.py", "show3d_kit/cli/plan.py"},
        "the compute plan and its command `show3d-kit plan`",
    ),
    "finetune": (
        {"show3d_kit/experiments/finetune.py", "show3d_kit/cli/finetune.py"},
        "the experts' fine-tuning and its command `show3d-kit finetune`",
    ),
}


def shared_names(package_root: Path) -> dict[str, set[str]]:
    """Every name that more than one module or room of the package carries, and where."""
    where: dict[str, set[str]] = {}
    for path in sorted(package_root.rglob("*.py")):
        rel = path.relative_to(package_root.parent).as_posix()
        if path.name == "__init__.py":
            if path.parent != package_root:
                where.setdefault(path.parent.name, set()).add(rel.removesuffix("__init__.py"))
        else:
            where.setdefault(path.stem, set()).add(rel)
    return {name: paths for name, paths in where.items() if len(paths) > 1}


def is_cli_face(paths: set[str]) -> bool:
    """``{show3d_kit/cli/X.py, show3d_kit/.../X/}``: the commands of room X and the room."""
    faces = {p for p in paths if p.startswith("show3d_kit/cli/") and p.endswith(".py")}
    return len(faces) == 1 and len(paths) == 2 and all(p.endswith("/") for p in paths - faces)


def test_a_cli_face_is_the_cli_module_and_its_room_only() -> None:
    assert is_cli_face({"show3d_kit/cli/synth.py", "show3d_kit/data/synth/"})
    assert not is_cli_face({"show3d_kit/cli/store.py", "show3d_kit/features/store.py"})
    assert not is_cli_face({"show3d_kit/cli/data.py", "show3d_kit/data/", "show3d_kit/x/data.py"})


def test_no_module_name_for_two_things() -> None:
    found = {n: p for n, p in shared_names(ROOT / "show3d_kit").items() if not is_cli_face(p)}
    expected = {name: paths for name, (paths, _why) in SHARED_NAMES.items()}
    assert {n: sorted(p) for n, p in found.items() if expected.get(n) != p} == {}, (
        "a name shared by two modules: rename one, or list it in SHARED_NAMES with the reason"
    )
    assert sorted(set(expected) - set(found)) == [], "no longer shared: remove from SHARED_NAMES"


MAY_IMPORT = "It may import"


def allowed_rooms(doc: str) -> set[str] | None:
    """The rooms a room's docstring lets it import: the ``x/`` names of its sentence that
    starts with "It may import", up to its first ``;`` or full stop (``every room``: None)."""
    sentence = re.split(r";|\.(?:\s|$)", doc.split(MAY_IMPORT, 1)[1].replace("\n", " "))[0]
    if sentence.strip().startswith("every room"):
        return None
    return set(re.findall(r"([a-z_]+)/", sentence))


def test_every_room_says_what_it_holds_and_what_it_may_import() -> None:
    """Every room's ``__init__`` says what it holds and, in a sentence "It may import ...",
    which rooms; the room imports no other (the top-level modules are every room's)."""
    package_root = ROOT / "show3d_kit"
    graph = import_graph(package_root)
    top_modules = {f"show3d_kit.{p.stem}" for p in package_root.glob("*.py")}
    wrong = {}
    for room in rooms(package_root):
        if room == "show3d_kit":
            continue
        doc = ast.get_docstring(ast.parse((ROOT / room / "__init__.py").read_text())) or ""
        if MAY_IMPORT not in doc or len(doc.split(MAY_IMPORT)[0].split()) < 5:
            wrong[room] = "no sentence of what it holds and what it may import"
            continue
        allowed = allowed_rooms(doc)
        dotted = room.replace("/", ".")
        used = {
            room_of(dep)
            for mod, deps in graph.items()
            if mod == dotted or mod.startswith(dotted + ".")
            for dep in deps
            if dep != dotted and not dep.startswith(dotted + ".") and dep not in top_modules
        }
        if allowed is not None and used - allowed:
            wrong[room] = f"imports {sorted(used - allowed)} beyond its docstring's list"
    assert wrong == {}


def test_the_may_import_sentence_is_read_as_written() -> None:
    doc = "The x. It may import data/, geometry/ and the top-level modules; never models/."
    assert allowed_rooms(doc) == {"data", "geometry"}
    assert allowed_rooms("Faces. It may import every room (lazily).") is None


@pytest.mark.train
def test_the_report_leaves_matplotlib_global_state_alone(tmp_path):
    """Plots draw on Figure objects: importing and drawing neither loads pyplot nor picks a backend."""
    code = f"""
import sys
import matplotlib
before = matplotlib.rcParams._get_backend_or_none()
from collections.abc import Iterator
from pathlib import Path
from typing import Any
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
def test_the_makefile_and_the_rehearsal_read_one_store_settings_file(
    scale: str, tmp_path: Path
) -> None:
    """`make ... SCALE=full` and `show3d-kit rehearse` extract the store of pipelines/store.toml."""
    from show3d_kit.data.store_settings import load_store_settings, parse_store_size

    settings = load_store_settings(scale)
    printed = _make_value(
        "--eval",
        "print-%: ; @echo $($*)",
        "print-store_size_args",
        "print-STORE_FORMAT",
        f"SCALE={scale}",
    )
    assert printed.split() == [*settings.size_args(), settings.format]
    assert parse_store_size(settings.size_text) == (settings.max_side_px, settings.size_px)
    # an empty OUT: the dry run prints every step, whatever this checkout's work/ holds
    make_extract = _make_value("-n", "data", f"SCALE={scale}", f"OUT={tmp_path}", "STAMP=")
    assert " ".join(settings.extract_args()) in make_extract
    if scale == "full":
        from show3d_kit.fullscale.rehearse import stages

        extract = dict(stages(ROOT / "work" / "r", global_batch=1, shrink=False))["extract"]
        assert " ".join(settings.extract_args()) in " ".join(extract)
        # the input of every full-scale row (512x512, 224x224 for ResNet-50): never resized up
        assert (settings.size_px, settings.format) == ((512, 512), "jpeg")
    else:
        assert (settings.max_side_px, settings.format) == (256, "npy")


def test_a_store_size_given_on_the_make_line_wins(tmp_path: Path) -> None:
    out = f"OUT={tmp_path}"  # empty: the dry run prints every step
    line = _make_value("-n", "data", "SCALE=full", "STORE_SIZE=640", out, "STAMP=")
    assert "--max-side 640 --format jpeg" in line
    line = _make_value("-n", "data", "STORE_SIZE=320x384", out, "STAMP=")
    assert "--size 320x384 --format npy" in line
    # the variable's old name would be ignored: refused with its new name
    old = subprocess.run(
        ["make", "-n", "data", "MAX_SIDE=640", f"PYTHON={sys.executable}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert old.returncode != 0 and "MAX_SIDE is now STORE_SIZE" in old.stderr


def test_store_settings_refuse_unknown_keys_and_scales(tmp_path: Path) -> None:
    from show3d_kit.data.store_settings import load_store_settings
    from show3d_kit.errors import KitError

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
    path.write_text(body + 'format = "jpeg"\nsize_px = [512, 512]\n')
    with pytest.raises(KitError, match="one of max_side_px or size_px"):
        load_store_settings("full", path)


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
        if dep.startswith(("show3d_kit.data.", "show3d_kit.features.", "show3d_kit.datasets."))
        or dep in ("show3d_kit.data", "show3d_kit.features", "show3d_kit.datasets")
    }
    assert used == set()


def imports_torch(path: Path) -> bool:
    """Whether a module names torch (or a library built on it) in any import of its AST."""
    torchy = ("torch", "torchvision", "timm")
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] in torchy for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and not node.level:
            if (node.module or "").split(".")[0] in torchy:
                return True
    return False


def test_scoring_imports_nothing_of_torch() -> None:
    """evaluation/ and submission/, and every kit module they reach, import no torch (not
    even inside a function): the core scores on an install without the ``train`` extra."""
    package_root = ROOT / "show3d_kit"
    graph = import_graph(package_root)
    paths = {module_name(p, package_root): p for p in package_root.rglob("*.py")}
    todo = [m for m in graph if m.startswith(("show3d_kit.evaluation", "show3d_kit.submission"))]
    seen: set[str] = set()
    while todo:
        mod = todo.pop()
        if mod not in seen:
            seen.add(mod)
            todo.extend(graph[mod])
    assert sorted(m for m in seen if imports_torch(paths[m])) == []
    assert imports_torch(package_root / "training" / "loop.py")  # the check can fail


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
    for rel, name, node in functions_of(root):
        if not _is_click_function(rel, node):
            a = node.args
            n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
            n += (a.vararg is not None) + (a.kwarg is not None)
            key = f"{rel}:{name}"  # a property's setter shares its name
            out[key] = max(n, out.get(key, 0))
    return out


def test_parameter_counts_see_methods_and_star_args_but_not_click_commands() -> None:
    counts = parameter_counts(ROOT)
    assert counts["show3d_kit/data/store_settings.py:StoreSettings.extract_args"] == 1
    assert counts["show3d_kit/cli/main.py:_StderrHandler.stream"] == 2  # the setter's (self, value)
    assert "show3d_kit/cli/fullscale.py:rehearse_cmd" not in counts  # a click command
    assert counts["show3d_kit/paths.py:guard_paths"] == 1


def test_no_function_takes_more_than_10_parameters() -> None:
    over = {name for name, n in parameter_counts(ROOT).items() if n > MAX_PARAMETERS}
    assert sorted(over - KNOWN_PARAMETER_OFFENDERS) == [], "new functions over 10 parameters"
    assert sorted(KNOWN_PARAMETER_OFFENDERS - over) == [], "no longer over: remove from the set"


# --- docs/development.md: its layout is the tree's, its benchmark list the folder's ---


def documented_layout(text: str) -> dict[str, set[str]]:
    """The entries of the first code block under "## Layout": ``package`` (the rooms and
    top-level modules of ``show3d_kit/``, as paths below it: ``data/``, ``data/synth/``,
    ``errors.py``) and ``repository`` (the other top-level folders)."""
    block = text.split("## Layout", 1)[1].split("```", 2)[1]
    out: dict[str, set[str]] = {"package": set(), "repository": set()}
    stack: list[str] = []
    for line in block.splitlines():
        if not line.strip():
            continue
        depth = (len(line) - len(line.lstrip(" "))) // 2
        name = line.split()[0]
        stack[depth:] = [name]
        if depth == 0:
            if name != "show3d_kit/":
                out["repository"].add(name)
        elif stack[0] == "show3d_kit/":
            out["package"].add("".join(stack[1:]))
    return out


def package_layout(package_root: Path) -> set[str]:
    """The rooms (sub-rooms included) and the top-level modules of the package."""
    found = {p.name for p in package_root.glob("*.py") if p.name != "__init__.py"}
    for init in package_root.rglob("__init__.py"):
        if init.parent != package_root:
            found.add(init.parent.relative_to(package_root).as_posix() + "/")
    return found


def test_the_layout_reader_sees_rooms_sub_rooms_and_modules() -> None:
    text = "## Layout\n\n```\nshow3d_kit/\n  a.py  x\n  b/    y\n    c/  z\n  d/\ndocs/ w\n```\n"
    assert documented_layout(text) == {
        "package": {"a.py", "b/", "b/c/", "d/"},
        "repository": {"docs/"},
    }


def test_development_md_layout_is_the_tree() -> None:
    doc = documented_layout((ROOT / "docs" / "development.md").read_text(encoding="utf-8"))
    tree = package_layout(ROOT / "show3d_kit")
    assert sorted(tree - doc["package"]) == [], "in the tree, missing from docs/development.md"
    assert sorted(doc["package"] - tree) == [], "in docs/development.md, not in the tree"
    assert sorted(d for d in doc["repository"] if not (ROOT / d).is_dir()) == []


def test_development_md_names_every_benchmark() -> None:
    text = (ROOT / "docs" / "development.md").read_text(encoding="utf-8")
    scripts = sorted(p.name for p in (ROOT / "benchmarks").glob("bench_*.py"))
    assert [name for name in scripts if f"`{name}`" not in text] == []
