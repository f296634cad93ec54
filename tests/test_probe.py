"""The selection's evidence probe (show3d_kit/science/probe.py): fresh selections trained on
KL(π‖P) over fit samples, scored on held-out ones, the model untouched."""

from __future__ import annotations

import pytest
import torch

from show3d_kit.models.batch import synthetic_batch
from show3d_kit.models.registry import build_model, load_variant_config
from show3d_kit.science.probe import PROBES, format_probe, run_probes


def test_probes_learn_on_fit_samples_and_leave_the_model_alone() -> None:
    torch.manual_seed(0)
    model = build_model("full_jssr", load_variant_config("full_jssr", "smoke"))
    before = {k: v.clone() for k, v in model.state_dict().items()}
    size = model.input_size_px
    loaders = {
        "fit": [synthetic_batch(2, 7, size, seed=3)],
        "heldout": [synthetic_batch(2, 7, size, seed=4)],
    }
    rows = run_probes(model, loaders, steps=60, lr=3e-2)
    after = model.state_dict()
    assert all(torch.equal(v, after[k]) for k, v in before.items())
    own = rows["checkpoint's selection"]
    assert set(rows) == {"checkpoint's selection", *(f"probe: {n}" for n in PROBES)}
    probe = rows["probe: features"]
    assert probe["fit"]["kl_pi_p"] < 0.7 * own["fit"]["kl_pi_p"]  # it learns what it is fit on
    assert probe["fit"]["entropy_p_over_uniform"] < own["fit"]["entropy_p_over_uniform"]
    # every probe is scored on the same target π and parent as the checkpoint's selection
    for side in ("fit", "heldout"):
        for name in rows:
            assert rows[name][side]["ade_mm"]["target_surf"] == own[side]["ade_mm"]["target_surf"]
    text = format_probe(
        {"checkpoint": "c", "fit": "f", "heldout": "h", "samples": {"fit": 2, "heldout": 2},
         "sigma_mm": 35.0, "steps": 60, "lr": 3e-2, "rows": rows}
    )  # fmt: skip
    assert text.count("| probe: features |") == 2 and "geometry only" in text


def test_gradient_shares_follow_the_configs_weights() -> None:
    from dataclasses import replace

    from show3d_kit.science.probe import GRADIENT_TERMS, gradient_shares

    def shares(**changes: object) -> dict:
        torch.manual_seed(0)
        cfg = replace(load_variant_config("full_jssr", "smoke"), **changes)
        model = build_model("full_jssr", cfg)
        return gradient_shares(model, [synthetic_batch(2, 7, model.input_size_px, seed=3)])

    paper, heavy = shares(), shares(surface_kl_weight=1.0)
    assert set(paper["norm"]) == set(GRADIENT_TERMS)
    assert paper["cos_with_kl"]["kl"] == pytest.approx(1.0)
    assert heavy["norm"]["kl"] == pytest.approx(50 * paper["norm"]["kl"], rel=1e-4)
    assert heavy["kl_share_of_total_norm"] > paper["kl_share_of_total_norm"]
    # the zero-initialised gate: the main loss reaches P only through γ, which is 0 at init
    assert paper["norm"]["main"] == 0.0
