"""Object-specific fine-tuning (the paper's "Challenge result"): one expert per object.

``finetune`` continues a base checkpoint on the training targets of one object:
the base run's variant and resolved model config are taken from its checkpoint,
the train manifest is cut to that object's rows (written into the expert's run
folder, so the run's input hash names exactly what it saw), and the ordinary
training loop runs from the base weights. ``finetune_all`` does it for every
object with at least ``min_targets`` training targets; ``predict --experts DIR``
then sends each sample to ``DIR/<alias>/checkpoint.pt`` and falls back to the
base model for the other objects.

The scale picks the settings: ``pipelines/train/finetune_<scale>.toml``. An expert
records the sha256 of its base checkpoint; a complete expert is reused only for
the same request (base, object rows, configs, store), otherwise refused, or redone
with ``force``; an interrupted one is resumed at its step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from show3d_kit.constants import HANDS
from show3d_kit.data.schema import label_column, read_manifest, write_manifest
from show3d_kit.durable import replace_durably
from show3d_kit.errors import KitError
from show3d_kit.models.registry import TRAIN_SCALES as SCALES
from show3d_kit.models.registry import default_model_config_path
from show3d_kit.ownership import claim_folder
from show3d_kit.provenance import file_sha256
from show3d_kit.resources import pipeline_file
from show3d_kit.training import checkpoint as ckpt
from show3d_kit.training.loop import train
from show3d_kit.training.requests import FinetuneRequest, TrainRequest

OBJECT_MANIFEST = "train_object.parquet"


def finetune_config(scale: str) -> Path:
    """The fine-tuning settings of ``scale``: ``pipelines/train/finetune_<scale>.toml``."""
    if scale not in SCALES:
        raise KitError(f"unknown scale {scale!r}; expected one of {', '.join(SCALES)}")
    return pipeline_file(f"train/finetune_{scale}.toml")


DEFAULT_FINETUNE_CONFIG = finetune_config("smoke")


def object_targets(train_manifest: str | Path) -> dict[str, int]:
    """Training targets (hands with a label) per object alias."""
    df = read_manifest(train_manifest, ("train", "clean", "raw"))
    counts = sum(df[label_column(h)].notna().astype(int) for h in HANDS)
    return {str(k): int(v) for k, v in counts.groupby(df["object_alias"]).sum().items()}


def finetune(request: FinetuneRequest) -> Path:
    """Fine-tune ``base_checkpoint`` on ``object_alias``'s targets; returns ``out/checkpoint.pt``.
    ``model_overrides`` go on top of the base's model config (e.g. ``weights``).

    ``config_path`` defaults to the scale's ``finetune_<scale>.toml``. A complete expert of
    the same request is kept as it is; an interrupted one is resumed at its step."""
    r = request
    if r.object_alias is None:
        raise KitError("finetune needs an object alias (finetune_all makes every expert)")
    base = ckpt.load_checkpoint(r.base_checkpoint)
    variant = str(base["variant"])
    df = read_manifest(r.train_manifest, ("train", "clean", "raw"))
    subset = df[df["object_alias"] == r.object_alias].reset_index(drop=True)
    if subset.empty:
        known = ", ".join(sorted(df["object_alias"].unique()))
        raise KitError(
            f"no training rows of object {r.object_alias!r} (objects: {known})",
            path=r.train_manifest,
        )
    out = Path(r.out)
    claim_folder(out, "finetune", accept=("train",))  # never a folder the kit did not make
    manifest = _object_manifest(subset, df, r.train_manifest, r.object_alias, out, r.force)
    return train(
        TrainRequest(
            variant=variant,
            config_path=Path(r.config_path or finetune_config(r.scale)),
            train_manifest=manifest,
            store=Path(r.store),
            out=out,
            model_config_path=default_model_config_path(variant),
            model_overrides={**base["model_config"], **(r.model_overrides or {})},
            init_checkpoint=Path(r.base_checkpoint),
            resume=True,
            force=r.force,
            workers=r.workers,
            scale=r.scale,
            overrides=dict(r.overrides or {}),
        )
    )


def expert_aliases(request: FinetuneRequest, min_targets: int) -> list[str]:
    """The objects that get an expert: at least ``min_targets`` training targets, sorted."""
    counts = object_targets(request.train_manifest)
    return [alias for alias, n in sorted(counts.items()) if n >= min_targets]


def finetune_all(request: FinetuneRequest, min_targets: int) -> dict[str, Path]:
    """One expert per object with at least ``min_targets`` targets: ``out/<alias>/checkpoint.pt``."""
    claim_folder(request.out, "finetune")  # never a folder the kit did not make
    return {
        alias: finetune(request.for_object(alias)) for alias in expert_aliases(request, min_targets)
    }


def _object_manifest(
    subset: Any, df: Any, train_manifest: str | Path, alias: str, out: Path, force: bool
) -> Path:
    """``out/train_object.parquet``: the object's rows. An expert that saw other rows is not
    given new ones under its checkpoint (refused; ``force`` redoes it)."""
    manifest = out / OBJECT_MANIFEST
    request = out / f".{OBJECT_MANIFEST}.request"
    out.mkdir(parents=True, exist_ok=True)
    try:
        write_manifest(
            subset,
            request,
            df.attrs["kind"],
            view_rule=df.attrs["view_rule"],
            mirror_root=df.attrs.get("mirror_root"),
            provenance={"finetune_of": str(train_manifest), "object_alias": alias},
        )
        if not manifest.is_file() or file_sha256(manifest) != file_sha256(request):
            if (out / ckpt.CHECKPOINT_NAME).is_file() and not force:
                raise KitError(
                    f"the expert was trained on other rows of {alias!r} ({OBJECT_MANIFEST} differs);"
                    " pass --force to redo it",
                    path=out,
                )
            replace_durably(request, manifest)
    finally:
        request.unlink(missing_ok=True)
    return manifest
