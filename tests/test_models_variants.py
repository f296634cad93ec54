"""The five Table 1 variants at smoke scale: forward, backward, losses, configs, weights."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from show3d_kit.config import load_config
from show3d_kit.constants import ABLATION_VARIANTS, NUM_JOINTS
from show3d_kit.errors import KitError
from show3d_kit.models.batch import synthetic_batch
from show3d_kit.models.encoders.backbones import Backbone
from show3d_kit.models.registry import (
    VARIANTS,
    ModelConfig,
    build_model,
    count_parameters,
    load_model_config,
    load_variant_config,
    variant_config_path,
)


def smoke_model(variant: str, **changes):
    torch.manual_seed(0)
    cfg = load_variant_config(variant, "smoke")
    return build_model(variant, replace(cfg, **changes) if changes else cfg)


def test_registry_covers_the_ablation_rows() -> None:
    assert VARIANTS == ABLATION_VARIANTS
    for v in VARIANTS:
        for scale in ("smoke", "full", "science"):
            cfg = load_model_config(variant_config_path(v, scale))
            assert cfg.variant == v
    full = load_variant_config("full_jssr", "full")
    assert "dinov3" in full.backbone and full.input_size_px == (512, 512)
    official = load_variant_config("official_resnet50", "full")
    assert official.backbone == "resnet50" and official.input_size_px == (224, 224)


@pytest.mark.parametrize("variant", VARIANTS)
def test_variant_forward_backward(variant: str) -> None:
    model = smoke_model(variant)
    assert model.variant == variant and model.window == (
        1 if variant in ("official_resnet50", "dino_direct") else 7
    )
    batch = synthetic_batch(2, model.window, model.input_size_px, seed=1)
    out = model(batch)
    assert out["field_cam0_mm"].shape == (2, 2, NUM_JOINTS, 3)
    if variant != "official_resnet50":
        assert out["joints_cam0_mm"].shape == (2, 2, NUM_JOINTS, 3)
    total, parts = model.loss(batch, out)
    assert total.ndim == 0 and torch.isfinite(total)
    assert all(torch.isfinite(p) for p in parts.values())
    total.backward()
    grads = [p.grad for p in model.backbone_parameters() if p.grad is not None]
    assert grads and any(bool(g.abs().sum() > 0) for g in grads)
    assert all(torch.isfinite(g).all() for g in grads)
    n = count_parameters(model)
    assert n["backbone"] > 0 and n["head"] > 0
    assert len(model.backbone_parameters()) + len(model.head_parameters()) == len(
        list(model.parameters())
    )


@pytest.mark.parametrize("variant", ["official_resnet50", "full_jssr"])
def test_loss_ignores_hands_without_a_target(variant: str) -> None:
    model = smoke_model(variant).eval()
    batch = synthetic_batch(2, model.window, model.input_size_px, seed=2)
    assert not batch["has_target"][-1, 1]
    with torch.no_grad():
        out = model(batch)
        a, _ = model.loss(batch, out)
        batch["field_cam0_mm"][-1, 1] = 1e4
        b, _ = model.loss(batch, out)
        batch["field_cam0_mm"][0, 0] += 50.0
        c, _ = model.loss(batch, out)
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_full_jssr_starts_at_its_parent_and_has_every_part() -> None:
    model = smoke_model("full_jssr")
    batch = synthetic_batch(2, 7, model.input_size_px, seed=3)
    out = model(batch)
    assert torch.equal(out["field_cam0_mm"], out["field_par_cam0_mm"])
    assert torch.equal(out["gamma"], torch.zeros_like(out["gamma"]))
    assert out["support_cam0_m"].shape == (2, 2, 945, 3) and out["support_valid"].any()
    assert out["ray_prob"].shape == (2, 2, NUM_JOINTS, 32)
    _, parts = model.loss(batch, out)
    for key in (
        "field_mm",
        "joints_mm",
        "field_dir_mm",
        "endpoint_mm",
        "view_endpoint",
        "field_par_mm",
        "surf",
        "surf_kl",
        "surf_ade_mm",
        "surf_gate",
    ):
        assert key in parts and torch.isfinite(parts[key])
    # the gate gets a gradient at initialisation (through d f_final / d gamma)
    parts["total"].backward()
    assert model.gate.net[-1].weight.grad.abs().sum() > 0


def test_full_jssr_gate_is_zero_when_no_candidate_is_valid() -> None:
    model = smoke_model("full_jssr").eval()
    torch.nn.init.normal_(model.gate.net[-1].weight)
    torch.nn.init.normal_(model.gate.net[-1].bias)
    batch = synthetic_batch(1, 7, model.input_size_px, seed=4)
    with torch.no_grad():
        assert not torch.equal(model(batch)["gamma"], torch.zeros(1, 2, NUM_JOINTS))
        T = batch["T_cam0_from_cam_m"]
        T[:, 1, :3, :3] = torch.diag(torch.tensor([-1.0, 1.0, -1.0]))  # camera 1 looks backwards
        out = model(batch)
    assert not out["support_valid"].any()
    assert torch.equal(out["gamma"], torch.zeros_like(out["gamma"]))
    assert torch.equal(out["field_cam0_mm"], out["field_par_cam0_mm"])
    assert torch.isfinite(out["field_cam0_mm"]).all()


def test_the_depth_prior_reorders_the_ray_depths() -> None:
    """The D4RT hook sits on the 32 ray depths of the epipolar stage (not the 945 support
    candidates): the batch's depth prior changes the ray's P; the flag off, it is ignored;
    the flag on, a batch without it is refused (never dropped silently)."""
    model = smoke_model(
        "full_jssr", use_aux_candidate_logits=True, depth_prior_path="unused-by-the-model"
    ).eval()
    batch = synthetic_batch(1, 7, model.input_size_px, seed=5, with_depth_prior=True)
    with torch.no_grad():
        a = model(batch)["ray_prob"]
        batch["depth_prior_maps"][:, :, 0] += 60.0  # the prior's depths 60 mm further
        b = model(batch)["ray_prob"]
    assert not torch.allclose(a, b)
    off = smoke_model("full_jssr").eval()  # flag off: the input is ignored
    with torch.no_grad():
        c = off(batch)["ray_prob"]
        del batch["depth_prior_maps"]
        d = off(batch)["ray_prob"]
    assert torch.equal(c, d)
    with pytest.raises(KitError, match="batch has no 'depth_prior_maps'"):
        model(batch)


def test_bad_inputs_and_configs_are_kit_errors(tmp_path: Path) -> None:
    model = smoke_model("temporal7")
    with pytest.raises(KitError, match="images must be"):
        model(synthetic_batch(1, 1, model.input_size_px))
    with pytest.raises(KitError, match="patch size"):
        model(synthetic_batch(1, 7, (60, 80)))
    bad = tmp_path / "bad.toml"
    bad.write_text('backbone = "resnet18"\ninput_size_px = [64, 64]\nbogus = 1\n')
    with pytest.raises(KitError, match="bogus"):
        load_model_config(bad)
    with pytest.raises(KitError, match="not 'full_jssr'"):
        build_model("full_jssr", load_variant_config("dino_direct", "smoke"))
    with pytest.raises(
        KitError, match="unknown variant .resnet.; expected one of official_resnet50, dino_direct"
    ):
        build_model("resnet", load_variant_config("dino_direct", "smoke"))
    cfg = load_config(ModelConfig, variant_config_path("dino_direct", "smoke"))
    assert isinstance(cfg.input_size_px, tuple)


def test_backbone_weights_load_through_the_config(tmp_path: Path) -> None:
    """build_model loads ``weights`` (wrapper prefixes stripped; .safetensors and .pth)."""
    from safetensors.torch import save_file

    torch.manual_seed(0)
    src = Backbone(
        "vit_small_patch16_dinov3", (64, 80), {"embed_dim": 64, "depth": 2, "num_heads": 2}
    )
    sd = {f"module.backbone.{k}": v.clone() for k, v in src.net.state_dict().items()}
    st = tmp_path / "w.safetensors"
    save_file(sd, str(st))
    pth = tmp_path / "w.pth"
    torch.save({"state_dict": sd}, pth)
    for path in (st, pth):
        torch.manual_seed(1)
        model = build_model(
            "dino_direct", replace(load_variant_config("dino_direct", "smoke"), weights=str(path))
        )
        assert model.weights_report.complete
        assert torch.equal(
            model.backbone.net.patch_embed.proj.weight, src.net.patch_embed.proj.weight
        )
    with pytest.raises(KitError, match="not found"):
        build_model(
            "dino_direct",
            replace(load_variant_config("dino_direct", "smoke"), weights=str(tmp_path / "no.pth")),
        )


def test_models_command_lists_every_variant() -> None:
    from show3d_kit.cli.models import models_command

    result = CliRunner().invoke(models_command, ["--scale", "smoke"])
    assert result.exit_code == 0, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 + len(VARIANTS)
    for variant, line in zip(VARIANTS, lines[1:]):
        assert line.split()[0] == variant
        model = smoke_model(variant)
        assert f"{count_parameters(model)['total']:,}" in line


@pytest.mark.parametrize("variant", ["official_resnet50", "full_jssr"])
def test_variant_trains_on_a_dataset_batch(tmp_path: Path, variant: str) -> None:
    """A batch from the training Dataset (the kit's own data path) goes through forward and backward."""
    from torch.utils.data import DataLoader

    from show3d_kit.datasets.field_dataset import FieldDataset, load_manifest
    from tests.test_dataset import make_split

    manifest, store, _ = make_split(tmp_path)
    model = smoke_model(variant)
    ds = FieldDataset(
        load_manifest(manifest), store, window=model.window, input_size_px=model.input_size_px
    )
    batch = next(iter(DataLoader(ds, batch_size=2)))
    assert batch["images"].shape[1:] == (
        model.window,
        2,
        model.input_size_px[1],
        model.input_size_px[0],
    )
    out = model(batch)
    total, parts = model.loss(batch, out)
    assert all(torch.isfinite(p) for p in parts.values())
    total.backward()
    assert any(
        p.grad is not None and bool(p.grad.abs().sum() > 0) for p in model.backbone_parameters()
    )


def test_geometric_stage_stays_float32_under_bf16_autocast() -> None:
    model = smoke_model("full_jssr")
    batch = synthetic_batch(1, 7, model.input_size_px, seed=6)
    with torch.autocast(device_type="cpu", dtype=torch.bfloat16):
        out = model(batch)
        total, _ = model.loss(batch, out)
    for key in (
        "field_cam0_mm",
        "joints_cam0_mm",
        "endpoint_coarse_cam0_m",
        "support_cam0_m",
        "gamma",
    ):
        assert out[key].dtype == torch.float32 and torch.isfinite(out[key]).all(), key
    assert torch.equal(out["field_cam0_mm"], out["field_par_cam0_mm"])
    total.backward()
    assert torch.isfinite(total)


def test_every_parameter_of_every_variant_gets_a_gradient(tmp_path: Path) -> None:
    """One step on a batch of the kit's Dataset reaches every parameter of every variant, so
    DDP runs without ``find_unused_parameters`` (pipelines/train/full_*.toml turn it off)."""
    from torch.utils.data import DataLoader

    from show3d_kit.datasets.field_dataset import FieldDataset, load_manifest
    from tests.test_dataset import make_split

    manifest, store, _ = make_split(tmp_path)
    rows = load_manifest(manifest)
    for variant in VARIANTS:
        model = smoke_model(variant)
        ds = FieldDataset(rows, store, window=model.window, input_size_px=model.input_size_px)
        batch = next(iter(DataLoader(ds, batch_size=2)))
        total, _ = model.loss(batch, model(batch))
        total.backward()
        unused = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
        assert not unused, (variant, unused)
    for name in ("pipelines/train/full_1gpu.toml", "pipelines/train/full_8gpu.toml"):
        cfg = (Path(__file__).resolve().parents[1] / name).read_text(encoding="utf-8")
        assert "ddp_find_unused_parameters = false" in cfg, name


def test_pruned_cnn_encoder_uses_every_tensor() -> None:
    """feature_stride removes the stages after the feature level: every parameter gets a gradient."""
    for name, stride, channels in (("tf_efficientnet_lite0", 8, 40), ("resnet18", 16, 256)):
        backbone = Backbone(name, (64, 64), feature_stride_px=stride)
        assert backbone.stride_px == stride and backbone.out_channels == channels
        out = backbone(torch.rand(2, 1, 64, 64))
        assert out.feature_map.shape == (2, channels, 64 // stride, 64 // stride)
        out.feature_map.square().mean().backward()
        assert all(p.grad is not None for p in backbone.parameters()), name
    with pytest.raises(KitError, match="strides"):
        Backbone("resnet18", (64, 64), feature_stride_px=64)


def test_grad_checkpointing_gives_the_same_outputs_and_gradients() -> None:
    """``grad_checkpointing = true`` recomputes the encoder blocks in backward (each block runs
    twice per step) and changes no number."""
    batch = synthetic_batch(1, 7, load_variant_config("temporal7", "smoke").input_size_px, seed=3)
    results = []
    for on in (False, True):
        model = smoke_model("temporal7", grad_checkpointing=on)
        calls: list[int] = []
        # the block's first layer (a recomputation stops once it has what backward needs)
        model.backbone.net.blocks[0].norm1.register_forward_hook(
            lambda *_, seen=calls: seen.append(1)
        )
        out = model(batch)
        total, _ = model.loss(batch, out)
        total.backward()
        grads = {n: p.grad.clone() for n, p in model.named_parameters()}
        results.append((out["field_cam0_mm"].detach(), total.detach(), grads, len(calls)))
    (f0, t0, g0, c0), (f1, t1, g1, c1) = results
    assert (c0, c1) == (1, 2)
    assert torch.allclose(f0, f1, atol=1e-5) and torch.allclose(t0, t1, rtol=1e-6)
    for name, grad in g0.items():
        assert torch.allclose(grad, g1[name], rtol=1e-4, atol=1e-7), name
    for variant in ("temporal7", "twoview_endpoints", "full_jssr"):
        assert load_variant_config(variant, "full").grad_checkpointing
