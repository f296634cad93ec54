"""What each training-side call asks for, as one frozen, picklable value.

``train``, ``predict``, ``finetune``, ``finetune_all`` and ``train_all`` each take one
request: the CLI, the Makefile (through the CLI), the tests and the cluster launcher
(show3d_kit/launch/, which ships a request to a job) build the same thing. A request
holds settings only (paths, names, numbers); the work and every check is the call's.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from show3d_kit.constants import ABLATION_VARIANTS


@dataclass(frozen=True)
class TrainRequest:
    """One training run: ``variant`` on ``train_manifest`` into the run folder ``out``."""

    variant: str
    config_path: Path
    train_manifest: Path
    store: Path
    out: Path
    model_config_path: Path | None = None
    resume: bool = False
    force: bool = False
    #: Initialise from this checkpoint of the same variant (fine-tuning), or of its parent
    #: stage (loop.STAGED_INIT: Two-view Endpoints for full_jssr, the staged schedule).
    init_checkpoint: Path | None = None
    workers: int | None = None
    scale: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    model_overrides: dict[str, Any] = field(default_factory=dict)
    #: Write the run's curves as TensorBoard scalars here (the ``track`` extra); None: no writer.
    tensorboard_dir: Path | None = None


@dataclass(frozen=True)
class PredictRequest:
    """Predictions of ``checkpoint`` (and its object ``experts``) for every row of ``manifest``."""

    checkpoint: Path
    manifest: Path
    store: Path
    out: Path
    experts: Path | None = None
    #: Refuse a checkpoint of another variant.
    variant: str | None = None
    batch_size: int = 16
    workers: int = 0
    device: str = "auto"
    progress: bool = True
    allow_incomplete: bool = False


@dataclass(frozen=True)
class FinetuneRequest:
    """An expert: ``base_checkpoint`` continued on ``object_alias``'s rows into ``out``.
    For ``finetune_all`` ``object_alias`` is None and ``out`` the experts' folder."""

    base_checkpoint: Path
    train_manifest: Path
    store: Path
    out: Path
    object_alias: str | None = None
    config_path: Path | None = None
    scale: str = "smoke"
    overrides: dict[str, Any] = field(default_factory=dict)
    model_overrides: dict[str, Any] = field(default_factory=dict)
    workers: int | None = None
    force: bool = False

    def for_object(self, alias: str) -> FinetuneRequest:
        """The request of one expert of a ``finetune_all``: ``out/<alias>/``."""
        return replace(self, object_alias=alias, out=Path(self.out) / alias)


@dataclass(frozen=True)
class TrainAllRequest:
    """``train-all``: every variant (row) trained, predicted and scored into ``out``.

    ``seeds`` empty: the train config's seed, runs in ``out/runs/<variant>/`` (one table).
    ``seeds`` given: one results folder ``out/seed<k>/`` per seed (config key ``seed = k``),
    each with its own table, and ``out/ablation.md`` their mean and spread."""

    train_manifest: Path
    eval_manifest: Path
    store: Path
    out: Path
    scale: str = "smoke"
    variants: tuple[str, ...] = ABLATION_VARIANTS
    #: Another train config for every row (default: the scale's).
    train_config: Path | None = None
    workers: int | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    #: Each variant's model-config overrides (registry.train_all_model_overrides).
    model_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    progress: bool = True
    force: bool = False
    seeds: tuple[int, ...] = ()
    #: TensorBoard root: each run writes to ``<root>/[seed<k>/]<variant>/`` (the ``track`` extra).
    tensorboard_root: Path | None = None

    def for_seed(self, seed: int) -> TrainAllRequest:
        """The request of one seed of a multi-seed ``train-all``: ``out/seed<k>/``."""
        return replace(
            self,
            out=Path(self.out) / f"seed{seed}",
            overrides={**self.overrides, "seed": int(seed)},
            seeds=(),
            tensorboard_root=(
                None
                if self.tensorboard_root is None
                else Path(self.tensorboard_root) / f"seed{seed}"
            ),
        )

    def seed_requests(self) -> list[TrainAllRequest]:
        """One request per seed (``[self]`` when no seeds are asked)."""
        return [self.for_seed(s) for s in self.seeds] if self.seeds else [self]
