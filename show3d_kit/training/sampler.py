"""The data order of training: the same global batches whatever the process count or a resumption.

The targets are permuted once per epoch by a generator seeded with ``(seed, epoch)``;
optimizer step ``s`` of epoch ``e`` takes the global batch ``perm[s*G:(s+1)*G]`` (the
last partial batch of an epoch is dropped), each process its contiguous slice, in
micro-batches.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from torch.utils.data import Sampler

from show3d_kit.training.config import TrainConfig


def epoch_permutation(n: int, seed: int, epoch: int) -> np.ndarray:
    """The order of the ``n`` targets in ``epoch`` (seeded by ``(seed, epoch)``)."""
    return np.random.default_rng([int(seed), int(epoch), 0x5EED]).permutation(n)


class StepBatchSampler(Sampler[list[int]]):
    """Micro-batches of this process for optimizer steps ``start_step .. end_step - 1``."""

    def __init__(
        self,
        n: int,
        *,
        config: TrainConfig,
        rank: int,
        world_size: int,
        start_step: int,
        end_step: int,
    ) -> None:
        self.n = n
        self.global_batch = config.global_batch
        self.micro_batch = config.micro_batch
        self.accumulation = config.accumulation(world_size)
        self.rank = rank
        self.world_size = world_size
        self.seed = config.seed
        self.start_step = start_step
        self.end_step = end_step
        self.steps_per_epoch = n // config.global_batch

    def __len__(self) -> int:
        return max(0, self.end_step - self.start_step) * self.accumulation

    def share(self, step: int) -> np.ndarray:
        """This process's indices of the global batch of ``step``."""
        epoch, j = divmod(step, self.steps_per_epoch)
        perm = epoch_permutation(self.n, self.seed, epoch)
        batch = perm[j * self.global_batch : (j + 1) * self.global_batch]
        per_rank = self.global_batch // self.world_size
        return batch[self.rank * per_rank : (self.rank + 1) * per_rank]

    def __iter__(self) -> Iterator[list[int]]:
        for step in range(self.start_step, self.end_step):
            share = self.share(step)
            for m in range(self.accumulation):
                yield share[m * self.micro_batch : (m + 1) * self.micro_batch].tolist()
