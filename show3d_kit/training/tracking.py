"""What each logged step measures beside the losses, and the optional TensorBoard writer.

:class:`StepClock` times one optimizer step: its wall time, the part of it spent
waiting for the loader (``next`` on the batch iterator), and so the samples per
second and the data-wait share. :func:`peak_memory_bytes` is CUDA's peak allocated
memory on a GPU, the process's peak resident set on the CPU. None of it syncs the
device: the step's one sync stays in the loop.

:class:`TensorBoardWriter` (the ``track`` extra: ``pip install '.[track]'``)
writes every logged number of a run as a scalar into the run's own log folder; a
``train-all`` gives each run a folder under one root, so ``tensorboard --logdir ROOT``
shows them side by side. Without a log folder nothing is imported or written.
"""

from __future__ import annotations

import resource
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from show3d_kit import strict_json
from show3d_kit.errors import KitError
from show3d_kit.extras import install_hint


def log_json_line(line: dict[str, Any]) -> str:
    """One ``log.jsonl`` line as strict JSON: a non-finite number (a diverging loss) is
    written as null and its key listed in ``non_finite``, never as a bare NaN/Infinity."""
    doc, non_finite = strict_json.finite_or_null(line)
    if non_finite:
        doc["non_finite"] = non_finite
    return strict_json.dumps(doc, indent=None) + "\n"


class StepClock:
    """Wraps the batch iterator; ``lap()`` ends a step and returns its timings."""

    def __init__(self, batches: Iterator[dict[str, Any]]) -> None:
        self._batches = batches
        self._wait_s = 0.0
        self._start = time.perf_counter()

    def __iter__(self) -> StepClock:
        return self

    def __next__(self) -> dict[str, Any]:
        t = time.perf_counter()
        try:
            return next(self._batches)
        finally:
            self._wait_s += time.perf_counter() - t

    def lap(self, samples: int) -> dict[str, float]:
        """The step since the last lap: ``step_time_s``, ``samples_per_s``, ``data_wait_share``."""
        now = time.perf_counter()
        step_s = max(now - self._start, 1e-9)
        out = {
            "step_time_s": step_s,
            "samples_per_s": samples / step_s,
            "data_wait_s": self._wait_s,
            "data_wait_share": min(self._wait_s / step_s, 1.0),
        }
        self._start, self._wait_s = now, 0.0
        return out


def peak_memory_kind(device: torch.device) -> str:
    """What ``peak_memory_bytes`` measures on ``device`` (recorded once in run.json)."""
    return "cuda_max_allocated" if device.type == "cuda" else "process_peak_rss"


def peak_memory_bytes(device: torch.device) -> int:
    """CUDA's peak allocated bytes on a GPU; the process's peak resident set on the CPU."""
    if device.type == "cuda":
        return int(torch.cuda.max_memory_allocated(device))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(rss if sys.platform == "darwin" else rss * 1024)  # Linux reports KiB


def require_tensorboard() -> None:
    """Refuse, before anything trains, a TensorBoard folder without TensorBoard installed."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        raise KitError(f"--tensorboard needs TensorBoard: {install_hint('track')}") from None


class TensorBoardWriter:
    """Every number of a log line as a TensorBoard scalar, at its step."""

    def __init__(self, logdir: Path) -> None:
        require_tensorboard()
        from torch.utils.tensorboard import SummaryWriter

        self._writer = SummaryWriter(log_dir=str(logdir))

    def log(self, line: dict[str, Any]) -> None:
        step = int(line["step"])
        for key, value in line.items():
            if key != "step" and isinstance(value, int | float):
                self._writer.add_scalar(_tag(key), value, step)

    def close(self) -> None:
        self._writer.close()


def _tag(key: str) -> str:
    """Scalars grouped by kind in TensorBoard: loss/…, lr/…, speed/…, memory/…."""
    if key.startswith("lr_"):
        return f"lr/{key[3:]}"
    if key in ("step_time_s", "samples_per_s", "data_wait_s", "data_wait_share"):
        return f"speed/{key}"
    if key == "peak_memory_bytes":
        return "memory/peak_bytes"
    if key in ("grad_norm", "epoch"):
        return f"train/{key}"
    return f"loss/{key}"
