"""Shared-memory buffers for the images of a loader's batches, reused by their worker.

:class:`show3d_kit.datasets.field_dataset.FieldLoader` makes one :class:`BatchSlots` for its
workers; :meth:`FieldDataset.__getitems__ <show3d_kit.datasets.field_dataset.FieldDataset.__getitems__>`
decodes a batch into a free buffer (``benchmarks/bench_loader.py`` measures the loader).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

#: The key of a worker's batch naming its buffer, ``(worker id, slot)``; FieldLoader removes it.
SLOT_KEY = "_batch_slot"


class BatchSlots:
    """Shared-memory buffers for the images of a FieldLoader's batches, each reused by its
    worker once the loader's process holds no tensor of it any more.

    A new shared-memory file for each batch costs its worker about 4 ms of page faults
    (3.7 MB at full scale: every 4 KiB page allocated and zeroed by the kernel, then
    freed), a third of a window's decoding. Here each worker keeps ``slots`` buffers;
    ``free[worker, slot]`` (shared memory, made before the workers start) is set by the
    loader's process when the batch it handed out from that buffer has no tensor left
    (:meth:`release_expired`: a weak reference to its storage), and cleared by the worker
    as it takes the buffer. A buffer is never written while a tensor of the loader's
    process may read it; when none is free (or the batch has another size), the worker
    allocates a new file as before (slot ``-1``)."""

    def __init__(self, workers: int, slots: int) -> None:
        self.free = torch.ones((max(1, workers), slots), dtype=torch.uint8).share_memory_()
        self._buffers: dict[int, torch.UntypedStorage] = {}  # a worker's own (slot -> buffer)
        self._handed_out: list[tuple[int, int, Any]] = []  # the loader's (worker, slot, weakref)

    def __getstate__(self) -> dict[str, Any]:  # a worker starts with no buffers of its own
        return {"free": self.free, "_buffers": {}, "_handed_out": []}

    def take(self, worker: int, nbytes: int) -> tuple[torch.UntypedStorage, int]:
        """In worker ``worker``: a free buffer of ``nbytes`` and its slot (or a new file, ``-1``)."""
        free = self.free[worker].numpy()
        for slot in np.flatnonzero(free).tolist():
            buffer = self._buffers.get(slot)
            if buffer is None:
                buffer = self._buffers[slot] = torch.UntypedStorage._new_shared(nbytes)
            if buffer.nbytes() == nbytes:
                free[slot] = 0
                return buffer, slot
        return torch.UntypedStorage._new_shared(nbytes), -1

    def handed_out(self, worker: int, slot: int, images: torch.Tensor) -> None:
        """In the loader's process: ``images`` came from ``slot`` of ``worker``."""
        from torch.multiprocessing.reductions import StorageWeakRef

        if slot >= 0:
            self._handed_out.append((worker, slot, StorageWeakRef(images.untyped_storage())))

    def release_expired(self) -> None:
        """In the loader's process: free the slots whose batches are gone."""
        still = []
        for worker, slot, ref in self._handed_out:
            if ref.expired():
                self.free[worker, slot] = 1
            else:
                still.append((worker, slot, ref))
        self._handed_out = still
