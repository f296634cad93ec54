"""The settings of ``show3d-kit science`` (``pipelines/science/science.toml``), as frozen dataclasses.

One ``[[rows]]`` table per row of the ablation, in the table's order; each step
of the table compares a row with the row above it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from show3d_kit.config import load_config
from show3d_kit.constants import ABLATION_VARIANTS


@dataclass(frozen=True)
class ScienceRow:
    #: Short name used for files (runs/<key>/seed<k>, predictions/<key>_*.npz).
    key: str
    #: What the row really is, e.g. "Direct (EfficientNet-Lite0, frozen)".
    name: str
    #: One of constants.ABLATION_VARIANTS.
    variant: str
    #: Model config (relative to the repository root when relative).
    model_config: str
    #: Train config (relative to the repository root when relative).
    train_config: str
    #: Give the model config feature_store = the science feature store (its encoder is frozen).
    frozen: bool = False

    def __post_init__(self) -> None:
        if self.variant not in ABLATION_VARIANTS:
            raise ValueError(
                f"row {self.key!r}: unknown variant {self.variant!r}; expected one of {', '.join(ABLATION_VARIANTS)}"
            )


@dataclass(frozen=True)
class ScienceConfig:
    rows: tuple[ScienceRow, ...]
    #: Training seeds of every row (the table reports mean ± std over them).
    seeds: tuple[int, ...] = (0, 1, 2)
    #: Bootstrap resamples and seed of the step-wise intervals (show3d-kit compare).
    n_boot: int = 2000
    bootstrap_seed: int = 0
    #: Row whose JSSR stage is diagnosed (its variant must be full_jssr), and with which
    #: seeds (empty: all; each is one more pass over the eval split).
    diagnose: str = ""
    diagnose_seeds: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if len(self.rows) < 1 or len(self.seeds) < 1 or self.n_boot < 1:
            raise ValueError("science: need at least one row, one seed and n_boot >= 1")
        keys = [r.key for r in self.rows]
        if len(set(keys)) != len(keys):
            raise ValueError(f"science: row keys must be unique, got {keys}")
        if self.diagnose and self.diagnose not in keys:
            raise ValueError(f"science: diagnose = {self.diagnose!r} is not a row key")


def load_science_config(path: str | Path) -> ScienceConfig:
    """Read and check ``path`` (unknown keys rejected); KitError on bad input."""
    return load_config(ScienceConfig, path)
