"""Predictions of a trained checkpoint for every row of a manifest, in world millimetres.

Both hands of every frame are predicted (recall 1.0), labels or not (a manifest
whose labels are all null, e.g. an ingest of the test manifest, works). The model
predicts the field in camera 0; it is rotated to the world with the rotation of
camera 0's ``T_WorldFromCamera`` (a vector: the translation cancels; docs/format.md
"Camera calibration"). Output: the kit's prediction file (``submission/predfile.py``).

Object-specific experts (the paper's "Challenge result"): with ``experts`` a
folder, :func:`expert_checkpoint` picks the checkpoint of each row's object alias
(``DIR/<alias>.pt`` or ``DIR/<alias>/checkpoint.pt``), falling back to the main one.
Every checkpoint used must be of a finished run (``allow_incomplete`` to override)
and every expert fine-tuned from the main checkpoint (its recorded base sha256);
the prediction's metadata lists every checkpoint used with its sha256.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from show3d_kit.constants import HANDS, NUM_JOINTS
from show3d_kit.datasets.feature_dataset import dataset_for
from show3d_kit.datasets.field_dataset import FieldDataset, load_manifest, make_loader
from show3d_kit.errors import KitError
from show3d_kit.geometry.camera import rotate_vectors
from show3d_kit.models.registry import ModelFactory, registry_factory
from show3d_kit.provenance import file_sha256
from show3d_kit.training import checkpoint as ckpt
from show3d_kit.training.distributed import pick_device
from show3d_kit.training.requests import PredictRequest
from show3d_kit.training.run_record import read_run
from show3d_kit.training.staleness import check_expert_base, refuse_incomplete


def expert_checkpoint(default: Path, experts: Path | None, object_alias: str) -> Path:
    """The checkpoint that predicts frames of ``object_alias``: its expert when one exists, else ``default``."""
    if experts is None:
        return default
    for candidate in (
        experts / f"{object_alias}.pt",
        experts / object_alias / ckpt.CHECKPOINT_NAME,
    ):
        if candidate.is_file():
            return candidate
    return default


def predictor(
    payload: dict[str, Any], path: Path, factory: ModelFactory, device: torch.device
) -> torch.nn.Module:
    """The model of a loaded checkpoint, in eval mode on ``device``."""
    factory.check_variant(payload["variant"])
    config = dict(payload["model_config"])
    # A fine-tuned encoder is in the checkpoint: no backbone file is read. A frozen one is not:
    # its weights file names the encoder whose feature store the heads were trained on.
    if config.get("weights") and config.get("encoder") != "frozen":
        config["weights"] = None
    model = factory.build(payload["variant"], config)
    ckpt.load_model_state(model, payload["model"], path)
    return model.to(device).eval()


@torch.no_grad()
def predict_fields_world_mm(
    model: torch.nn.Module,
    dataset: FieldDataset,
    *,
    device: torch.device,
    batch_size: int,
    workers: int,
    progress: bool = True,
) -> np.ndarray:
    """``(len(dataset), 2, 21, 3)`` float64: the model's fields rotated to the world (mm)."""
    loader = make_loader(
        dataset, batch_size=batch_size, workers=workers, seed=0, pin_memory=device.type == "cuda"
    )
    out = np.zeros((len(dataset), 2, NUM_JOINTS, 3))
    use_bf16 = device.type == "cuda"
    it = loader
    if progress:
        from show3d_kit.progress import progress_bar

        it = progress_bar(
            loader,
            desc=f"predict {getattr(model, 'variant', '')}",
            unit="batch",
            dynamic_ncols=True,
        )
    start = 0
    for batch in it:
        batch = {
            k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v)
            for k, v in batch.items()
        }
        with torch.autocast(device_type="cuda", dtype=torch.bfloat16, enabled=use_bf16):
            outputs = model(batch)
        field_cam0 = outputs["field_cam0_mm"].float().double()
        R = batch["R_world_from_cam0"].double()[:, None, None]  # (B, 1, 1, 3, 3)
        world = rotate_vectors(R, field_cam0).cpu().numpy()
        out[start : start + len(world)] = world
        start += len(world)
    if not np.isfinite(out).all():
        raise KitError(f"the model predicted non-finite fields ({getattr(model, 'variant', '?')})")
    return out


def predict(request: PredictRequest, *, factory: ModelFactory | None = None) -> Path:
    """Write ``request.out`` (.npz): both hands of every row of the manifest, world mm. Returns it.

    A checkpoint of an unfinished run is refused unless ``allow_incomplete``; an expert
    must be of the main checkpoint's variant and fine-tuned from exactly that checkpoint."""
    from show3d_kit.submission.predfile import write_predictions

    r = request
    checkpoint, out, manifest, store = Path(r.checkpoint), Path(r.out), r.manifest, r.store
    variant, allow_incomplete = r.variant, r.allow_incomplete
    experts = Path(r.experts) if r.experts is not None else None
    if experts is not None and not experts.is_dir():
        raise KitError("experts folder not found", path=experts)
    factory = factory or registry_factory()
    df = load_manifest(manifest)
    dev = pick_device(r.device)
    chosen = np.array(
        [str(expert_checkpoint(checkpoint, experts, a)) for a in df["object_alias"].astype(str)]
    )
    fields = np.zeros((len(df), 2, NUM_JOINTS, 3))
    used: dict[str, Any] = {}
    main_payload = ckpt.load_checkpoint(checkpoint)
    if variant is not None:
        ckpt.check_variant(main_payload, variant, checkpoint)
    main_sha = file_sha256(checkpoint)
    refuse_incomplete(main_payload, _run_beside(checkpoint), checkpoint, allow_incomplete)
    for path_str in sorted(set(chosen), key=lambda p: (p != str(checkpoint), p)):
        path = Path(path_str)
        rows = np.flatnonzero(chosen == path_str)
        payload = main_payload if path == checkpoint else ckpt.load_checkpoint(path)
        refuse_incomplete(payload, _run_beside(path), path, allow_incomplete)
        if path != checkpoint:
            check_expert_base(payload, path, main_payload, main_sha)
        model = predictor(payload, path, factory, dev)
        ds = dataset_for(model, df.iloc[rows], store, targets_only=False)
        fields[rows] = predict_fields_world_mm(
            model, ds, device=dev, batch_size=r.batch_size, workers=r.workers, progress=r.progress
        )
        used[path_str] = {
            "variant": payload["variant"],
            "sha256": main_sha if path == checkpoint else file_sha256(path),
            "rows": int(len(rows)),
            "step": int(payload["step"]),
            "total_steps": payload.get("total_steps"),
            "base_checkpoint_sha256": (payload.get("provenance") or {}).get(
                "base_checkpoint_sha256"
            ),
        }
        del model
    if str(checkpoint) not in used:  # every row went to an expert: still record the main one
        used[str(checkpoint)] = {"variant": main_payload["variant"], "sha256": main_sha, "rows": 0}
    metadata = _metadata(main_payload, checkpoint, main_sha, manifest, store, used)
    metadata["allow_incomplete"] = bool(allow_incomplete)
    if experts is not None:
        metadata["experts"] = str(experts)
    write_predictions(
        out,
        df["sample_id"].to_numpy().astype(str),
        {hand: fields[:, h] for h, hand in enumerate(HANDS)},
        {hand: np.ones(len(df), dtype=bool) for hand in HANDS},
        metadata,
    )
    return out


def _run_beside(path: Path) -> dict[str, Any] | None:
    """The ``run.json`` of the run folder a ``checkpoint.pt`` lies in (None for a lone file)."""
    return read_run(path.parent) if path.name == ckpt.CHECKPOINT_NAME else None


def _metadata(
    main: dict[str, Any],
    checkpoint: Path,
    sha256: str,
    manifest: str | Path,
    store: str | Path,
    used: dict[str, Any],
) -> dict[str, Any]:
    return {
        "made_by": "show3d-kit predict",
        "frame": "world",
        "units": "mm",
        "variant": main["variant"],
        "checkpoint": str(checkpoint),
        "checkpoint_sha256": sha256,
        "step": int(main["step"]),
        "total_steps": main.get("total_steps"),
        "train_config": main["train_config"],
        "model_config": main["model_config"],
        "git_commit_train": main.get("git_commit"),
        "manifest": {"path": str(manifest), "sha256": file_sha256(manifest)},
        "store": str(store),
        "checkpoints": used,
    }
