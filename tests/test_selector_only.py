"""The selector-only check (show3d_kit/science/selector.py): trained alone on KL(π‖P), the
surface selection gets within a stated KL of its target; with the KL's gradient cut it does not."""

from __future__ import annotations

import pytest
import torch

from show3d_kit.models.batch import synthetic_batch
from show3d_kit.models.registry import build_model, load_variant_config
from show3d_kit.science import selector

#: The stated bound: after 80 steps the mean KL(π‖P) over target joints is below this (nats).
#: Measured: 0.53 at the start (random init, near-uniform P), 0.21 after; cut gradient: 0.53.
KL_BOUND_NATS = 0.3
STEPS = 80


def _run() -> dict:
    torch.manual_seed(0)
    model = build_model("full_jssr", load_variant_config("full_jssr", "smoke"))
    trunk = {k: v.clone() for k, v in model.state_dict().items() if not k.startswith("surface.")}
    batches = [synthetic_batch(2, 7, model.input_size_px, seed=3)]
    result = selector.train_selector_only(model, batches, steps=STEPS, lr=3e-2, sigma_mm=35.0)
    after = model.state_dict()
    assert all(torch.equal(v, after[k]) for k, v in trunk.items())  # the trunk is frozen
    return result


def test_the_selection_alone_learns_its_target() -> None:
    r = _run()
    assert r["gradient_reached_selection"]
    assert r["before"]["kl_pi_p"] > KL_BOUND_NATS  # the bound is not met at the start
    assert r["after"]["kl_pi_p"] < KL_BOUND_NATS
    assert r["after"]["entropy_p_over_uniform"] < r["before"]["entropy_p_over_uniform"] <= 1.0
    a, b = r["after"]["ade_mm"], r["before"]["ade_mm"]
    assert a["surf"] < b["surf"]  # P moved towards π, so f̂surf towards P = π
    assert a["par"] == b["par"] and a["target_surf"] == b["target_surf"]  # the trunk did not move


def test_the_check_fails_when_the_kl_gradient_is_cut(monkeypatch) -> None:
    """The same run with the selection's logits detached inside the KL: nothing learns, and the
    bound of the test above is not met (so that test can fail)."""
    original = selector.kl_to_selection
    monkeypatch.setattr(
        selector,
        "kl_to_selection",
        lambda pi, logits, valid: original(pi, logits.detach(), valid),
    )
    r = _run()
    assert not r["gradient_reached_selection"]
    assert r["after"]["kl_pi_p"] == pytest.approx(r["before"]["kl_pi_p"])
    assert not r["after"]["kl_pi_p"] < KL_BOUND_NATS
