"""The machine a number was computed on: CPU model, threads, the torch and numpy builds and
the kernels they chose.

The smoke-scale numbers are bit-identical on one machine and one thread count but not across
CPUs (docs/results/smoke.md), so every results page the kit writes names the machine with
:func:`machine_line`. It imports torch only when torch is installed; the scoring core
(evaluation/, submission/) does not import this module.
"""

from __future__ import annotations

import datetime as _dt
import importlib.util
import os
import platform
import re
import sys
from pathlib import Path
from typing import Any

from show3d_kit.provenance import git_commit

#: Environment variables that change which kernels or how many threads compute a number.
KERNEL_ENV = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "OPENBLAS_CORETYPE",
    "ATEN_CPU_CAPABILITY",
    "ONEDNN_MAX_CPU_ISA",
    "MKL_ENABLE_INSTRUCTIONS",
    "MKL_CBWR",
)


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux), else what the platform says."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def _numpy_build() -> dict[str, Any]:
    import numpy as np

    out: dict[str, Any] = {"version": np.__version__}
    try:
        config = np.show_config(mode="dicts")
        blas = config["Build Dependencies"]["blas"]
        out["blas"] = f"{blas.get('name', '?')} {blas.get('version', '')}".strip()
        out["simd_found"] = list(config.get("SIMD Extensions", {}).get("found", []))
    except Exception:  # noqa: BLE001 - an older numpy without mode="dicts": version only
        pass
    if _installed("threadpoolctl"):
        from threadpoolctl import threadpool_info

        out["threadpools"] = [
            {k: pool.get(k) for k in ("internal_api", "version", "architecture", "num_threads")}
            for pool in threadpool_info()
        ]
    return out


def _torch_build() -> dict[str, Any] | None:
    """torch's build and the kernels it picked here; None without torch (the core install)."""
    if "torch" not in sys.modules and not _installed("torch"):
        return None
    try:
        import torch
    except Exception as err:  # noqa: BLE001 - a broken torch is described, not raised
        return {"error": f"{type(err).__name__}: {err}"}
    config = torch.__config__.show()
    blas = re.search(r"BLAS_INFO=(\w+)", config)
    onednn = re.search(r"(?:MKL-DNN|oneDNN)\S* (v[\d.]+)", config)
    out = {
        "version": torch.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "threads": torch.get_num_threads(),
        "blas": blas.group(1) if blas else "?",
        "onednn": onednn.group(1) if onednn and torch.backends.mkldnn.is_available() else "off",
    }
    if torch.cuda.is_available():
        out["cuda_device"] = torch.cuda.get_device_name(0)
    return out


def machine() -> dict[str, Any]:
    """The machine computing now: CPU model, logical CPUs, torch's and numpy's builds, and
    the environment variables that choose kernels or thread counts (those set)."""
    return {
        "cpu_model": cpu_model(),
        "logical_cpus": os.cpu_count(),
        "python": platform.python_version(),
        "torch": _torch_build(),
        "numpy": _numpy_build(),
        "env": {k: os.environ[k] for k in KERNEL_ENV if k in os.environ},
    }


def machine_line(info: dict[str, Any] | None = None) -> str:
    """One line for a results page: ``AMD EPYC, 2 logical CPUs; torch 2.14.1+cu130 (CPU
    kernels AVX2, 2 threads, BLAS mkl, oneDNN v3.12.0); numpy 2.3.5 (BLAS scipy-openblas
    0.3.31.188.0, SIMD X86_V3)``, plus the kernel variables that are set."""
    info = machine() if info is None else info
    parts = [f"{info['cpu_model']}, {info['logical_cpus']} logical CPUs"]
    torch_info = info.get("torch")
    if torch_info and "error" in torch_info:
        parts.append(f"torch not importable ({torch_info['error']})")
    elif torch_info:
        gpu = f", GPU {torch_info['cuda_device']}" if torch_info.get("cuda_device") else ""
        parts.append(
            f"torch {torch_info['version']} (CPU kernels {torch_info['cpu_capability']}, "
            f"{torch_info['threads']} threads, BLAS {torch_info['blas']}, "
            f"oneDNN {torch_info['onednn']}{gpu})"
        )
    np_info = info["numpy"]
    details = [f"BLAS {np_info['blas']}"] if np_info.get("blas") else []
    if np_info.get("simd_found"):
        details.append("SIMD " + " ".join(np_info["simd_found"]))
    for pool in np_info.get("threadpools", []):
        details.append(
            f"{pool['internal_api']} {pool['architecture'] or ''} {pool['num_threads']} threads"
        )
    parts.append(f"numpy {np_info['version']}" + (f" ({', '.join(details)})" if details else ""))
    if info.get("env"):
        parts.append(" ".join(f"{k}={v}" for k, v in info["env"].items()))
    return "; ".join(parts)


def results_stamp(info: dict[str, Any] | None = None) -> str:
    """What a results page says of its table: commit, UTC date and time, machine."""
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    commit = re.sub(r"^([0-9a-f]{12})[0-9a-f]{28}", r"\1", git_commit())
    return f"Commit {commit}, {now}; machine: {machine_line(info)}."
