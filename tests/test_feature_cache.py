"""Frozen-encoder mode: `show3d-kit features`, the feature store, and models that read it."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.datasets.feature_dataset import FeatureDataset, dataset_for
from show3d_kit.datasets.field_dataset import FieldDataset, load_manifest, make_loader
from show3d_kit.errors import KitError
from show3d_kit.features.encode import write_features
from show3d_kit.features.store import read_meta
from show3d_kit.models.encoders.image_encoder import FrozenEncoder
from show3d_kit.models.model_config import load_model_config
from show3d_kit.models.registry import build_model
from tests.test_dataset import STORE_H, STORE_W, make_split

VIT = f"""backbone = "vit_small_patch16_dinov3"
backbone_embed_dim = 32
backbone_depth = 1
backbone_num_heads = 2
backbone_patch_size = 8
input_size_px = [{STORE_W}, {STORE_H}]
embed_dim = 16
decoder_layers = 1
decoder_heads = 2
temporal_queries_per_hand = 2
mlp_hidden = 16
"""
RESNET = f"""backbone = "resnet18"
input_size_px = [{STORE_W}, {STORE_H}]
official_mlp = [16]
"""


@pytest.fixture(scope="module")
def cached(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("feat")
    manifest, store, _ = make_split(tmp)
    configs = {}
    for name, text in (("vit", VIT), ("resnet", RESNET)):
        path = tmp / f"{name}.toml"
        path.write_text(text)
        out = tmp / f"features_{name}"
        write_features(store, path, out, batch_size=8, progress=False)
        frozen = tmp / f"{name}_frozen.toml"
        frozen.write_text(text + f'encoder = "frozen"\nfeature_store = "{out}"\n')
        configs[name] = (path, frozen, out)
    return dict(tmp=tmp, manifest=manifest, store=store, configs=configs)


def test_store_records_the_encoder_identity(cached: dict) -> None:
    meta = read_meta(cached["configs"]["vit"][2])
    enc = meta["encoder"]
    assert enc["backbone"] == "vit_small_patch16_dinov3" and enc["weights_sha256"] is None
    assert enc["feature_stride_px"] == 8 and enc["channels"] == 32
    assert enc["input_size_px"] == [STORE_W, STORE_H]
    assert meta["grid_hw"] == [STORE_H // 8, STORE_W // 8]
    rec = next(p for p in Path(cached["store"]).glob("*/*/frames.json"))
    cached_rec = Path(cached["configs"]["vit"][2]) / rec.parent.relative_to(cached["store"])
    feats = np.load(cached_rec / "features.npy")
    n = len(json.loads(rec.read_text()))
    assert feats.shape == (n, 2, 32, STORE_H // 8, STORE_W // 8) and feats.dtype == np.float16


@pytest.mark.parametrize("variant", ["dino_direct", "temporal7", "full_jssr", "official_resnet50"])
def test_frozen_model_on_features_equals_the_image_model(cached: dict, variant: str) -> None:
    """Same weights: the frozen model on cached maps gives the image model's output (float16 maps)."""
    plain_path, frozen_path, _ = cached["configs"][
        "resnet" if variant == "official_resnet50" else "vit"
    ]
    torch.manual_seed(0)
    plain = build_model(variant, load_model_config(plain_path))  # encoder built first, seed 0
    frozen = build_model(variant, load_model_config(frozen_path))
    assert isinstance(frozen.backbone, FrozenEncoder)
    assert not list(frozen.backbone.parameters())
    missing = frozen.load_state_dict(
        {k: v for k, v in plain.state_dict().items() if not k.startswith("backbone.")}, strict=False
    )
    assert not missing.missing_keys and not missing.unexpected_keys
    df = load_manifest(cached["manifest"])
    ds_img = dataset_for(plain, df, cached["store"])
    ds_feat = dataset_for(frozen, df, cached["store"])
    assert type(ds_img) is FieldDataset and isinstance(ds_feat, FeatureDataset)
    idx = [0, 3, len(ds_img) - 1]
    batch_img = torch.utils.data.default_collate([ds_img[i] for i in idx])
    batch_feat = torch.utils.data.default_collate([ds_feat[i] for i in idx])
    assert "images" not in batch_feat and batch_feat["features"].shape[1] == plain.window
    plain.eval(), frozen.eval()
    with torch.no_grad():
        a = plain(batch_img)["field_cam0_mm"]
        b = frozen(batch_feat)["field_cam0_mm"]
    assert torch.isfinite(b).all()
    scale = float(a.abs().max())
    assert float((a - b).abs().max()) < 2e-2 * scale + 1e-3


def test_feature_batches_through_worker_processes(cached: dict) -> None:
    """A feature dataset's batches come through a loader with workers as without: its samples
    have no images, so the loader pools no image buffers for them (make science with
    --workers 1 stopped on a KeyError 'images' when it did)."""
    torch.manual_seed(0)
    frozen = build_model("full_jssr", load_model_config(cached["configs"]["vit"][1]))
    ds = dataset_for(frozen, load_manifest(cached["manifest"]), cached["store"])
    assert isinstance(ds, FeatureDataset) and not ds.decodes_batches

    def batches(workers: int) -> list[dict]:
        loader = make_loader(ds, batch_size=3, workers=workers, seed=0, pin_memory=False)
        return list(loader)

    alone, pooled = batches(0), batches(1)
    assert len(alone) == len(pooled) == -(-len(ds) // 3)
    for a, b in zip(alone, pooled, strict=True):
        assert a.keys() == b.keys() and "images" not in a
        assert all(torch.equal(a[k], b[k]) for k in a)


def test_refusals(cached: dict) -> None:
    """A frozen model knows its store by name only; the store is checked when the dataset opens it."""
    vit_path, _, vit_store = cached["configs"]["vit"]
    base = load_model_config(vit_path)
    df = load_manifest(cached["manifest"])

    def dataset(config):  # type: ignore[no-untyped-def]
        return dataset_for(build_model("dino_direct", config), df, cached["store"])

    with pytest.raises(KitError, match="needs feature_store"):
        build_model("dino_direct", replace(base, encoder="frozen"))
    other = replace(base, encoder="frozen", feature_store=str(vit_store), backbone_depth=2)
    with pytest.raises(KitError, match="another encoder: overrides"):
        dataset(other)
    sized = replace(base, encoder="frozen", feature_store=str(vit_store), input_size_px=(16, 24))
    with pytest.raises(KitError, match="another encoder: input_size_px"):
        dataset(sized)
    not_a_store = replace(base, encoder="frozen", feature_store=str(cached["tmp"] / "nowhere"))
    model = build_model("dino_direct", not_a_store)  # builds: the model reads no file
    assert model.backbone.feature_store == str(cached["tmp"] / "nowhere")
    with pytest.raises(KitError, match="not a feature store"):
        dataset(not_a_store)


def test_cli_features_train_predict(cached: dict) -> None:
    tmp = cached["tmp"]
    vit_path, frozen_path, _ = cached["configs"]["vit"]
    runner = CliRunner()
    res = runner.invoke(
        cli,
        ["features", "--store", str(cached["store"]), "--model-config", str(vit_path),
         "--out", str(tmp / "again")],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "stride 8 px" in res.output
    again = runner.invoke(
        cli,
        ["features", "--store", str(cached["store"]), "--model-config", str(vit_path),
         "--out", str(tmp / "again")],
    )  # fmt: skip
    assert again.exit_code == 2 and "--force" in again.output
    train = [
        "train", "--variant", "temporal7", "--config", "pipelines/train/smoke.toml",
        "--model-config", str(frozen_path), "--train", str(cached["manifest"]),
        "--store", str(cached["store"]), "--workers", "0", "--set", "max_steps=2",
        "--set", "global_batch=4", "--set", "micro_batch=4",
    ]  # fmt: skip
    flipped = runner.invoke(cli, [*train, "--out", str(tmp / "run_flip")])
    assert flipped.exit_code == 2 and "flip_probability = 0" in flipped.output, flipped.output
    res = runner.invoke(cli, [*train, "--set", "flip_probability=0", "--out", str(tmp / "run")])
    assert res.exit_code == 0, res.output
    res = runner.invoke(
        cli,
        ["predict", "--checkpoint", str(tmp / "run" / "checkpoint.pt"), "--manifest",
         str(cached["manifest"]), "--store", str(cached["store"]), "--out", str(tmp / "p.npz"),
         "--allow-incomplete"],  # the run stops at its max_steps
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    missing = tmp / "frozen_nostore.toml"
    missing.write_text(VIT + 'encoder = "frozen"\n')
    res = runner.invoke(cli, [*train, "--set", "flip_probability=0", "--model-config", str(missing),
                              "--out", str(tmp / "run2")])  # fmt: skip
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output


def test_frozen_run_with_a_weights_file_predicts(cached: dict, tmp_path: Path) -> None:
    """The heads of a frozen encoder loaded from a weights file predict from the same store
    (the predictor keeps the weights file: it is the identity of the feature store)."""
    import timm
    from safetensors.torch import save_file

    from show3d_kit.inference.predict import predict
    from show3d_kit.training.loop import train
    from show3d_kit.training.requests import PredictRequest, TrainRequest

    torch.manual_seed(3)
    net = timm.create_model(
        "vit_small_patch16_dinov3", pretrained=False, num_classes=0, dynamic_img_size=True,
        embed_dim=32, depth=1, num_heads=2, patch_size=8,
    )  # fmt: skip
    weights = tmp_path / "vit.safetensors"
    save_file({k: v.contiguous() for k, v in net.state_dict().items()}, str(weights))
    with_weights = VIT + f'weights = "{weights}"\n'
    image_cfg = tmp_path / "vit_w.toml"
    image_cfg.write_text(with_weights)
    features = tmp_path / "features"
    write_features(cached["store"], image_cfg, features, batch_size=8, progress=False)
    assert read_meta(features)["encoder"]["weights_sha256"] is not None
    frozen = tmp_path / "vit_w_frozen.toml"
    frozen.write_text(with_weights + f'encoder = "frozen"\nfeature_store = "{features}"\n')
    train_cfg = tmp_path / "train.toml"
    train_cfg.write_text(
        "epochs = 1\nglobal_batch = 4\nmicro_batch = 4\nflip_probability = 0.0\nworkers = 0\n"
        'device = "cpu"\nbf16 = false\nprogress = false\n'
    )
    run = tmp_path / "run"
    train(TrainRequest("dino_direct", train_cfg, cached["manifest"], cached["store"], run,
                       model_config_path=frozen))  # fmt: skip
    out = tmp_path / "p.npz"
    predict(PredictRequest(run / "checkpoint.pt", cached["manifest"], cached["store"], out,
                           progress=False))  # fmt: skip
    assert out.is_file()
