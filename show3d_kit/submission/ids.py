"""Matching sample ids between arrays (no pandas: this is on the path of every ``evaluate``)."""

from __future__ import annotations

import numpy as np


def index_of(haystack: np.ndarray, needles: np.ndarray) -> np.ndarray:
    """The row of each of ``needles`` in ``haystack`` (unique ids), ``-1`` where it is absent."""
    haystack = np.asarray(haystack)
    needles = np.asarray(needles)
    if haystack.size == 0 or needles.size == 0:
        return np.full(needles.shape[0], -1, dtype=np.int64)
    order = np.argsort(haystack, kind="stable")
    ordered = haystack[order]
    pos = np.minimum(np.searchsorted(ordered, needles), ordered.size - 1)
    return np.where(ordered[pos] == needles, order[pos], -1).astype(np.int64)
