"""The selector warm-up (issue 23): for ``selector_warmup_steps`` optimizer steps only the
modules ``selector_warmup_trains`` names change, everything else keeps its initial weights;
after it every parameter trains. Also the selector's learning-rate multiplier, the KL-only P
(the ADE term's gradient stopped at P) and a full_jssr run started from a Two-view checkpoint."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from show3d_kit.models.batch import synthetic_batch
from show3d_kit.models.registry import build_model, load_variant_config, registry_factory
from show3d_kit.training import checkpoint as ckpt
from show3d_kit.training.config import load_train_config
from show3d_kit.training.optim import make_optimizer
from tests.test_dataset import make_split
from tests.test_train import REPO, train

SMOKE = REPO / "pipelines/train/smoke.toml"
SETS = {"global_batch": 2, "micro_batch": 2, "flip_probability": 0.0, "workers": 0}


def _initial_and_trained(tmp: Path, steps: int, **model: object) -> tuple[dict, dict]:
    """The weights a full_jssr smoke run starts from and those after ``steps`` steps."""
    manifest, store, _ = make_split(tmp)
    out = tmp / "run"
    path = train(
        "full_jssr", SMOKE, manifest, store, out,
        overrides={**SETS, "max_steps": steps}, model_overrides=dict(model),
    )  # fmt: skip
    payload = ckpt.load_checkpoint(path)
    torch.manual_seed(int(payload["train_config"]["seed"]))  # as the loop seeds the build
    start = registry_factory().build("full_jssr", payload["model_config"]).state_dict()
    return start, payload["model"]


def _moved(start: dict, end: dict) -> set[str]:
    """The top-level modules with a parameter that changed."""
    return {k.split(".")[0] for k in start if not torch.equal(start[k], end[k])}


@pytest.mark.parametrize(
    ("trains", "expected"),
    [
        ("selector", {"surface"}),
        ("selector_gate", {"surface", "gate"}),
        ("jssr_stage", {"epipolar", "surface", "gate"}),
    ],
)
def test_warm_up_trains_only_what_it_names(tmp_path: Path, trains: str, expected: set) -> None:
    start, end = _initial_and_trained(
        tmp_path, 2, selector_warmup_steps=2, selector_warmup_trains=trains
    )
    assert _moved(start, end) == expected
    # every parameter of the named modules moved (none is left out by the freeze)
    for key in start:
        if key.split(".")[0] in expected and start[key].dtype.is_floating_point:
            if key.startswith("gate.net.2") or "running" in key:
                continue  # the zero-initialised last layer may stay at 0 in two steps
            assert not torch.equal(start[key], end[key]), key


def test_after_the_warm_up_everything_trains(tmp_path: Path) -> None:
    start, end = _initial_and_trained(tmp_path, 2, selector_warmup_steps=1)
    assert {"surface", "decoder", "heads", "twoview", "epipolar"} <= _moved(start, end)


def test_an_unknown_warm_up_is_refused() -> None:
    cfg = load_variant_config("full_jssr", "smoke")
    with pytest.raises(ValueError, match="selector_warmup_trains"):
        replace(cfg, selector_warmup_trains="decoder")


def test_selector_lr_multiplier_makes_its_own_group() -> None:
    model = build_model("full_jssr", load_variant_config("full_jssr", "smoke"))
    config = load_train_config(SMOKE, {"selector_lr_multiplier": 10.0})
    groups = {g["name"]: g for g in make_optimizer(model, config).param_groups}
    assert groups["selector"]["lr"] == pytest.approx(10 * config.lr_head)
    assert {id(p) for p in groups["selector"]["params"]} == {
        id(p) for p in model.surface.parameters()
    }
    n = sum(len(g["params"]) for g in groups.values())
    assert n == len(list(model.parameters()))  # every parameter once


def test_kl_only_selection_gets_no_gradient_from_the_ade_term() -> None:
    def grad_of_phi(**changes: object) -> torch.Tensor:
        torch.manual_seed(0)
        cfg = replace(load_variant_config("full_jssr", "smoke"), **changes)
        model = build_model("full_jssr", cfg)
        batch = synthetic_batch(2, 7, model.input_size_px, seed=1)
        _, parts = model.loss(batch, model(batch))
        (parts["surf_ade_mm"]).backward()
        return model.surface.phi[0].weight.grad

    assert grad_of_phi().abs().sum() > 0  # the paper's: ADE(f̂surf) reaches P
    g = grad_of_phi(surface_ade_grad_to_selection=False)
    assert g is None or g.abs().sum() == 0


def test_full_jssr_starts_from_a_twoview_checkpoint(tmp_path: Path) -> None:
    manifest, store, _ = make_split(tmp_path)
    tv = train("twoview_endpoints", SMOKE, manifest, store, tmp_path / "tv",
               overrides={**SETS, "max_steps": 1})  # fmt: skip
    path = train("full_jssr", SMOKE, manifest, store, tmp_path / "jssr", init_checkpoint=tv,
                 overrides={**SETS, "max_steps": 1, "lr_head": 0.0, "lr_backbone": 0.0,
                            "weight_decay": 0.0})  # fmt: skip
    parent, child = ckpt.load_checkpoint(tv)["model"], ckpt.load_checkpoint(path)["model"]
    shared = [k for k in child if not k.startswith(("epipolar.", "surface.", "gate."))]
    assert shared and all(torch.equal(parent[k], child[k]) for k in shared)
    assert "coarse_weight.0.weight" in parent and "coarse_weight.0.weight" not in child


def _selection_grads(**changes: object) -> tuple[torch.Tensor, dict[str, torch.Tensor | None]]:
    """The output and the gradient of each loss part at the selection's φ (full_jssr smoke)."""
    grads: dict[str, torch.Tensor | None] = {}
    for part in ("field_mm", "surf_gate", "surf_kl", "surf_ade_mm"):
        torch.manual_seed(0)
        cfg = replace(load_variant_config("full_jssr", "smoke"), **changes)
        model = build_model("full_jssr", cfg)
        batch = synthetic_batch(2, 7, model.input_size_px, seed=1)
        with torch.no_grad():
            model.gate.net[-1].weight.normal_()  # γ off 0, so the output reads the selection
        out = model(batch)
        _, parts = model.loss(batch, out)
        parts[part].backward()
        grads[part] = model.surface.phi[0].weight.grad
    return out["field_cam0_mm"].detach(), grads


def test_selection_from_the_kl_alone_when_both_gradients_are_stopped() -> None:
    def norm(g: torch.Tensor | None) -> float:
        return 0.0 if g is None else float(g.abs().sum())

    paper_out, paper = _selection_grads()
    assert all(norm(paper[k]) > 0 for k in paper)  # every term reaches P in the paper's
    out, stopped = _selection_grads(
        selection_grad_from_output=False, surface_ade_grad_to_selection=False
    )
    assert torch.equal(out, paper_out)  # the outputs are unchanged
    assert norm(stopped["surf_kl"]) > 0
    assert (
        norm(stopped["field_mm"]) == norm(stopped["surf_gate"]) == norm(stopped["surf_ade_mm"]) == 0
    )
