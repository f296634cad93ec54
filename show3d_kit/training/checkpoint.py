"""Training checkpoints: written atomically, everything a resumption needs.

A checkpoint holds the model, optimizer and scheduler states, the step and epoch,
the RNG states of python, numpy and torch, the resolved train and model configs,
the variant, the git commit and the sha256 of the input manifests. It is written
to a temporary sibling and renamed (``atomic_path``): a run killed while saving
leaves the previous checkpoint intact.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from show3d_kit.atomic import atomic_path
from show3d_kit.errors import KitError

FORMAT_VERSION = 1
#: File name of the latest checkpoint inside a run folder.
CHECKPOINT_NAME = "checkpoint.pt"


def rng_state() -> dict[str, Any]:
    """The python, numpy and torch (CPU and CUDA) generator states, as tensors/plain data."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": {
            "kind": kind,
            "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached": float(cached),
        },
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` captured."""
    random.setstate(state["python"])
    n = state["numpy"]
    np.random.set_state(
        (n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"])
    )
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` (see :func:`make_payload`) atomically."""
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a kit checkpoint; a clear error for a missing or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise KitError("checkpoint not found", path=path)
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unpickling failure is bad input here
        raise KitError(
            f"not a readable show3d-kit checkpoint ({type(err).__name__})", path=path
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != "show3d-kit-checkpoint":
        raise KitError("not a show3d-kit checkpoint (no format tag)", path=path)
    for key, kind in _CONTENT.items():
        if not isinstance(payload.get(key), kind):
            raise KitError(
                f"checkpoint without its content: {key!r} missing or not of type {kind.__name__}",
                path=path,
            )
    return payload


#: What every checkpoint the kit writes holds (a file with the tag but not these is refused).
_CONTENT: dict[str, type] = {
    "variant": str,
    "step": int,
    "model": dict,
    "model_config": dict,
    "train_config": dict,
}


def check_variant(payload: dict[str, Any], variant: str, path: str | Path) -> None:
    """A checkpoint of another variant is refused."""
    got = payload.get("variant")
    if got != variant:
        raise KitError(f"checkpoint is of variant {got!r}, not {variant!r}", path=path)


def load_model_state(
    model: torch.nn.Module, state: dict[str, torch.Tensor], path: str | Path
) -> None:
    """``load_state_dict(strict=True)``, with a mismatch reported as one line."""
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        first = (missing or unexpected)[0]
        raise KitError(
            f"weights do not fit this model ({len(missing)} missing, {len(unexpected)} unexpected keys, e.g. {first!r})",
            path=path,
        )
    for key, value in state.items():
        if own[key].shape != value.shape:
            raise KitError(
                f"weights do not fit this model: {key!r} is {tuple(value.shape)}, expected {tuple(own[key].shape)}",
                path=path,
            )
    model.load_state_dict(state, strict=True)


def make_payload(**fields: Any) -> dict[str, Any]:
    """A checkpoint dictionary: the fields given plus the format tag and version."""
    return {"format": "show3d-kit-checkpoint", "version": FORMAT_VERSION, **fields}
