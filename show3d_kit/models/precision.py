"""Full precision for the geometric stage under mixed-precision training.

The training loop may run the model under bf16 autocast on a GPU. bf16 keeps
8 bits of mantissa: a 0.4 m endpoint would be quantised to about 1-2 mm and a
500 px soft-argmax to about 2 px. Everything after the joint decoder (heads,
endpoints, calibrated search, support, selection, gate) and the losses are
therefore run with autocast off, in float32; only the encoder and decoder use
reduced precision.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


@contextmanager
def float32_region(device: torch.device) -> Iterator[None]:
    """Disable autocast on ``device``'s type inside the block."""
    with torch.autocast(device_type=device.type, enabled=False):
        yield
