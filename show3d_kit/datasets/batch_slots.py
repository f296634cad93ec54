"""Shared-memory buffers for the images of a loader's batches, reused by their worker.

:class:`show3d_kit.datasets.field_dataset.FieldLoader` makes one :class:`BatchSlots` for its
workers; :meth:`FieldDataset.__getitems__ <show3d_kit.datasets.field_dataset.FieldDataset.__getitems__>`
decodes a batch into a free buffer (``benchmarks/bench_loader.py`` measures the loader).
"""

from __future__ import annotations

import mmap
from typing import Any

import numpy as np
import torch

#: The key of a worker's batch naming its buffer, ``(worker id, slot, images shape)``;
#: FieldLoader removes it and puts the images in its place.
SLOT_KEY = "_batch_slot"


def shared_images(shape: tuple[int, ...]) -> torch.Tensor:
    """A uint8 tensor of ``shape`` in a new shared-memory file (``share_memory_()`` would
    allocate it, then copy it there): what a DataLoader hands over from a worker."""
    shared = torch.UntypedStorage._new_shared(int(np.prod(shape)))
    return torch.empty(0, dtype=torch.uint8).set_(shared).view(shape)


class BatchSlots:
    """Shared-memory buffers for the images of a FieldLoader's batches, each reused by its
    worker once the loader's process holds no tensor of it any more.

    A new shared-memory file for each batch costs its worker about 4 ms of page faults
    (3.7 MB at full scale: every 4 KiB page allocated and zeroed by the kernel, then
    freed), a third of a window's decoding; handing a file's descriptor to the loader's
    process costs the worker about 1 ms more a batch (a socket and a thread of its own
    for every descriptor). So the loader's process maps ``slots`` buffers of
    ``slot_nbytes`` for each worker before the workers fork (anonymous shared memory:
    the workers inherit the mappings, and a page costs nothing until it is written); a
    worker writes a batch into a free one and sends only its name, ``(worker, slot,
    shape)``, and the loader's process makes the images a tensor on its own mapping.

    ``free[worker, slot]`` (shared memory too) is set by the loader's process when the
    batch it handed out from that buffer has no tensor left (:meth:`release_expired`: a
    weak reference to the tensor's storage, made anew for every batch), and cleared by
    the worker as it takes the buffer. A buffer is never written while a tensor of the
    loader's process may read it. When none is free, the batch is larger than a buffer,
    or the workers did not fork from this process (another multiprocessing context: no
    mappings in the worker), the worker puts the images in a new shared-memory file, as
    a DataLoader does (slot ``-1``)."""

    def __init__(self, workers: int, slots: int, slot_nbytes: int | None) -> None:
        self.free = torch.ones((max(1, workers), slots), dtype=torch.uint8).share_memory_()
        self.slot_nbytes = int(slot_nbytes or 0)
        self._maps: list[list[mmap.mmap]] | None = None
        if self.slot_nbytes > 0:
            self._maps = [
                [mmap.mmap(-1, self.slot_nbytes) for _ in range(slots)]
                for _ in range(max(1, workers))
            ]
        self._handed_out: list[tuple[int, int, Any]] = []  # the loader's (worker, slot, weakref)

    def __getstate__(self) -> dict[str, Any]:  # pickled to a spawned worker: no mappings
        return {"free": self.free, "slot_nbytes": 0, "_maps": None, "_handed_out": []}

    def take(self, worker: int, shape: tuple[int, ...]) -> tuple[torch.Tensor, int]:
        """In worker ``worker``: a uint8 tensor of ``shape`` on a free buffer and its slot,
        or on a new shared-memory file and ``-1``."""
        nbytes = int(np.prod(shape))
        if self._maps is not None and nbytes <= self.slot_nbytes:
            free = self.free[worker].numpy()
            for slot in np.flatnonzero(free).tolist():
                free[slot] = 0
                return self._view(worker, slot, shape), slot
        return shared_images(shape), -1

    def receive(self, worker: int, slot: int, shape: tuple[int, ...]) -> torch.Tensor:
        """In the loader's process: the images a worker wrote into ``slot``, as a tensor
        whose storage is tracked; the slot is freed once no tensor of it is left."""
        from torch.multiprocessing.reductions import StorageWeakRef

        images = self._view(worker, slot, shape)
        self._handed_out.append((worker, slot, StorageWeakRef(images.untyped_storage())))
        return images

    def release_expired(self) -> None:
        """In the loader's process: free the slots whose batches are gone."""
        still = []
        for worker, slot, ref in self._handed_out:
            if ref.expired():
                self.free[worker, slot] = 1
            else:
                still.append((worker, slot, ref))
        self._handed_out = still

    def _view(self, worker: int, slot: int, shape: tuple[int, ...]) -> torch.Tensor:
        """A new tensor (a storage of its own) on the first bytes of a buffer."""
        assert self._maps is not None
        count = int(np.prod(shape))
        return torch.frombuffer(self._maps[worker][slot], dtype=torch.uint8, count=count).view(
            shape
        )
