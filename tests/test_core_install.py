"""The core install scores and submits without torch (issue 16).

Each scoring and submission command runs twice in a subprocess, once as the full install
has it and once where every module of the optional extras (torch, torchvision, timm,
OpenCV, matplotlib, ...: show3d_kit/extras.py) fails to import, and both give the
same numbers. A command that needs the [train] extra says so in one line and exits 2.
The table of extras is checked against pyproject.toml.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from show3d_kit.exit_codes import BAD_INPUT
from show3d_kit.extras import MODULE_EXTRAS, SCIENCE, TRAIN
from tests import test_split

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))

#: Runs the CLI with ``sys.argv[1]`` (a JSON list of blocked modules) made unimportable.
_KIT = """
import importlib.abc, json, sys
BLOCKED = set(json.loads(sys.argv.pop(1)))
class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked)", name=name)
        return None
sys.meta_path.insert(0, Blocker())
from show3d_kit.cli.main import main
sys.argv[0] = "show3d-kit"
main()
"""

#: Every module an extra brings: none may be needed by the core commands.
EXTRA_MODULES = sorted(MODULE_EXTRAS)


def _kit(
    args: list[str], cwd: Path, blocked: list[str] | tuple[()] = ()
) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-c", _KIT, json.dumps(list(blocked)), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def _name(requirement: str) -> str:
    return re.split(r"[<>=!~ \[;]", requirement, maxsplit=1)[0].lower()


def test_the_extras_table_is_pyprojects() -> None:
    """Each extra of pyproject.toml brings exactly the distributions extras.py names for it,
    and the core dependencies hold none of them."""
    extras = PYPROJECT["project"]["optional-dependencies"]
    for extra in (TRAIN, SCIENCE):
        named = {dist for e, dist in MODULE_EXTRAS.values() if e == extra}
        assert {_name(r) for r in extras[extra]} == named, extra
    core = {_name(r) for r in PYPROJECT["project"]["dependencies"]}
    # scipy: compare's BCa interval (scipy.stats.bootstrap) is scoring, so it is core.
    assert core == {"numpy", "pandas", "pyarrow", "orjson", "click", "scipy"}
    assert not core & {dist for _e, dist in MODULE_EXTRAS.values()}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("core")
    test_split.write_clean(test_split.make_df(), folder / "clean.parquet")
    return folder


def _core_run(folder: Path, blocked: list[str] | tuple[()]) -> dict[str, object]:
    """The scoring and submission loop in ``folder``; what it printed and wrote."""
    folder.mkdir()
    m = "../clean.parquet"
    steps = [
        ["labels", m, "--out", "labels.jsonl"],
        ["baseline", "--kind", "train-mean", "--train", m, "--manifest", m, "--out", "mean.npz"],
        ["baseline", "--kind", "zeros", "--manifest", m, "--out", "zeros.npz"],
        ["ensemble", "mean.npz", "zeros.npz", "--input-weights", "3,1", "--out", "ens.npz"],
        ["evaluate", "ens.npz", "--labels", "labels.jsonl", "--json", "metrics.json", "-q"],
        ["compare", "mean.npz", "zeros.npz", "--labels", "labels.jsonl", "--n-boot", "200"]
        + ["--json", "compare.json"],
        ["package", "ens.npz", "--manifest", m, "--out", "sub.zip"],
        ["validate", "sub.zip", "--manifest", m],
    ]
    printed = []
    for args in steps:
        res = _kit(args, folder, blocked)
        assert res.returncode == 0, (args, res.stderr)
        printed.append(res.stdout.replace(str(folder), "FOLDER"))
    with np.load(folder / "ens.npz", allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files if npz[k].dtype.kind in "fb"}
    with zipfile.ZipFile(folder / "sub.zip") as zf:
        rows = zf.read("predictions.jsonl")
    return {
        "printed": printed,
        "labels": (folder / "labels.jsonl").read_bytes(),
        "arrays": arrays,
        "metrics": json.loads((folder / "metrics.json").read_text()),
        "compare": json.loads((folder / "compare.json").read_text()),
        "rows": rows,
    }


def test_core_commands_give_the_same_numbers_without_the_extras(inputs: Path) -> None:
    core = _core_run(inputs / "core", EXTRA_MODULES)
    assert "valid" in core["printed"][-1]
    if not any(importlib.util.find_spec(m) for m in EXTRA_MODULES):
        return  # the core install itself (.ci/core-floors): a second run would be the same one
    full = _core_run(inputs / "full", ())
    assert core["printed"] == full["printed"]
    assert core["labels"] == full["labels"] and core["rows"] == full["rows"]
    assert core["arrays"].keys() == full["arrays"].keys() and core["arrays"]
    for key, value in full["arrays"].items():
        np.testing.assert_array_equal(core["arrays"][key], value, err_msg=key)
    for name in ("metrics", "compare"):
        drop = ("predictions", "labels", "provenance", "created_utc", "pred_a", "pred_b")
        a = {k: v for k, v in full[name].items() if k not in drop}
        b = {k: v for k, v in core[name].items() if k not in drop}
        assert a == b and a, name
    assert "valid" in core["printed"][-1]


def test_a_command_of_the_train_extra_names_it(inputs: Path, tmp_path: Path) -> None:
    res = _kit(
        ["train", "--variant", "dino_direct", "--config", "pipelines/train/smoke.toml"]
        + ["--train", str(inputs / "clean.parquet"), "--store", str(tmp_path / "store")]
        + ["--out", str(tmp_path / "run")],
        tmp_path,
        EXTRA_MODULES,
    )
    assert res.returncode == BAD_INPUT
    # Whichever module of the extra the command imports first is named (torch, OpenCV, ...).
    lines = res.stderr.splitlines()
    assert len(lines) == 1, lines
    assert re.fullmatch(
        r"error: `show3d-kit train` needs the \[train\] extra \((\S+) is not installed\): "
        r"pip install '\.\[train\]' in the kit's checkout "
        r"\(pip install 'show3d-kit\[train\]' once it is on PyPI\)",
        lines[0],
    ), lines[0]
    assert lines[0].split("(")[1].split()[0] in {d for _e, d in MODULE_EXTRAS.values()}
    assert not (tmp_path / "run").exists()
    # its help needs nothing of the extra
    assert _kit(["train", "--help"], tmp_path, EXTRA_MODULES).returncode == 0


#: What a torch whose CUDA runtime is missing raises while loading.
_BROKEN_LOAD = "libcudart.so.12: cannot open shared object file: No such file or directory"


def test_an_extra_that_is_installed_but_fails_to_load_is_the_environment(
    inputs: Path, tmp_path: Path
) -> None:
    """Every module of the extras present but raising ImportError as it loads (as torch does
    without its CUDA libraries): one line naming the module and its error, exit 2, not a bug."""
    fake = tmp_path / "site"
    for module in EXTRA_MODULES:
        (fake / module).mkdir(parents=True)
        (fake / module / "__init__.py").write_text(f"raise ImportError({_BROKEN_LOAD!r})\n")
    res = subprocess.run(
        [sys.executable, "-m", "show3d_kit.cli.main", "train", "--variant", "dino_direct"]
        + ["--config", "pipelines/train/smoke.toml", "--train", str(inputs / "clean.parquet")]
        + ["--store", str(tmp_path / "store"), "--out", str(tmp_path / "run")],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": os.pathsep.join([str(fake), str(ROOT)])},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == BAD_INPUT, res.stderr
    lines = res.stderr.splitlines()
    assert len(lines) == 1, lines
    m = re.fullmatch(
        r"error: `show3d-kit train` cannot import (\w+): it is installed but fails to load "
        rf"\(ImportError: {re.escape(_BROKEN_LOAD)}\); a problem of this environment, not of "
        r"the kit: repair or reinstall (\S+) \(pip install --force-reinstall \2\)",
        lines[0],
    )
    assert m, lines[0]
    assert MODULE_EXTRAS[m[1]][1] == m[2]
    assert not (tmp_path / "run").exists()


def _caught_in_the_kit(raiser_module: str) -> ImportError:
    """An ImportError raised by code of ``raiser_module`` and caught by code of the kit (the
    traceback starts in the kit, as the CLI's does)."""
    raiser: dict = {"__name__": raiser_module}
    exec("def load():\n    raise ImportError('boom')\n", raiser)
    kit: dict = {"__name__": "show3d_kit.somewhere", "load": raiser["load"]}
    exec(
        "def run():\n    try:\n        load()\n    except ImportError as e:\n        return e\n",
        kit,
    )
    return kit["run"]()


def test_an_import_of_the_kits_own_that_fails_is_still_a_bug() -> None:
    """No third-party code in the traceback: no environment line (the CLI reports a bug)."""
    from show3d_kit.extras import broken_module_line

    assert broken_module_line(_caught_in_the_kit("show3d_kit.models"), "train") is None
    line = broken_module_line(_caught_in_the_kit("torch._C"))
    assert line is not None and line.startswith("this command cannot import torch: ")
