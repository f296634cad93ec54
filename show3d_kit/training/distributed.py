"""Set-up for ``torchrun`` data parallelism: NCCL on GPUs, gloo on the CPU.

A plain ``python``/``show3d-kit`` run is a world of one; under ``torchrun``
(``python -m torch.distributed.run``) the environment names the rank and the
world size, and every process trains on its slice of each global batch.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class World:
    """Where this process stands: rank, world size and the device it trains on."""

    rank: int
    local_rank: int
    size: int
    device: torch.device
    #: This call joined the process group (and so leaves it in :func:`teardown`).
    owns_group: bool = False

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.size > 1


def pick_device(setting: str, local_rank: int = 0) -> torch.device:
    """``auto``: the local GPU when there is one, else the CPU."""
    if setting == "cpu" or (setting == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        from show3d_kit.errors import KitError

        raise KitError("device = 'cuda' but no CUDA device is available")
    return torch.device("cuda", local_rank)


def setup(device_setting: str = "auto") -> World:
    """Join the process group when launched by torchrun; otherwise a world of one."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = pick_device(device_setting, local_rank)
    owns = False
    if size > 1 and not dist.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group(backend=backend)
        owns = True
    return World(rank=rank, local_rank=local_rank, size=size, device=device, owns_group=owns)


def barrier(world: World) -> None:
    if world.distributed and dist.is_initialized():
        dist.barrier()


def teardown(world: World) -> None:
    if world.owns_group and dist.is_initialized():
        dist.destroy_process_group()
