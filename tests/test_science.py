"""`show3d-kit science` end to end on a tiny store: seeds, seed means, step-wise CIs, diagnostics,
resolvability; and the step columns of train-all's table."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from show3d_kit.errors import KitError
from show3d_kit.features.encode import write_features
from show3d_kit.science.config import load_science_config
from show3d_kit.science.run import run_science
from show3d_kit.submission.predfile import read_predictions
from tests.test_dataset import make_split
from tests.test_feature_cache import VIT

TRAIN = """epochs = 1
global_batch = 4
micro_batch = 4
lr_head = 1e-3
warmup_steps = 1
flip_probability = 0.0
workers = 0
device = "cpu"
bf16 = false
progress = false
"""


def _config(tmp: Path, model: Path, train: Path) -> Path:
    rows = ""
    for key, variant in (("direct", "dino_direct"), ("jssr", "full_jssr")):
        rows += (
            f'[[rows]]\nkey = "{key}"\nname = "{key} (tiny ViT, frozen)"\nvariant = "{variant}"\n'
            f'model_config = "{model}"\ntrain_config = "{train}"\nfrozen = true\n\n'
        )
    # issue 18: a sharper selection target, one seed, compared with the paper's σ and Direct
    rows += (
        f'[[rows]]\nkey = "jssr_s10"\nname = "jssr σ 10"\nvariant = "full_jssr"\n'
        f'model_config = "{model}"\ntrain_config = "{train}"\nfrozen = true\n'
        "model_overrides = { surface_sigma_mm = 10.0 }\nseeds = [0]\n"
        'compare_with = ["jssr", "direct"]\n\n'
    )
    path = tmp / "science.toml"
    path.write_text(f'seeds = [0, 1]\nn_boot = 300\ndiagnose = "jssr"\n\n{rows}')
    return path


def test_science_end_to_end(tmp_path: Path) -> None:
    manifest, store, _ = make_split(tmp_path)
    model = tmp_path / "vit.toml"
    model.write_text(VIT)
    train = tmp_path / "train.toml"
    train.write_text(TRAIN)
    features = tmp_path / "features"
    write_features(store, model, features, progress=False)
    config = _config(tmp_path, model, train)
    out = tmp_path / "sci"
    md = run_science(config, manifest, manifest, store, out, features=features)
    text = md.read_text()
    assert "direct (tiny ViT, frozen)" in text and " ± " in text and "95 % CI" in text
    assert "Resolvability" in text and "Training mean (reference)" in text
    assert "; machine: " in text.splitlines()[0]  # the caption: commit, date, machine
    refs = json.loads((out / "ablation.json").read_text())["references"]
    assert refs["zeros"]["mean_ade_mm"] > 0 and refs["train-mean"]["mean_ade_mm"] > 0
    with open(out / "ablation.csv") as f:
        table = list(csv.DictReader(f))
    assert [r["key"] for r in table] == ["direct", "jssr", "jssr_s10"]
    assert table[0]["step_delta_mean_ade_mm"] == "" and table[1]["step_delta_mean_ade_mm"] != ""
    assert [r["seeds"] for r in table] == ["2", "2", "1"]
    step = json.loads((out / "steps" / "jssr.json").read_text())
    lo, hi = step["ci95_mean_ade_mm"]
    assert lo <= step["delta_mean_ade_mm"] <= hi
    assert step["ci_method"] == "BCa" and 0.0 < step["p_value"] <= 1.0
    # the σ = 10 mm row: trained with it (run.json), compared with the paper's σ and with Direct
    run = json.loads((out / "runs" / "jssr_s10" / "seed0" / "run.json").read_text())
    assert run["model_config"]["surface_sigma_mm"] == 10.0
    assert not (out / "runs" / "jssr_s10" / "seed1").exists()
    paper = json.loads((out / "runs" / "jssr" / "seed0" / "run.json").read_text())
    assert paper["model_config"]["surface_sigma_mm"] == 35.0
    vs_paper = json.loads((out / "steps" / "jssr_s10_vs_jssr.json").read_text())
    vs_direct = json.loads((out / "steps" / "jssr_s10_vs_direct.json").read_text())
    assert (vs_paper["a"], vs_paper["b"], vs_direct["a"]) == ("jssr", "jssr_s10", "direct")
    assert json.loads((out / "steps" / "jssr_s10.json").read_text()) == vs_paper
    assert "jssr σ 10 vs direct (tiny ViT, frozen): ΔADE" in text and "| p |" in text
    # the step compares the seed means, and the seed mean is the mean of the seeds' fields
    seeds = [read_predictions(out / "predictions" / f"jssr_seed{s}.npz") for s in (0, 1)]
    mean = read_predictions(out / "predictions" / "jssr_mean.npz")
    assert np.allclose(
        mean.left_to_object_mm, (seeds[0].left_to_object_mm + seeds[1].left_to_object_mm) / 2
    )
    diag = json.loads((out / "diagnostics.json").read_text())
    m = diag["mean"]
    assert len(diag["seeds"]) == 2 and -1.0 <= m["gamma_mean"] <= 1.0
    assert 0.0 <= m["support_valid_fraction"] <= 1.0
    assert set(m["ade_mm"]) == {
        *("dir", "coarse", "ray", "par", "surf", "final", "target_surf", "oracle_surf")
    }
    assert 0.0 <= m["target_entropy_normalised"] <= 1.0
    assert all(np.isfinite(v) for v in m["ade_mm"].values())
    assert sum(m["gamma_histogram"]["counts"]) == sum(r["hands"] for r in diag["seeds"]) * 21
    res = json.loads((out / "resolvability.json").read_text())
    assert res["science"]["feature_stride_px"] == 8
    assert res["science"]["support_view0"]["distinct_cells"]["median"] >= 1
    # the selector-only check through the CLI, on a training checkpoint
    from click.testing import CliRunner

    from show3d_kit.cli.main import cli

    ckpt = out / "runs" / "jssr" / "seed0" / "checkpoint.pt"
    sel_json = tmp_path / "selector.json"
    args = ["diagnose", str(ckpt), "--manifest", str(manifest), "--store", str(store)]
    r = CliRunner().invoke(
        cli, [*args, "--selector-only", "--samples", "4", "--steps", "6", "--json", str(sel_json)]
    )
    assert r.exit_code == 0, r.output
    assert "| selector only |" in r.output
    sel = json.loads(sel_json.read_text())
    assert sel["sigma_mm"] == 35.0 and sel["samples"] == 4 and sel["gradient_reached_selection"]
    assert sel["after"]["kl_pi_p"] < sel["before"]["kl_pi_p"]
    r = CliRunner().invoke(cli, [*args, "--selector-only", "--steps", "-1"])
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    # resuming does not train again
    before = (out / "runs" / "jssr" / "seed0" / "checkpoint.pt").stat().st_mtime
    run_science(config, manifest, manifest, store, out, features=features)
    assert (out / "runs" / "jssr" / "seed0" / "checkpoint.pt").stat().st_mtime == before


def test_bad_science_config(tmp_path: Path) -> None:
    bad = tmp_path / "s.toml"
    bad.write_text(
        'seeds = [0]\n[[rows]]\nkey = "a"\nname = "a"\nvariant = "dino_indirect"\nmodel_config = "m"\ntrain_config = "t"\n'
    )
    with pytest.raises(KitError, match="unknown variant"):
        load_science_config(bad)
    bad.write_text(
        'seeds = [0]\ncolour = 1\n[[rows]]\nkey = "a"\nname = "a"\nvariant = "dino_direct"\nmodel_config = "m"\ntrain_config = "t"\n'
    )
    with pytest.raises(KitError, match="unknown config key 'colour'"):
        load_science_config(bad)


def test_a_row_cut_by_max_steps_is_refused_before_any_work(tmp_path: Path) -> None:
    """The table predicts only with finished runs: a budget in steps is refused up front."""
    model = tmp_path / "vit.toml"
    model.write_text(VIT)
    train = tmp_path / "train.toml"
    train.write_text(TRAIN + "max_steps = 30\n")
    config = _config(tmp_path, model, train)
    with pytest.raises(KitError, match="row 'direct': its train config sets max_steps"):
        run_science(config, tmp_path / "none.parquet", tmp_path / "none.parquet",
                    tmp_path / "store", tmp_path / "out")  # fmt: skip
    assert not (tmp_path / "out").exists()


def test_diagnostics_target_of_a_support_holding_every_endpoint() -> None:
    """Candidates exactly on the 21 true endpoints (500 mm apart) and the rest 10 m away: the
    target π (σ = 35 mm) is one-hot, so the field it selects is exact and its entropy 0,
    while a uniform P has the uniform's entropy (100 %)."""
    import torch

    from show3d_kit.constants import EPIPOLAR_CANDIDATES_K, MM_PER_M, NUM_JOINTS, SUPPORT_CANDIDATES
    from show3d_kit.science.diagnostics import FIELDS, _Sums

    n_cand, k = SUPPORT_CANDIDATES, EPIPOLAR_CANDIDATES_K
    joints_mm = torch.zeros(1, 2, NUM_JOINTS, 3)
    joints_mm[..., 2] = 400.0
    field_mm = torch.zeros(1, 2, NUM_JOINTS, 3)
    field_mm[..., 0] = 500.0 * torch.arange(NUM_JOINTS, dtype=torch.float32)
    cands_m = torch.full((1, 2, n_cand, 3), 10.0)
    cands_m[:, :, :NUM_JOINTS] = (joints_mm + field_mm) / MM_PER_M
    out = {name: field_mm + 7.0 for name in FIELDS.values()}
    out |= {
        "joints_cam0_mm": joints_mm,
        "support_cam0_m": cands_m,
        "support_valid": torch.ones(1, 2, n_cand, dtype=torch.bool),
        "surface_prob": torch.full((1, 2, NUM_JOINTS, n_cand), 1.0 / n_cand),
        "gamma": torch.zeros(1, 2, NUM_JOINTS),
        "ray_valid": torch.ones(1, 2, NUM_JOINTS, k, dtype=torch.bool),
        "ray_prob": torch.full((1, 2, NUM_JOINTS, k), 1.0 / k),
        "parent_weight": torch.full((1, 2, NUM_JOINTS), 0.5),
    }
    sums = _Sums()
    sums.update({"has_target": torch.ones(1, 2), "field_cam0_mm": field_mm}, out)
    r = sums.result()
    # (the oracle's float32 cdist in metres, candidates up to 10 m away, is good to ~0.01 mm)
    assert r["ade_mm"]["target_surf"] < 1e-3 and r["ade_mm"]["oracle_surf"] < 0.05
    assert abs(r["ade_mm"]["final"] - 7.0 * 3**0.5) < 1e-4
    assert r["target_entropy_normalised"] < 1e-6
    assert abs(r["surface_entropy_normalised"] - 1.0) < 1e-5


def test_selection_table_rows_start_from_another_row_with_their_own_train_keys(
    tmp_path: Path,
) -> None:
    """Issue 23: a named table (``table``) with per-row JSSR diagnostics (``diagnose_rows``) next
    to each full_jssr row's ADE; a row that starts from another row's checkpoint (``init_from``,
    the staged schedule) with its own train keys (``train_overrides``)."""
    manifest, store, _ = make_split(tmp_path)
    model = tmp_path / "vit.toml"
    model.write_text(VIT)
    train = tmp_path / "train.toml"
    train.write_text(TRAIN)
    features = tmp_path / "features"
    write_features(store, model, features, progress=False)
    common = f'model_config = "{model}"\ntrain_config = "{train}"\nfrozen = true\n'
    config = tmp_path / "selection.toml"
    config.write_text(
        'seeds = [0]\nn_boot = 200\ndiagnose_rows = true\ntable = "sel"\n\n'
        f'[[rows]]\nkey = "tv"\nname = "tv"\nvariant = "twoview_endpoints"\n{common}\n'
        f'[[rows]]\nkey = "staged"\nname = "staged"\nvariant = "full_jssr"\n{common}'
        'init_from = "tv"\ntrain_overrides = { epochs = 2, selector_lr_multiplier = 5.0 }\n'
        'model_overrides = { selector_warmup_steps = 1, selector_warmup_trains = "jssr_stage" }\n'
    )
    out = tmp_path / "sci"
    md = run_science(config, manifest, manifest, store, out, features=features)
    assert md.name == "sel.md" and not (out / "ablation.md").exists()
    doc = json.loads((out / "sel.json").read_text())
    tv, staged = doc["rows"]
    assert "diagnostics" not in tv
    d = staged["diagnostics"]
    assert d["seeds"] == [0] and 0.0 <= d["surface_entropy_normalised"] <= 1.0
    assert {"par", "surf", "target_surf", "oracle_surf", "final", "gamma_mean"} <= set(d)
    assert "JSSR stage per row" in md.read_text() and "| staged |" in md.read_text()
    run = json.loads((out / "runs" / "staged" / "seed0" / "run.json").read_text())
    assert run["train_config"]["epochs"] == 2 and run["train_config"]["selector_lr_multiplier"] == 5
    assert run["inputs"]["base_checkpoint"] == str(out / "runs" / "tv" / "seed0" / "checkpoint.pt")
    bad = tmp_path / "bad.toml"
    for extra, match in (
        ('init_from = "later"\n', "starts from 'later', not a row above it"),
        ("train_overrides = { colour = 1 }\n", "train_overrides: unknown key 'colour'"),
    ):
        bad.write_text(
            f'seeds = [0]\n[[rows]]\nkey = "a"\nname = "a"\nvariant = "full_jssr"\n{common}{extra}'
        )
        with pytest.raises(KitError, match=match):
            load_science_config(bad)
