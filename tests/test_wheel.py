"""The built wheel works on its own (issue 16): installed into a fresh venv outside the
checkout and run from a folder outside it, it finds its default configs, and its version
and provenance are its own, not the checkout's.

The wheel is built offline from a copy of the working tree (``pip wheel
--no-build-isolation``: setuptools comes from the running venv, the [test] extra). The
fresh venv sees the running venv's third-party packages through a ``.pth`` file, so no
6.5 GB torch is installed per run; the kit itself is installed with ``--no-deps`` from the
wheel, and each step checks that it is the wheel's copy that runs.
"""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VERSION = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]

#: What the build copies: the working tree without outputs, caches and the venv.
_NOT_SOURCE = shutil.ignore_patterns(
    ".git", ".venv", "work", "results", "build", "dist", "*.egg-info", "__pycache__", ".*cache"
)

#: A mirror small enough to synthesise, ingest, extract and train on in seconds.
TINY_SYNTH = """
width_px = 64
height_px = 80
frames_per_recording = 48
train_subjects = 1
train_recordings = 2
test_recordings = 1
objects = ["mug", "keyboard"]
"""


def _run(args: list[str], cwd: Path, env: dict[str, str]) -> str:
    res = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, f"{args}\n{res.stdout}\n{res.stderr}"
    return res.stdout


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    shutil.copytree(ROOT, src, symlinks=True, ignore=_NOT_SOURCE)
    dist = base / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-build-isolation", "--no-deps", "--no-index"]
        + ["-q", "-w", str(dist), str(src)],
        check=True,
        capture_output=True,
        text=True,
    )
    (wheel,) = dist.glob("show3d_kit-*.whl")
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps"]
        + ["--no-index", str(wheel)],
        check=True,
        capture_output=True,
        text=True,
    )
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    # The running venv's third-party packages, after the fresh venv's own (the kit).
    (Path(purelib) / "third_party.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return venv, env


def test_the_wheel_carries_every_default_config_once() -> None:
    """The files come from pipelines/ (no second copy in the tree)."""
    link = ROOT / "show3d_kit" / "pipelines"
    assert link.is_symlink() and link.resolve() == (ROOT / "pipelines").resolve()


@pytest.mark.slow
@pytest.mark.train
def test_the_installed_wheel_runs_outside_the_checkout(
    wheel_venv: tuple[Path, dict[str, str]], tmp_path: Path
) -> None:
    venv, env = wheel_venv
    work = tmp_path / "outside"
    work.mkdir()
    kit = [str(venv / "bin" / "show3d-kit")]

    # The kit, its configs, version and provenance are the wheel's.
    where = json.loads(
        _run(
            [
                str(venv / "bin" / "python"),
                "-c",
                "import json, show3d_kit; from show3d_kit import provenance, resources;"
                "print(json.dumps([show3d_kit.__file__, str(resources.pipelines_dir()),"
                " show3d_kit.__version__, provenance.git_commit(), resources.source_checkout()]))",
            ],
            work,
            env,
        )
    )
    assert all(Path(p).is_relative_to(venv) for p in where[:2]), where
    assert where[2:] == [VERSION, f"installed {VERSION}", None]
    packaged = sorted(p.relative_to(where[1]).as_posix() for p in Path(where[1]).rglob("*.toml"))
    assert packaged == sorted(
        p.relative_to(ROOT / "pipelines").as_posix() for p in (ROOT / "pipelines").rglob("*.toml")
    )

    assert "dino_direct" in _run(kit + ["models"], work, env)
    (work / "tiny_synth.toml").write_text(TINY_SYNTH)
    _run(
        kit + ["synth", "--out", "mirror", "--config", "tiny_synth.toml", "--workers", "1"],
        work,
        env,
    )
    _run(
        kit
        + ["ingest", "--root", "mirror", "--manifest", "mirror/train_manifest.jsonl"]
        + ["--meshes", "mirror/objects", "--fps", "30", "--out", "raw.parquet"],
        work,
        env,
    )
    _run(
        kit + ["extract", "--manifest", "raw.parquet", "--out", "store", "--workers", "1"],
        work,
        env,
    )
    # pipelines/train/smoke.toml is not in this folder: the option reads the packaged one.
    _run(
        kit
        + ["train", "--variant", "dino_direct", "--config", "pipelines/train/smoke.toml"]
        + ["--train", "raw.parquet", "--store", "store", "--out", "run", "-q"]
        + ["--set", "max_steps=2", "--set", "micro_batch=2", "--set", "global_batch=2"],
        work,
        env,
    )
    run = json.loads((work / "run" / "run.json").read_text())
    assert run["git_commit"] == f"installed {VERSION}"
    assert Path(run["model_config_path"]).is_relative_to(venv)
    _run(
        kit
        + ["predict", "--checkpoint", "run/checkpoint.pt", "--manifest", "raw.parquet"]
        + ["--store", "store", "--out", "pred.npz", "--allow-incomplete"],
        work,
        env,
    )
    _run(kit + ["labels", "raw.parquet", "--out", "labels.jsonl"], work, env)
    table = _run(kit + ["evaluate", "pred.npz", "--labels", "labels.jsonl", "-q"], work, env)
    assert "ADE" in table
    _run(kit + ["package", "pred.npz", "--manifest", "raw.parquet", "--out", "sub.zip"], work, env)
    assert json.loads((work / "sub.json").read_text())["git_commit"] == f"installed {VERSION}"
    assert "valid" in _run(kit + ["validate", "sub.zip", "--manifest", "raw.parquet"], work, env)
    with zipfile.ZipFile(work / "sub.zip") as zf:
        assert zf.namelist() == ["predictions.jsonl"]
