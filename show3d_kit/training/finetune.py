"""Object-specific fine-tuning (the paper's "Challenge result"): one expert per object.

``finetune`` continues a base checkpoint on the training targets of one object:
the base run's variant and resolved model config are taken from its checkpoint,
the train manifest is cut to that object's rows (written into the expert's run
folder, so the run's input hash names exactly what it saw), and the ordinary
training loop runs from the base weights. ``finetune_all`` does it for every
object with at least ``min_targets`` training targets; ``predict --experts DIR``
then sends each sample to ``DIR/<alias>/checkpoint.pt`` and falls back to the
base model for the other objects.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from show3d_kit.constants import HANDS
from show3d_kit.data.schema import label_column, read_manifest, write_manifest
from show3d_kit.errors import KitError
from show3d_kit.training import checkpoint as ckpt
from show3d_kit.training.factory import PIPELINES_DIR, default_model_config_path
from show3d_kit.training.loop import run_complete, train

DEFAULT_FINETUNE_CONFIG = PIPELINES_DIR / "train" / "finetune_smoke.toml"
OBJECT_MANIFEST = "train_object.parquet"


def object_targets(train_manifest: str | Path) -> dict[str, int]:
    """Training targets (hands with a label) per object alias."""
    df = read_manifest(train_manifest, ("train", "clean", "raw"))
    counts = sum(df[label_column(h)].notna().astype(int) for h in HANDS)
    return {str(k): int(v) for k, v in counts.groupby(df["object_alias"]).sum().items()}


def finetune(
    base_checkpoint: str | Path,
    object_alias: str,
    train_manifest: str | Path,
    store: str | Path,
    out: str | Path,
    *,
    config_path: str | Path = DEFAULT_FINETUNE_CONFIG,
    overrides: dict[str, Any] | None = None,
    model_overrides: dict[str, Any] | None = None,
    workers: int | None = None,
) -> Path:
    """Fine-tune ``base_checkpoint`` on ``object_alias``'s targets; returns ``out/checkpoint.pt``.
    ``model_overrides`` go on top of the base's model config (e.g. ``weights``).

    A complete expert is kept as it is; an interrupted one is resumed at its step.
    """
    base = ckpt.load_checkpoint(base_checkpoint)
    variant = str(base["variant"])
    df = read_manifest(train_manifest, ("train", "clean", "raw"))
    subset = df[df["object_alias"] == object_alias].reset_index(drop=True)
    if subset.empty:
        known = ", ".join(sorted(df["object_alias"].unique()))
        raise KitError(
            f"no training rows of object {object_alias!r} (objects: {known})", path=train_manifest
        )
    out = Path(out)
    if run_complete(out):
        return out / ckpt.CHECKPOINT_NAME
    resume = (out / ckpt.CHECKPOINT_NAME).is_file()
    manifest = out / OBJECT_MANIFEST
    write_manifest(
        subset,
        manifest,
        df.attrs["kind"],
        view_rule=df.attrs["view_rule"],
        mirror_root=df.attrs.get("mirror_root"),
        provenance={"finetune_of": str(train_manifest), "object_alias": object_alias},
    )
    return train(
        variant,
        config_path,
        manifest,
        store,
        out,
        model_config_path=default_model_config_path(variant),
        model_overrides={**base["model_config"], **(model_overrides or {})},
        weights=None if resume else base_checkpoint,
        resume=resume,
        workers=workers,
        overrides=overrides,
    )


def finetune_all(
    base_checkpoint: str | Path,
    train_manifest: str | Path,
    store: str | Path,
    out: str | Path,
    *,
    min_targets: int,
    config_path: str | Path = DEFAULT_FINETUNE_CONFIG,
    overrides: dict[str, Any] | None = None,
    model_overrides: dict[str, Any] | None = None,
    workers: int | None = None,
) -> dict[str, Path]:
    """One expert per object with at least ``min_targets`` targets: ``out/<alias>/checkpoint.pt``."""
    experts: dict[str, Path] = {}
    for alias, n in sorted(object_targets(train_manifest).items()):
        if n < min_targets:
            continue
        experts[alias] = finetune(
            base_checkpoint,
            alias,
            train_manifest,
            store,
            Path(out) / alias,
            config_path=config_path,
            overrides=overrides,
            model_overrides=model_overrides,
            workers=workers,
        )
    return experts
