"""The settings of ``show3d-kit science`` (``pipelines/science/science.toml``), as frozen dataclasses.

One ``[[rows]]`` table per row of the ablation, in the table's order; each step
of the table compares a row with the row above it, or with the rows it names
(``compare_with``: the first is its step, the others are extra comparisons below the table).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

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
    #: Model-config keys set on top of ``model_config`` (e.g. ``{ surface_sigma_mm = 10.0 }``).
    model_overrides: dict[str, Any] = field(default_factory=dict)
    #: Train-config keys set on top of ``train_config`` (e.g. ``{ epochs = 24 }``).
    train_overrides: dict[str, Any] = field(default_factory=dict)
    #: A row key above: each seed starts from that row's checkpoint of the same seed (a
    #: Two-view Endpoints row for a full_jssr row: the staged schedule; "": from scratch).
    init_from: str = ""
    #: This row's training seeds (empty: the table's ``seeds``).
    seeds: tuple[int, ...] = ()
    #: Row keys (above this row) to compare with: the first is the table's step, the others
    #: extra comparisons; empty: the row above.
    compare_with: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.variant not in ABLATION_VARIANTS:
            raise ValueError(
                f"row {self.key!r}: unknown variant {self.variant!r}; expected one of {', '.join(ABLATION_VARIANTS)}"
            )
        from show3d_kit.models.model_config import ModelConfig
        from show3d_kit.training.config import TrainConfig

        for what, given, cls in (
            ("model_overrides", self.model_overrides, ModelConfig),
            ("train_overrides", self.train_overrides, TrainConfig),
        ):
            if not isinstance(given, dict):
                raise ValueError(f"row {self.key!r}: {what} must be a table")
            known = {f.name for f in fields(cls)}
            for name in given:
                if name not in known:
                    raise ValueError(f"row {self.key!r}: {what}: unknown key {name!r}")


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
    #: Diagnose every full_jssr row (with ``diagnose_seeds``, empty: its first seed) and put
    #: the numbers next to its ADE in the table's JSON (``diagnostics``) and markdown.
    diagnose_rows: bool = False
    #: Stem of the table's files in OUT (``<table>.md``, ``.csv``, ``.json``): a second table
    #: (e.g. "selection") may share OUT's runs with ``make science``'s "ablation".
    table: str = "ablation"

    def __post_init__(self) -> None:
        if len(self.rows) < 1 or len(self.seeds) < 1 or self.n_boot < 1:
            raise ValueError("science: need at least one row, one seed and n_boot >= 1")
        keys = [r.key for r in self.rows]
        if len(set(keys)) != len(keys):
            raise ValueError(f"science: row keys must be unique, got {keys}")
        for i, row in enumerate(self.rows):
            if row.init_from and row.init_from not in keys[:i]:
                raise ValueError(
                    f"science: row {row.key!r} starts from {row.init_from!r}, not a row above it"
                )
            for other in row.compare_with:
                if other not in keys[:i]:
                    raise ValueError(
                        f"science: row {row.key!r} compares with {other!r}, not a row above it"
                    )
        if not self.table or not self.table.replace("_", "").isalnum():
            raise ValueError(f"science: table = {self.table!r}: expected a plain file stem")
        if self.diagnose and self.diagnose not in keys:
            raise ValueError(f"science: diagnose = {self.diagnose!r} is not a row key")


def load_science_config(path: str | Path) -> ScienceConfig:
    """Read and check ``path`` (unknown keys rejected); KitError on bad input."""
    return load_config(ScienceConfig, path)
