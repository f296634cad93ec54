"""Resume checks of ``train``: what an existing run folder may be used for.

- a complete run made for the same request is reused as it is (nothing written);
- a checkpoint is resumed only with ``--resume`` and only when its provenance equals
  the request's (staleness.py);
- a stale run is refused with the difference, or removed and redone with ``--force``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from show3d_kit.errors import KitError
from show3d_kit.provenance import file_sha256
from show3d_kit.training import checkpoint as ckpt
from show3d_kit.training.config import TrainConfig
from show3d_kit.training.run_record import read_run, run_complete
from show3d_kit.training.staleness import differences, legacy_provenance, refuse_or_redo


@dataclass
class Request:
    """What a ``train`` call asks for: the run is reused only when its provenance equals ``provenance``."""

    variant: str
    config: TrainConfig
    model_config: dict[str, Any]
    df: Any
    train_manifest: Path
    store: Path
    out: Path
    provenance: dict[str, Any]
    inputs: dict[str, Any]
    config_path: Path
    model_config_path: Path
    weights: Path | None = None
    resume: bool = False
    force: bool = False

    @property
    def checkpoint_path(self) -> Path:
        return self.out / ckpt.CHECKPOINT_NAME


def reusable(req: Request) -> bool:
    """A complete run of this very request is reused without a write; a stale one refused or removed."""
    if not (req.resume and run_complete(req.out)):
        return False
    info = read_run(req.out) or {}
    recorded = info.get("provenance")
    if recorded is None:  # a run from before provenance was recorded: ask its checkpoint
        return False
    diff = differences(recorded, req.provenance)
    sha = info.get("checkpoint_sha256")
    if sha is not None and sha != file_sha256(req.checkpoint_path):
        diff.append("checkpoint.pt: replaced since the run finished")
    if refuse_or_redo("the complete run", diff, req.force, req.out):
        return False
    return True


def checkpoint_to_resume(req: Request) -> tuple[dict[str, Any] | None, bool]:
    """``(payload, redo)``: the checkpoint to resume (None: start afresh) and whether the folder's
    stale run is to be removed first (``--force``; the caller removes it on the main process)."""
    if not req.checkpoint_path.is_file():
        return None, False
    if not req.resume:
        if req.force:
            return None, True
        raise KitError(
            "already holds a checkpoint; pass --resume to continue it, --force to redo it,"
            " or choose another --out",
            path=req.out,
        )
    payload = ckpt.load_checkpoint(req.checkpoint_path)
    if not req.force:
        ckpt.check_variant(payload, req.variant, req.checkpoint_path)
    recorded = payload.get("provenance") or legacy_provenance(payload, req.store)
    diff = differences(recorded, req.provenance)
    if refuse_or_redo("the checkpoint", diff, req.force, req.checkpoint_path):
        return None, True
    return payload, False
