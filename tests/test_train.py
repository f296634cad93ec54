"""Training: the loop, checkpoints and exact resumption after SIGKILL, torchrun DDP, bad input.

The model here is a tiny stand-in that follows the model API (so these tests do
not depend on the real variants' speed); the end-to-end smoke test at the bottom
uses the real registry.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import tomllib
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_dataset import make_split  # noqa: E402

from show3d_kit.errors import KitError  # noqa: E402
from show3d_kit.models.batch import images_to_float  # noqa: E402
from show3d_kit.models.registry import ModelFactory  # noqa: E402
from show3d_kit.training.checkpoint import load_checkpoint  # noqa: E402
from show3d_kit.training.loop import train as train_request  # noqa: E402
from show3d_kit.training.requests import PredictRequest, TrainRequest  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def train(*args: Any, factory: ModelFactory | None = None, **kw: Any) -> Path:
    """``train`` of the request these arguments name (TrainRequest's fields, in its order)."""
    return train_request(TrainRequest(*args, **kw), factory=factory)


def predict(*args: Any, factory: ModelFactory | None = None, **kw: Any) -> Path:
    """``predict`` of the request these arguments name (PredictRequest's fields, in its order)."""
    from show3d_kit.inference.predict import predict as predict_request

    return predict_request(PredictRequest(*args, **kw), factory=factory)


BUILT: list[nn.Module] = []


class TinyModel(nn.Module):
    """Follows the model API: variant, window, input_size_px, two parameter groups, forward, loss."""

    def __init__(
        self,
        variant: str,
        window: int = 1,
        width: int = 16,
        height: int = 20,
        dropout: float = 0.2,
        sleep_s: float = 0.0,
    ) -> None:
        super().__init__()
        self.variant = variant
        self.window = window
        self.input_size_px = (width, height)
        self.sleep_s = sleep_s
        self.backbone = nn.Sequential(
            nn.Conv2d(2 * window, 4, 3, stride=2), nn.ReLU(), nn.AdaptiveAvgPool2d(2), nn.Flatten()
        )
        self.head = nn.Sequential(nn.Dropout(dropout), nn.Linear(16 + 18 + 16, 2 * 21 * 3))

    def backbone_parameters(self):
        return self.backbone.parameters()

    def head_parameters(self):
        return self.head.parameters()

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        if self.sleep_s:
            time.sleep(self.sleep_s)
        x = images_to_float(batch["images"]).flatten(1, 2)
        B = x.shape[0]
        feats = torch.cat(
            [
                self.backbone(x),
                batch["K_px"].reshape(B, -1) / 50.0,
                batch["T_cam0_from_cam_m"][:, 1].reshape(B, -1),
            ],
            dim=1,
        )
        return {"field_cam0_mm": self.head(feats).view(B, 2, 21, 3) * 20.0}

    def loss(self, batch, outputs):
        err = (outputs["field_cam0_mm"] - batch["field_cam0_mm"]).norm(dim=-1).mean(-1)
        mask = batch["has_target"].float()
        total = (err * mask).sum() / mask.sum().clamp(min=1.0)
        return total, {"field_ade_mm": total.detach()}


def _resolve(path: Path, overrides: dict[str, Any]) -> dict[str, Any]:
    data = tomllib.loads(Path(path).read_text()) if Path(path).is_file() else {}
    data.update(overrides)
    return data


def _build(variant: str, config: dict[str, Any]) -> nn.Module:
    model = TinyModel(variant, **config)
    BUILT.append(model)
    return model


FACTORY = ModelFactory(resolve=_resolve, build=_build, variants=("dino_direct", "temporal7"))

TRAIN_TOML = """
epochs = 2
global_batch = 4
micro_batch = 2
lr_backbone = 1e-3
lr_head = 1e-2
warmup_steps = 2
checkpoint_every_steps = 3
workers = 0
device = "cpu"
progress = false
"""


def _configs(tmp: Path, *, window: int = 1, sleep_s: float = 0.0) -> tuple[Path, Path]:
    train_cfg = tmp / "train.toml"
    train_cfg.write_text(TRAIN_TOML)
    model_cfg = tmp / "model.toml"
    model_cfg.write_text(f"window = {window}\nsleep_s = {sleep_s}\n")
    return train_cfg, model_cfg


SCRIPT = """
import sys, torch
sys.path.insert(0, {tests!r})
import test_train as t
resume = "--resume" in sys.argv
t.train("dino_direct", {cfg!r}, {manifest!r}, {store!r}, sys.argv[1], model_config_path={model_cfg!r},
        resume=resume, factory=t.FACTORY)
import os
torch.save(t.BUILT[-1].state_dict(), os.path.join(sys.argv[1], "rank%s.pt" % os.environ.get("RANK", "0")))
"""


def _script(tmp: Path, manifest: Path, store: Path, cfg: Path, model_cfg: Path) -> Path:
    path = tmp / "run_train.py"
    path.write_text(
        SCRIPT.format(
            tests=str(REPO / "tests"),
            cfg=str(cfg),
            manifest=str(manifest),
            store=str(store),
            model_cfg=str(model_cfg),
        )
    )
    return path


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["OMP_NUM_THREADS"] = "1"
    return env


def _free_port() -> int:
    """A TCP port free right now (the OS picks it), so that parallel runs do not collide."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _assert_same_state(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


def test_train_writes_run_log_and_checkpoint(tmp_path: Path) -> None:
    manifest, store, df = make_split(tmp_path)
    cfg, model_cfg = _configs(tmp_path)
    out = tmp_path / "run"
    path = train(
        "dino_direct", cfg, manifest, store, out, model_config_path=model_cfg, factory=FACTORY
    )
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "complete" and run["variant"] == "dino_direct"
    n_targets = int((df["left_to_object_mm"].notna() | df["right_to_object_mm"].notna()).sum())
    assert run["targets"] == n_targets and run["total_steps"] == 2 * (n_targets // 4)
    assert len(run["inputs"]["train_manifest_sha256"]) == 64 and run["git_commit"]
    assert run["train_config"]["micro_batch"] == 2 and run["accumulation"] == 2
    lines = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
    assert [x["step"] for x in lines] == list(range(1, run["total_steps"] + 1))
    assert {"loss", "field_ade_mm", "lr_backbone", "lr_head", "epoch"} <= set(lines[0])
    assert lines[0]["lr_head"] == pytest.approx(1e-2 / 2)  # warm-up step 1 of 2
    for line in lines:  # what each step measures beside the losses
        assert line["step_time_s"] > 0 and 0.0 <= line["data_wait_share"] <= 1.0
        assert line["samples_per_s"] == pytest.approx(4 / line["step_time_s"])
        assert line["grad_norm"] > 0 and line["peak_memory_bytes"] > 50 * 2**20  # torch alone
    assert run["peak_memory_kind"] == "process_peak_rss"
    payload = load_checkpoint(path)
    assert payload["step"] == run["total_steps"] and payload["variant"] == "dino_direct"
    assert {
        "model",
        "optimizer",
        "scheduler",
        "rng",
        "sampler",
        "train_config",
        "model_config",
        "git_commit",
        "inputs",
    } <= set(payload)
    # the weights changed, and a second run is refused without --resume
    assert not torch.equal(
        payload["model"]["head.1.weight"], _build("dino_direct", {}).state_dict()["head.1.weight"]
    )
    with pytest.raises(KitError, match="--resume"):
        train(
            "dino_direct", cfg, manifest, store, out, model_config_path=model_cfg, factory=FACTORY
        )


@pytest.mark.slow
def test_sigkill_then_resume_ends_with_the_same_weights(tmp_path: Path) -> None:
    manifest, store, _ = make_split(tmp_path)
    cfg, model_cfg = _configs(tmp_path, sleep_s=0.15)
    script = _script(tmp_path, manifest, store, cfg, model_cfg)
    full, killed = tmp_path / "full", tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, str(script), str(killed)], env=_env(), cwd=REPO)
    deadline = time.time() + 60
    while not (killed / "checkpoint.pt").exists():
        assert proc.poll() is None, "training ended before its first checkpoint"
        assert time.time() < deadline
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    run = json.loads((killed / "run.json").read_text())
    step = load_checkpoint(killed / "checkpoint.pt")["step"]
    assert run["status"] == "running" and 0 < step < run["total_steps"]
    subprocess.run(
        [sys.executable, str(script), str(killed), "--resume"], env=_env(), cwd=REPO, check=True
    )
    subprocess.run([sys.executable, str(script), str(full)], env=_env(), cwd=REPO, check=True)
    a = load_checkpoint(full / "checkpoint.pt")
    b = load_checkpoint(killed / "checkpoint.pt")
    assert a["step"] == b["step"] == run["total_steps"]
    _assert_same_state(a["model"], b["model"])
    _assert_same_state(torch.load(full / "rank0.pt"), torch.load(killed / "rank0.pt"))
    log = [json.loads(x)["step"] for x in (killed / "log.jsonl").read_text().splitlines()]
    assert log == list(range(1, run["total_steps"] + 1))


@pytest.mark.slow
def test_torchrun_two_processes_agree(tmp_path: Path) -> None:
    manifest, store, _ = make_split(tmp_path)
    cfg, model_cfg = _configs(tmp_path)
    script = _script(tmp_path, manifest, store, cfg, model_cfg)
    out = tmp_path / "ddp"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--nproc_per_node",
            "2",
            "--master_port",
            str(_free_port()),
            str(script),
            str(out),
        ],
        env=_env(),
        cwd=REPO,
        check=True,
        timeout=120,
    )
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "complete" and run["world_size"] == 2 and run["accumulation"] == 1
    r0, r1 = torch.load(out / "rank0.pt"), torch.load(out / "rank1.pt")
    _assert_same_state(r0, r1)
    _assert_same_state(r0, load_checkpoint(out / "checkpoint.pt")["model"])
    assert len((out / "log.jsonl").read_text().splitlines()) == run["total_steps"]


def _train_kw(
    variant: str, cfg: Path, out: Path, *, manifest: Path, store: Path, model_cfg: Path, **kw: Any
) -> Path:
    """``train`` with the test's manifest, store, model config and factory."""
    return train(
        variant, cfg, manifest, store, out, model_config_path=model_cfg, factory=FACTORY, **kw
    )


def test_bad_input_is_refused(tmp_path: Path) -> None:
    manifest, store, _ = make_split(tmp_path)
    cfg, model_cfg = _configs(tmp_path)
    go = partial(_train_kw, manifest=manifest, store=store, model_cfg=model_cfg)
    with pytest.raises(KitError, match="unknown variant 'dino_indirect'"):
        go("dino_indirect", cfg, tmp_path / "a")
    with pytest.raises(KitError, match="unknown config key 'learning_rate'"):
        go("dino_direct", cfg, tmp_path / "a", overrides={"learning_rate": 1.0})
    bad = tmp_path / "bad.toml"
    bad.write_text(TRAIN_TOML + "epochz = 3\n")
    with pytest.raises(KitError, match="unknown config key 'epochz'"):
        go("dino_direct", bad, tmp_path / "a")
    with pytest.raises(KitError, match="not a multiple of micro_batch"):
        go("dino_direct", cfg, tmp_path / "a", overrides={"micro_batch": 3})
    out = tmp_path / "run"
    go("dino_direct", cfg, out, overrides={"epochs": 1})
    with pytest.raises(KitError, match='variant: "dino_direct" -> "temporal7"'):
        go("temporal7", cfg, out, resume=True, overrides={"epochs": 1})
    with pytest.raises(KitError, match="variant 'dino_direct', not 'temporal7'"):
        go("temporal7", cfg, tmp_path / "b", init_checkpoint=out / "checkpoint.pt")
    with pytest.raises(
        KitError, match=r"made for another request \(train_config.epochs: 1 -> 2\); pass --force"
    ):
        go("dino_direct", cfg, out, resume=True)
    empty = tmp_path / "empty_store"
    empty.mkdir()
    (empty / "store.json").write_text((store / "store.json").read_text())
    with pytest.raises(KitError, match="never extracted"):
        go("dino_direct", cfg, tmp_path / "c", store=empty)


def test_resume_of_a_complete_run_changes_nothing(tmp_path: Path) -> None:
    manifest, store, _ = make_split(tmp_path)
    cfg, model_cfg = _configs(tmp_path)
    out = tmp_path / "run"
    train(
        "dino_direct",
        cfg,
        manifest,
        store,
        out,
        model_config_path=model_cfg,
        factory=FACTORY,
        overrides={"epochs": 1},
    )
    before = load_checkpoint(out / "checkpoint.pt")
    train(
        "dino_direct",
        cfg,
        manifest,
        store,
        out,
        model_config_path=model_cfg,
        factory=FACTORY,
        resume=True,
        overrides={"epochs": 1},
    )
    after = load_checkpoint(out / "checkpoint.pt")
    assert before["step"] == after["step"]
    _assert_same_state(before["model"], after["model"])
    assert np.isfinite(
        [json.loads(x)["loss"] for x in (out / "log.jsonl").read_text().splitlines()]
    ).all()


def test_predict_rotates_to_world_for_every_row_without_labels(tmp_path: Path) -> None:
    from show3d_kit.data.schema import read_manifest, write_manifest
    from show3d_kit.datasets.field_dataset import FieldDataset
    from show3d_kit.submission.predfile import read_predictions

    manifest, store, df = make_split(tmp_path)
    cfg, model_cfg = _configs(tmp_path)
    ck = train(
        "dino_direct",
        cfg,
        manifest,
        store,
        tmp_path / "run",
        model_config_path=model_cfg,
        factory=FACTORY,
        overrides={"epochs": 1},
    )
    raw = read_manifest(manifest)
    for hand in ("left", "right"):
        raw[f"{hand}_to_object_mm"] = None
    unlabelled = tmp_path / "test_raw.parquet"
    write_manifest(raw, unlabelled, "raw", view_rule="headset0")
    out = predict(
        ck, unlabelled, store, tmp_path / "p.npz", factory=FACTORY, progress=False, batch_size=5
    )
    preds = read_predictions(out)
    assert list(preds.sample_ids) == list(df["sample_id"])
    assert preds.left_predicted.all() and preds.right_predicted.all()
    assert preds.metadata["variant"] == "dino_direct" and preds.metadata["frame"] == "world"
    assert len(preds.metadata["checkpoint_sha256"]) == 64 and preds.metadata["units"] == "mm"
    # the world field is R_world_from_cam0 @ the model's camera-0 field
    model = BUILT[-1]
    ds = FieldDataset(
        read_manifest(unlabelled), store, window=1, input_size_px=(16, 20), targets_only=False
    )
    batch = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
    with torch.no_grad():
        cam0 = model(batch)["field_cam0_mm"].double()
    R0 = np.stack([np.asarray(t).reshape(4, 4)[:3, :3] for t in df["cam0_T_world_from_cam_mm"]])
    want = np.einsum("nij,nhkj->nhki", R0, cam0.numpy())
    np.testing.assert_allclose(preds.left_to_object_mm, want[:, 0], atol=1e-3)
    np.testing.assert_allclose(preds.right_to_object_mm, want[:, 1], atol=1e-3)
    with pytest.raises(KitError, match="variant 'dino_direct', not 'temporal7'"):
        predict(
            ck,
            unlabelled,
            store,
            tmp_path / "q.npz",
            factory=FACTORY,
            variant="temporal7",
            progress=False,
        )
    # an expert for one object alias takes that alias's rows
    experts = tmp_path / "experts"
    experts.mkdir()
    ck2 = train(
        "dino_direct",
        cfg,
        manifest,
        store,
        tmp_path / "run2",
        model_config_path=model_cfg,
        factory=FACTORY,
        init_checkpoint=ck,  # an expert is fine-tuned from the main checkpoint (predict checks it)
        overrides={"epochs": 1, "seed": 5},
    )
    (experts / "obj1.pt").write_bytes(ck2.read_bytes())
    mixed = read_predictions(
        predict(
            ck,
            unlabelled,
            store,
            tmp_path / "e.npz",
            experts=experts,
            factory=FACTORY,
            progress=False,
        )
    )
    is1 = (df["object_alias"] == "obj1").to_numpy()
    # Same model, other batch composition: equal up to float32 rounding (1e-6 mm seen here),
    # while the expert's rows differ by far more than that.
    np.testing.assert_allclose(
        mixed.left_to_object_mm[~is1], preds.left_to_object_mm[~is1], rtol=0, atol=1e-4
    )
    assert not np.allclose(mixed.left_to_object_mm[is1], preds.left_to_object_mm[is1], atol=1e-2)


def _cli(*args: str):
    from click.testing import CliRunner

    from show3d_kit.cli.main import cli

    return CliRunner().invoke(cli, list(args))


def test_cli_real_models_and_bad_input(tmp_path: Path) -> None:
    """`show3d-kit train` / `predict` on the real registry (tiny smoke configs, two steps), and its refusals."""
    from show3d_kit.submission.predfile import read_predictions

    manifest, store, _ = make_split(tmp_path)
    common = ["--config", str(REPO / "pipelines/train/smoke.toml")]
    common += ["--train", str(manifest), "--store", str(store)]

    def train(variant: str, out: str, *sets: str, resume: bool = False) -> list[str]:
        args = ["train", "--variant", variant, *common, "--out", str(tmp_path / out)]
        return args + (["--resume"] if resume else []) + [a for kv in sets for a in ("--set", kv)]

    def predict(out: str, *extra: str, store_dir: Path = store) -> list[str]:
        args = ["predict", "--checkpoint", str(ck), "--manifest", str(manifest)]
        return args + ["--store", str(store_dir), "--out", str(tmp_path / out), *extra]

    two_steps = ("max_steps=2", "global_batch=4", "micro_batch=2")
    res = _cli(*train("dino_direct", "run", *two_steps), "--workers", "0")
    assert res.exit_code == 0, res.output
    ck = tmp_path / "run" / "checkpoint.pt"
    res = _cli(*predict("p.npz", "--allow-incomplete"))  # the run stopped at max_steps = 2
    assert res.exit_code == 0, res.output
    assert read_predictions(tmp_path / "p.npz").metadata["variant"] == "dino_direct"
    bad = [
        (train("dino_indirect", "x"), "unknown variant"),
        (predict("q.npz"), "checkpoint of an unfinished run (step 2 of"),
        (
            train(
                "dino_direct", "run", "max_steps=2", "global_batch=8", "micro_batch=2", resume=True
            ),
            "train_config.global_batch: 4 -> 8",
        ),
        (train("dino_direct", "x", "lr=1"), "unknown config key 'lr'"),
        (train("temporal7", "run", *two_steps, resume=True), "not 'temporal7'"),
        (predict("q.npz", "--variant", "full_jssr"), "not 'full_jssr'"),
        (predict("q.npz", "--allow-incomplete", store_dir=tmp_path), "not a frame store"),
    ]
    for args, message in bad:
        res = _cli(*args)
        assert res.exit_code == 2, (args, res.output)
        assert (
            message in res.output and res.output.count("\n") == 1 and "Traceback" not in res.output
        )


def test_train_all_writes_the_table_and_resumes(tmp_path: Path) -> None:
    from show3d_kit.data.schema import read_manifest, write_manifest
    from show3d_kit.experiments.ablation import train_all as train_all_request
    from show3d_kit.training.requests import TrainAllRequest

    def train_all(*args: Any, **kw: Any) -> Path:
        return train_all_request(TrainAllRequest(*args, **kw))

    manifest, store, _ = make_split(tmp_path)
    eval_manifest = tmp_path / "eval.parquet"
    write_manifest(read_manifest(manifest).iloc[::2], eval_manifest, "eval", view_rule="headset0")
    over = {"epochs": 1, "global_batch": 4, "micro_batch": 4, "workers": 0, "progress": False}
    variants = ("dino_direct", "twoview_endpoints")
    import importlib.util

    board = tmp_path / "tb" if importlib.util.find_spec("tensorboard") else None
    md = train_all(
        manifest,
        eval_manifest,
        store,
        tmp_path / "results",
        variants=variants,
        overrides=over,
        progress=False,
        tensorboard_root=board,
    )
    text = md.read_text()
    if board is not None:  # one TensorBoard folder per run, side by side under the root
        assert sorted(p.name for p in board.iterdir()) == sorted(variants)
        assert all(any(p.glob("events.out.tfevents.*")) for p in board.iterdir())
    for name in (
        "Zeros (reference)",
        "Training mean (reference)",
        "DINO-Direct",
        "+ Two-view Endpoints",
    ):
        assert f"| {name} |" in text
    # the caption names the commit, date and machine; ablation.json records the machine
    from show3d_kit.machine import cpu_model

    assert "Commit " in text.splitlines()[0] and f"machine: {cpu_model()}" in text
    assert (
        "cpu_model" in json.loads((tmp_path / "results" / "ablation.json").read_text())["machine"]
    )
    lines = (tmp_path / "results" / "ablation.csv").read_text().splitlines()
    assert lines[0].startswith("method,key,left_ade_mm,right_ade_mm,mean_ade_mm,acc10_percent")
    assert [x.split(",")[1] for x in lines[1:]] == ["zeros", "train_mean", *variants]
    for line in lines[1:]:
        left, right, mean, acc = (float(v) for v in line.split(",")[2:6])
        assert mean == pytest.approx((left + right) / 2) and 0.0 <= acc <= 100.0
    # step-wise columns: each row against the row above (compare), none for the first row
    import csv

    table = list(csv.DictReader(lines))
    assert table[0]["step_delta_mean_ade_mm"] == ""
    for above, row in zip(table, table[1:]):
        delta = float(row["step_delta_mean_ade_mm"])
        assert delta == pytest.approx(
            float(row["mean_ade_mm"]) - float(above["mean_ade_mm"]), abs=1e-6
        )
        assert float(row["step_ci95_low_mm"]) <= delta <= float(row["step_ci95_high_mm"])
    assert "ΔADE vs row above" in text
    ck = tmp_path / "results" / "runs" / "dino_direct" / "checkpoint.pt"
    stamp = ck.stat().st_mtime_ns
    train_all(
        manifest,
        eval_manifest,
        store,
        tmp_path / "results",
        variants=variants,
        overrides=over,
        progress=False,
    )
    assert ck.stat().st_mtime_ns == stamp  # complete runs are not trained again
    pred = tmp_path / "results" / "predictions" / "dino_direct.npz"
    pred_stamp = pred.stat().st_mtime_ns
    # a request with other settings is refused with the difference, and redone with force
    with pytest.raises(KitError, match=r"train_config.lr_head: .*; pass --force"):
        train_all(
            manifest, eval_manifest, store, tmp_path / "results", variants=variants,
            overrides=dict(over, lr_head=1e-5), progress=False,
        )  # fmt: skip
    assert ck.stat().st_mtime_ns == stamp
    train_all(
        manifest, eval_manifest, store, tmp_path / "results", variants=("dino_direct",),
        overrides=dict(over, lr_head=1e-5), progress=False, force=True,
    )  # fmt: skip
    run = json.loads((ck.parent / "run.json").read_text())
    assert run["provenance"]["train_config"]["lr_head"] == 1e-5 and run["status"] == "complete"
    assert run["provenance"]["scale"] == "smoke"
    assert pred.stat().st_mtime_ns != pred_stamp  # the prediction of the old checkpoint is redone


def test_a_run_is_reused_only_for_its_own_request(tmp_path: Path) -> None:
    """Scale, configs, manifest and store settings are compared; a difference is one line, --force redoes."""
    from show3d_kit.training.staleness import differences

    manifest, store, _ = make_split(tmp_path)
    cfg, model_cfg = _configs(tmp_path)
    out = tmp_path / "run"
    kw = dict(model_config_path=model_cfg, factory=FACTORY, overrides={"epochs": 1})
    ck = train("dino_direct", cfg, manifest, store, out, scale="smoke", **kw)
    stamp = ck.stat().st_mtime_ns
    run_json = (out / "run.json").read_text()
    # the same request: reused without a write (run.json untouched too)
    train("dino_direct", cfg, manifest, store, out, scale="smoke", resume=True, **kw)
    assert ck.stat().st_mtime_ns == stamp and (out / "run.json").read_text() == run_json
    with pytest.raises(KitError, match='scale: "smoke" -> "full"') as err:
        train("dino_direct", cfg, manifest, store, out, scale="full", resume=True, **kw)
    assert "\n" not in str(err.value)
    model2 = tmp_path / "model2.toml"
    model2.write_text("window = 1\ndropout = 0.0\n")
    with pytest.raises(KitError, match="model_config.dropout"):
        train(
            "dino_direct",
            cfg,
            manifest,
            store,
            out,
            resume=True,
            **dict(kw, model_config_path=model2),
        )
    # a replaced checkpoint is not the complete run's any more
    other = train(
        "dino_direct",
        cfg,
        manifest,
        store,
        tmp_path / "other",
        **dict(kw, overrides={"epochs": 1, "seed": 3}),
    )
    ck.write_bytes(other.read_bytes())
    with pytest.raises(KitError, match="replaced since the run finished"):
        train("dino_direct", cfg, manifest, store, out, resume=True, **kw)
    # --force redoes it from scratch
    train("dino_direct", cfg, manifest, store, out, scale="full", resume=True, force=True, **kw)
    assert json.loads((out / "run.json").read_text())["provenance"]["scale"] == "full"
    # store settings and manifest hashes are part of the provenance
    recorded = json.loads((out / "run.json").read_text())["provenance"]
    assert recorded["store_settings"] == json.loads((store / "store.json").read_text())
    changed = dict(recorded, store_settings=dict(recorded["store_settings"], width_px=999))
    assert differences(recorded, changed) == [
        f"store_settings.width_px: {recorded['store_settings']['width_px']} -> 999"
    ]
    assert differences(recorded, dict(recorded, scale=None)) == []  # no scale asked: not compared


def test_step_timings_split_model_time_from_data_wait(tmp_path: Path) -> None:
    """A model that sleeps 30 ms per micro-batch: each step takes at least the two sleeps of its
    micro-batches, nearly all of it outside the loader; the gradient norm is measured also
    where nothing is clipped (grad_clip_norm = 0)."""
    manifest, store, _ = make_split(tmp_path)
    cfg, model_cfg = _configs(tmp_path, sleep_s=0.03)
    out = tmp_path / "run"
    over = {"epochs": 1, "max_steps": 3, "grad_clip_norm": 0.0, "checkpoint_every_steps": 100}
    train("dino_direct", cfg, manifest, store, out, model_config_path=model_cfg, factory=FACTORY,
          overrides=over)  # fmt: skip
    lines = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
    assert len(lines) == 3
    for line in lines:
        assert line["step_time_s"] >= 2 * 0.03 and line["data_wait_share"] < 0.5
        assert line["data_wait_s"] == pytest.approx(line["data_wait_share"] * line["step_time_s"])
        assert math.isfinite(line["grad_norm"]) and line["grad_norm"] > 0


def test_tensorboard_gets_every_logged_number(tmp_path: Path) -> None:
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    manifest, store, _ = make_split(tmp_path)
    cfg, model_cfg = _configs(tmp_path)
    board = tmp_path / "tb" / "dino_direct"
    train("dino_direct", cfg, manifest, store, tmp_path / "run", model_config_path=model_cfg,
          factory=FACTORY, overrides={"epochs": 1}, tensorboard_dir=board)  # fmt: skip
    lines = [json.loads(x) for x in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    events = EventAccumulator(str(board))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"loss/loss", "loss/field_ade_mm", "lr/head", "lr/backbone", "train/grad_norm"} <= tags
    assert {"speed/samples_per_s", "speed/data_wait_share", "memory/peak_bytes"} <= tags
    got = [(e.step, e.value) for e in events.Scalars("loss/loss")]
    assert got == [(x["step"], pytest.approx(x["loss"], rel=1e-6)) for x in lines]


def test_the_loop_syncs_once_per_optimizer_step(tmp_path: Path, monkeypatch) -> None:
    """Loss parts stay on the device: no float()/item() in the loop, one tolist() per step
    (calls made by the loop's own code, training/loop.py and flip.py; the optimizer's
    step counters are host tensors)."""
    manifest, store, _ = make_split(tmp_path)
    cfg, model_cfg = _configs(tmp_path)
    calls = {"__float__": 0, "item": 0, "tolist": 0}
    ours = (os.path.join("training", "loop.py"), os.path.join("training", "flip.py"))
    for name in calls:
        original = getattr(torch.Tensor, name)

        def counted(self, *a, _name=name, _original=original, **k):
            if sys._getframe(1).f_code.co_filename.endswith(ours):
                calls[_name] += 1
            return _original(self, *a, **k)

        monkeypatch.setattr(torch.Tensor, name, counted)
    out = tmp_path / "run"
    train("dino_direct", cfg, manifest, store, out, model_config_path=model_cfg, factory=FACTORY)
    monkeypatch.undo()
    steps = json.loads((out / "run.json").read_text())["total_steps"]
    assert steps > 2 and calls == {"__float__": 0, "item": 0, "tolist": steps}, calls
