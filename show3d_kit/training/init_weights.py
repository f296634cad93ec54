"""The weights a training run starts from (``TrainRequest.init_checkpoint``): a checkpoint of the
same variant (fine-tuning), or of the parent stage of :data:`STAGED_INIT` (issue 23's staged
schedule: Two-view Endpoints, then the JSSR stage on top)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from show3d_kit.training import checkpoint as ckpt

#: A checkpoint of the first variant may start a run of the second (the staged schedule of
#: issue 23: Two-view Endpoints, then the JSSR stage on top): the second's own modules
#: (those named) start at their initialisation, the first's that the second lacks are dropped.
STAGED_INIT: dict[tuple[str, str], tuple[tuple[str, ...], tuple[str, ...]]] = {
    ("twoview_endpoints", "full_jssr"): (("epipolar.", "surface.", "gate."), ("coarse_weight.",)),
}


def load_init(model: torch.nn.Module, init: dict[str, Any], variant: str, path: Path) -> None:
    """The init checkpoint's weights: of the same variant (every tensor), or of the parent
    stage of :data:`STAGED_INIT` (every tensor but the new stage's)."""
    staged = STAGED_INIT.get((str(init.get("variant")), variant))
    if staged is None:
        ckpt.check_variant(init, variant, path)
        ckpt.load_model_state(model, init["model"], path)
        return
    new, dropped = staged
    state = {k: v for k, v in init["model"].items() if not k.startswith(dropped)}
    own = model.state_dict()
    for key in own:
        if key.startswith(new) and key not in state:
            state[key] = own[key]
    ckpt.load_model_state(model, state, path)
