"""The peak memory of one training micro-batch, measured (`show3d-kit plan --measure-memory`).

The default estimate (seconds, on fake tensors) is :mod:`show3d_kit.planning.step_cost`'s.

Measured (``plan --measure-memory``, in a fresh process each, so that one variant's peak
does not hide another's):

- on a GPU (``cuda``): the config's micro-batch through two optimizer steps (forward
  under bf16 autocast as the training loop, backward, AdamW step), and
  ``torch.cuda.max_memory_allocated``: weights, gradients, AdamW states and
  activations together, exactly;
- on the CPU (minutes per full-scale row): one forward + backward at micro-batch 1 in
  float32 after a first one (which starts the thread pools and kernel caches), the
  process's peak resident set (``VmHWM``, reset just before; every allocation from
  64 KiB on mapped by itself, so that freed tensors leave the resident set) less its
  resident set before; the gradients (one float32 copy of the weights) are taken out,
  leaving the activations of one sample, which are scaled to the micro-batch and added
  to the weights, gradients and AdamW states (16 bytes per float32 parameter). The CPU
  keeps the activations in float32, where a GPU under bf16 autocast keeps most in bf16:
  an upper bound of a GPU's need.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import resource
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from show3d_kit.planning.step_cost import step_batch

#: Weights, gradients and AdamW's two moments, float32.
STATIC_BYTES_PER_PARAM_BYTE = 4


#: ``mallopt``'s parameter of the mmap threshold (glibc's ``M_MMAP_THRESHOLD``).
_M_MMAP_THRESHOLD = -3
#: Allocations from this size on are mapped and unmapped on their own when measuring.
_MMAP_THRESHOLD_BYTES = 64 * 1024


def _return_freed_memory() -> None:
    """Map every allocation from :data:`_MMAP_THRESHOLD_BYTES` on by itself (glibc), so that
    the resident set falls as soon as a tensor is freed and its peak is the tensors' peak."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES)
        libc.malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: the peak may hold freed memory
        pass


def _rss_bytes() -> int:
    with open("/proc/self/statm", encoding="ascii") as f:
        return int(f.read().split()[1]) * resource.getpagesize()


def _reset_peak() -> bool:
    """Reset the process's peak resident set (Linux ``clear_refs`` 5); False where unsupported."""
    try:
        Path("/proc/self/clear_refs").write_text("5", encoding="ascii")
        return True
    except OSError:
        return False


def _peak_rss_bytes() -> int:
    try:
        for line in Path("/proc/self/status").read_text(encoding="ascii").splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _param_bytes(model: torch.nn.Module) -> int:
    return sum(p.numel() * p.element_size() for p in model.parameters())


def _measure_cpu(model: torch.nn.Module, micro_batch: int) -> dict[str, Any]:
    model.train()
    _return_freed_memory()
    batch = step_batch(model, 1, torch.device("cpu"))
    for _pass in range(2):  # the first pass starts thread pools and kernel caches
        model.zero_grad(set_to_none=True)
        _return_freed_memory()
        before = _rss_bytes()
        exact = _reset_peak()
        started = time.perf_counter()
        outputs = model(batch)
        loss, _ = model.loss(batch, outputs)
        loss.backward()
        seconds = time.perf_counter() - started
        peak = _peak_rss_bytes()
        del outputs, loss
    params = _param_bytes(model)
    activations = max(0, peak - before - params)
    static = STATIC_BYTES_PER_PARAM_BYTE * params
    return {
        "peak_memory_bytes": static + micro_batch * activations,
        "memory_device": "cpu",
        "memory_method": (
            "measured on the CPU at micro-batch 1 (float32 peak RSS of one forward + backward,"
            f" gradients taken out), activations scaled to micro-batch {micro_batch},"
            " plus weights, gradients and AdamW states (16 B/param)"
            + ("" if exact else "; peak RSS not resettable here: ru_maxrss")
        ),
        "memory_micro_batch": micro_batch,
        "activation_bytes_per_sample": activations,
        "static_bytes": static,
        "cpu_peak_rss_bytes": peak,
        "cpu_seconds_forward_backward": seconds,
    }


def _measure_cuda(model: torch.nn.Module, micro_batch: int, bf16: bool) -> dict[str, Any]:
    device = torch.device("cuda")
    model.to(device).train()
    batch = step_batch(model, micro_batch, device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-6)
    torch.cuda.synchronize()
    torch.cuda.reset_peak_memory_stats()
    started = time.perf_counter()
    for _ in range(2):  # the second step holds the AdamW states as well
        optimizer.zero_grad(set_to_none=True)
        with torch.autocast(device_type="cuda", dtype=torch.bfloat16, enabled=bf16):
            outputs = model(batch)
            loss, _ = model.loss(batch, outputs)
        loss.float().backward()
        optimizer.step()
    torch.cuda.synchronize()
    return {
        "peak_memory_bytes": int(torch.cuda.max_memory_allocated()),
        "memory_device": torch.cuda.get_device_name(),
        "memory_method": (
            f"measured on the GPU: torch.cuda.max_memory_allocated over two optimizer steps at"
            f" micro-batch {micro_batch}{' under bf16 autocast' if bf16 else ''}"
        ),
        "memory_micro_batch": micro_batch,
        "gpu_seconds_per_step": (time.perf_counter() - started) / 2,
    }


def measure_memory(
    variant: str, model_config: dict[str, Any], train_config: dict[str, Any], device: str
) -> dict[str, Any]:
    """Build ``variant`` (random initialisation) and measure one micro-batch (run in a child)."""
    from show3d_kit.config import from_dict
    from show3d_kit.models.model_config import ModelConfig
    from show3d_kit.models.registry import build_model
    from show3d_kit.training.config import TrainConfig

    torch.manual_seed(0)
    config = from_dict(ModelConfig, dict(model_config))
    train = from_dict(TrainConfig, dict(train_config))
    model = build_model(variant, replace(config, weights=None))
    use_cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
    if use_cuda:
        return _measure_cuda(model, train.micro_batch, train.bf16)
    return _measure_cpu(model, train.micro_batch)


def measure_in_subprocess(
    variant: str, model_config: dict[str, Any], train_config: dict[str, Any], device: str
) -> dict[str, Any]:
    """:func:`measure_memory` in a fresh process (its own peak: memory that an earlier
    measurement freed would otherwise be reused unseen). The processes come from a fork
    server that has imported torch and the models once but never computed (a fork of
    a process whose thread pools ran can hang)."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(
        ["torch", "show3d_kit.planning.memory", "show3d_kit.models.registry"]
    )
    with ctx.Pool(1) as pool:
        return pool.apply(measure_memory, (variant, model_config, train_config, device))
