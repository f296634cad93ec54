"""Nothing stale: a finished run is reused only for the request that made it.

A run's *provenance* is what decides its result: the variant, the scale (when the
run and the request both name one), the resolved train config (less the keys that do not change
the result, ``RESUME_FREE_KEYS``), the resolved model config, the sha256 of the
train manifest, the frame store's settings (``store.json``) and the sha256 of the
checkpoint it started from (the base of an expert, ``--init-checkpoint``). It is
recorded in ``run.json`` and in every checkpoint; ``train --resume``,
``train-all``, ``finetune`` and ``make`` compare it with the request's and refuse
a difference (one line naming it) unless ``--force`` redoes the run.

``predict`` refuses a checkpoint of an unfinished run unless ``allow_incomplete``,
and experts whose base is another variant or another checkpoint.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from show3d_kit import strict_json
from show3d_kit.config import to_dict
from show3d_kit.data.frame_store import STORE_META
from show3d_kit.errors import KitError
from show3d_kit.training.config import RESUME_FREE_KEYS, TrainConfig

#: How many differences a refusal names before it says "and N more".
SHOWN_DIFFERENCES = 3


def store_settings(store: str | Path) -> dict[str, Any] | None:
    """The frame store's settings (its ``store.json``), or None when there is none to read."""
    path = Path(store) / STORE_META
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def run_provenance(
    *,
    variant: str,
    config: TrainConfig,
    model_config: dict[str, Any],
    train_manifest_sha256: str | None,
    store: str | Path,
    base_checkpoint_sha256: str | None,
    scale: str | None,
) -> dict[str, Any]:
    """The provenance of a run made for this request (plain JSON data)."""
    train_config = {k: v for k, v in to_dict(config).items() if k not in RESUME_FREE_KEYS}
    return _plain(
        {
            "variant": variant,
            "scale": scale,
            "train_config": train_config,
            "model_config": model_config,
            "train_manifest_sha256": train_manifest_sha256,
            "store_settings": store_settings(store),
            "base_checkpoint_sha256": base_checkpoint_sha256,
        }
    )


def legacy_provenance(payload: dict[str, Any], store: str | Path) -> dict[str, Any]:
    """The provenance of a checkpoint written before provenance was recorded (what it holds)."""
    inputs = payload.get("inputs", {})
    train_config = {
        k: v for k, v in payload.get("train_config", {}).items() if k not in RESUME_FREE_KEYS
    }
    return _plain(
        {
            "variant": payload.get("variant"),
            "scale": None,
            "train_config": train_config,
            "model_config": payload.get("model_config"),
            "train_manifest_sha256": inputs.get("train_manifest_sha256"),
            "store_settings": store_settings(store),
            "base_checkpoint_sha256": inputs.get("base_checkpoint_sha256"),
        }
    )


def differences(recorded: dict[str, Any], request: dict[str, Any]) -> list[str]:
    """``key: recorded -> requested`` for every leaf that differs.

    The scale is compared only when both name one: a run of ``train`` (no scale) is
    judged by its resolved configs, which the scale only chooses."""
    out: list[str] = []
    _diff(_plain(recorded), _plain(request), "", out)
    if recorded.get("scale") is None or request.get("scale") is None:
        out = [d for d in out if not d.startswith("scale:")]
    return out


def refuse_or_redo(what: str, diff: list[str], force: bool, path: Path) -> bool:
    """True when a stale run is to be redone (``force``); a one-line KitError otherwise."""
    if not diff:
        return False
    if force:
        return True
    shown = "; ".join(diff[:SHOWN_DIFFERENCES])
    more = f"; and {len(diff) - SHOWN_DIFFERENCES} more" if len(diff) > SHOWN_DIFFERENCES else ""
    raise KitError(
        f"{what} was made for another request ({shown}{more}); pass --force to redo it", path=path
    )


def check_complete(payload: dict[str, Any], run_info: dict[str, Any] | None, path: Path) -> bool:
    """Whether a checkpoint is the last of a finished run (its step is the planned total and its
    run, when ``run.json`` is beside it, is not still running)."""
    step, total = int(payload.get("step", 0)), payload.get("total_steps")
    if total is not None and step < int(total):
        return False
    return not (run_info is not None and run_info.get("status") == "running")


def refuse_incomplete(
    payload: dict[str, Any], run_info: dict[str, Any] | None, path: Path, allow: bool
) -> None:
    """A checkpoint of an unfinished run is refused unless ``allow``."""
    if allow or check_complete(payload, run_info, path):
        return
    status = (run_info or {}).get("status", "unknown")
    raise KitError(
        f"checkpoint of an unfinished run (step {payload.get('step')} of {payload.get('total_steps')},"
        f" status {status}); pass --allow-incomplete to predict with it anyway",
        path=path,
    )


def check_expert_base(
    expert: dict[str, Any], expert_path: Path, base: dict[str, Any], base_sha256: str
) -> None:
    """An expert must be of the base's variant and fine-tuned from exactly that checkpoint."""
    if expert.get("variant") != base.get("variant"):
        raise KitError(
            f"expert is of variant {expert.get('variant')!r}, the base checkpoint of {base.get('variant')!r}",
            path=expert_path,
        )
    got = (expert.get("provenance") or {}).get("base_checkpoint_sha256")
    if got != base_sha256:
        raise KitError(
            f"expert was fine-tuned from another checkpoint (base sha256 {str(got)[:12]}, "
            f"not {base_sha256[:12]} of --checkpoint)",
            path=expert_path,
        )


def _diff(old: Any, new: Any, prefix: str, out: list[str]) -> None:
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new)):
            _diff(old.get(key), new.get(key), f"{prefix}{key}.", out)
        return
    if old != new:
        out.append(f"{prefix[:-1]}: {_short(old)} -> {_short(new)}")


def _short(value: Any) -> str:
    text = strict_json.dumps(value, indent=None, default=str)
    return text if len(text) <= 24 else text[:12] + "..."


def _plain(value: Any) -> Any:
    return json.loads(strict_json.dumps(value, indent=None, default=str))
