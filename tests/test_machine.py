"""The machine a number was computed on (show3d_kit/machine.py): what it records, the
line every results page and the demo summary print, and that the core stays torch-free."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from show3d_kit.machine import KERNEL_ENV, cpu_model, machine, machine_line, results_stamp
from show3d_kit.summary import summary_lines

ROOT = Path(__file__).resolve().parents[1]

#: machine() in a process where torch cannot be imported; prints it and whether torch loaded.
_NO_TORCH = """
import importlib.abc, json, sys
class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "torch":
            raise ModuleNotFoundError(f"No module named {name!r} (blocked)", name=name)
        return None
sys.meta_path.insert(0, Blocker())
from show3d_kit.machine import machine, machine_line
info = machine()
print(json.dumps({"info": info, "line": machine_line(info), "torch": "torch" in sys.modules}))
"""


def test_the_record_names_this_cpu_and_the_builds(monkeypatch: pytest.MonkeyPatch) -> None:
    torch = pytest.importorskip("torch")
    for name in KERNEL_ENV:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", torch.backends.cpu.get_cpu_capability().lower())
    info = machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        names = [ln for ln in cpuinfo.read_text().splitlines() if ln.startswith("model name")]
        assert info["cpu_model"] == names[0].split(":", 1)[1].strip() == cpu_model()
    assert info["logical_cpus"] == os.cpu_count()
    assert info["numpy"]["version"] == np.__version__
    assert info["torch"]["version"] == torch.__version__
    assert info["torch"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert info["torch"]["threads"] == torch.get_num_threads()
    assert info["torch"]["blas"] in torch.__config__.show()
    assert info["env"] == {"ATEN_CPU_CAPABILITY": os.environ["ATEN_CPU_CAPABILITY"]}
    line = machine_line(info)
    for part in (
        info["cpu_model"],
        f"{os.cpu_count()} logical CPUs",
        f"torch {torch.__version__}",
        f"CPU kernels {torch.backends.cpu.get_cpu_capability()}",
        f"{torch.get_num_threads()} threads",
        f"numpy {np.__version__}",
        f"ATEN_CPU_CAPABILITY={os.environ['ATEN_CPU_CAPABILITY']}",
    ):
        assert part in line, part
    assert "\n" not in line


def test_a_recorded_machine_is_described_as_recorded() -> None:
    info = {
        "cpu_model": "Some CPU 9000",
        "logical_cpus": 64,
        "torch": {
            "version": "9.9",
            "cpu_capability": "AVX512",
            "threads": 32,
            "blas": "mkl",
            "onednn": "v3.1",
            "cuda_device": "NVIDIA H100",
        },
        "numpy": {"version": "3.0", "blas": "openblas 0.3", "simd_found": ["X86_V4"]},
        "env": {},
    }
    assert machine_line(info) == (
        "Some CPU 9000, 64 logical CPUs; torch 9.9 (CPU kernels AVX512, 32 threads, BLAS mkl, "
        "oneDNN v3.1, GPU NVIDIA H100); numpy 3.0 (BLAS openblas 0.3, SIMD X86_V4)"
    )
    stamp = results_stamp(info)
    assert stamp.startswith("Commit ") and stamp.endswith("machine: " + machine_line(info) + ".")


def test_without_torch_the_machine_is_described_without_importing_it() -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", _NO_TORCH], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["torch"] is False
    assert out["info"]["torch"] is None
    assert "torch" not in out["line"] and f"numpy {np.__version__}" in out["line"]


def test_the_demo_summary_prints_the_machine(tmp_path: Path) -> None:
    lines = summary_lines(tmp_path, tmp_path / "none.zip")
    assert [ln for ln in lines if ln.startswith("machine ")] == [
        f"machine          {machine_line()}"
    ]
