"""``show3d-kit rehearse`` (``make rehearse-full``): the whole full-scale path, on this CPU,
before a GPU is rented.

On a small mirror at the official resolution (``pipelines/synth_rehearse.toml``:
1024 x 1280 portrait, two training recordings and one test recording), each stage
runs as the user would run it, one ``show3d-kit`` process each:

synth -> random-init weights files of the real encoders -> ingest (train, test) ->
extract at the full-scale store settings (``pipelines/store.toml``, the Makefile's
``SCALE=full``) -> train each of the five variants with its
full configs (``pipelines/variants/<V>.full.toml`` + ``pipelines/train/full_1gpu.toml``;
DINOv3 ViT-B/16 at 512x512, window 7 where the row has it) changed only by ``--set``:
micro-batch 1, the global batch (``--global-batch``), 2 optimizer steps, CPU, no loader
workers, the weights file -> predict the test frames with each -> fine-tune one
expert of system A for 1 step -> predict A with its expert -> 50/50 ensemble with
system B -> package -> validate.

Each stage's wall time and peak resident memory (``os.wait4``'s ``ru_maxrss`` of its
process) are printed and written to ``RUN/rehearse.json`` and ``RUN/rehearse.md``; logs
go to ``RUN/logs/<stage>.log``. The rehearsal passes (exit 0) only if every stage does;
it stops at the first failure (exit 1, naming the stage and its log). ``--resume``
skips the stages a previous rehearsal in RUN finished. ``--shrink`` narrows and
flattens the encoders (width and depth only; tests/test_full_path.py).
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import show3d_kit
from show3d_kit.constants import ABLATION_VARIANTS
from show3d_kit.data.store_settings import load_store_settings
from show3d_kit.resources import pipelines_dir, source_checkout

#: The mirror's settings (in :func:`pipelines_dir`) unless ``synth_config`` names others.
SYNTH_CONFIG_NAME = "synth_rehearse.toml"
#: The two systems of the ensemble (the Makefile's SYSTEM_A, SYSTEM_B).
SYSTEM_A, SYSTEM_B = "full_jssr", "twoview_endpoints"
TRAIN_STEPS = 2
FINETUNE_STEPS = 1
#: Width and depth of the encoders and heads under ``--shrink`` (nothing else changes).
SHRINK: dict[str, int] = {
    "backbone_embed_dim": 64,
    "backbone_depth": 1,
    "backbone_num_heads": 2,
    "embed_dim": 32,
    "decoder_heads": 4,
    "decoder_layers": 1,
    "temporal_layers": 1,
    "mlp_hidden": 32,
}
WEIGHTS_FILES = {
    "vit": "dinov3_vitb16_random_init.safetensors",
    "resnet": "resnet50_random_init.safetensors",
}


@dataclass
class StageResult:
    name: str
    seconds: float
    max_rss_bytes: int
    returncode: int
    log: str


def _kit(*args: str) -> list[str]:
    return [sys.executable, "-m", "show3d_kit.cli.main", *args]


def _shrink_sets(variant: str, shrink: bool) -> list[str]:
    if not shrink or variant == "official_resnet50":  # ResNet-50: no width/depth keys; cheap at 224
        return []
    return [f"--set=model.{k}={v}" for k, v in SHRINK.items()]


def _weights(run: Path, variant: str) -> Path:
    kind = "resnet" if variant == "official_resnet50" else "vit"
    return run / "weights" / WEIGHTS_FILES[kind]


def _cpu_sets(global_batch: int, steps: int) -> list[str]:
    return [
        "--set=micro_batch=1",
        f"--set=global_batch={global_batch}",
        f"--set=max_steps={steps}",
        "--set=workers=0",
        "--set=device=cpu",
        "--set=checkpoint_every_steps=1000",
    ]


def stages(
    run: Path,
    *,
    global_batch: int,
    shrink: bool,
    synth_config: Path | None = None,
    mirror: Path | None = None,
) -> list[tuple[str, list[str]]]:
    """``(name, argv)`` of every stage, in order (no synth stage with an existing ``mirror``)."""
    pipelines = pipelines_dir()
    synth_config = synth_config or pipelines / SYNTH_CONFIG_NAME
    store_args = load_store_settings("full").extract_args()
    given = mirror is not None
    mirror, store = (mirror or run / "mirror"), run / "store"
    raw, test_raw = run / "raw.parquet", run / "test.parquet"
    out: list[tuple[str, list[str]]] = [
        ("synth", _kit("synth", "--out", str(mirror), "--config", str(synth_config), "--force", "--workers", "1")),
        ("weights", _kit("rehearse", "--run", str(run), "--make-weights", *(["--shrink"] if shrink else []))),
        ("ingest", _kit("ingest", "--root", str(mirror), "--manifest", str(mirror / "train_manifest.jsonl"), "--fps", "10", "--out", str(raw))),
        ("ingest-test", _kit("ingest", "--root", str(mirror), "--manifest", str(mirror / "test_manifest.jsonl"), "--out", str(test_raw))),
        ("extract", _kit("extract", "--manifest", str(raw), "--out", str(store), *store_args, "--workers", "1")),
        ("extract-test", _kit("extract", "--manifest", str(test_raw), "--out", str(store), *store_args, "--workers", "1")),
    ]  # fmt: skip
    if given:
        out = out[1:]
    for v in ABLATION_VARIANTS:
        train = _kit(
            "train", "--variant", v,
            "--config", str(pipelines / "train" / "full_1gpu.toml"),
            "--model-config", str(pipelines / "variants" / f"{v}.full.toml"),
            "--train", str(raw), "--store", str(store), "--out", str(run / "runs" / v),
            *_cpu_sets(global_batch, TRAIN_STEPS),
            "--backbone-weights", str(_weights(run, v)),
            *_shrink_sets(v, shrink),
        )  # fmt: skip
        out.append((f"train {v}", train))
    for v in ABLATION_VARIANTS:
        out.append((f"predict {v}", _predict(run, v, test_raw, store)))
    a_experts = run / "experts" / SYSTEM_A
    out += [
        ("finetune", _kit(
            "finetune", "--base", str(run / "runs" / SYSTEM_A / "checkpoint.pt"), "--object", "mug",
            "--train", str(raw), "--store", str(store), "--out", str(a_experts / "mug"),
            "--config", str(pipelines / "train" / "finetune_full.toml"),
            *_cpu_sets(global_batch, FINETUNE_STEPS),
        )),
        (f"predict {SYSTEM_A}+experts", _predict(run, SYSTEM_A, test_raw, store, experts=a_experts)),
        ("ensemble", _kit(
            "ensemble", str(run / "predictions" / f"{SYSTEM_A}_experts.npz"),
            str(run / "predictions" / f"{SYSTEM_B}.npz"), "--input-weights", "0.5,0.5",
            "--out", str(run / "predictions" / "ensemble.npz"),
        )),
        ("package", _kit(
            "package", str(run / "predictions" / "ensemble.npz"),
            "--manifest", str(mirror / "test_manifest.jsonl"), "--out", str(run / "submission.zip"),
            "--view-mode", "multi-view", "--no-external-data", "--force",
        )),
        ("validate", _kit("validate", str(run / "submission.zip"), "--manifest", str(mirror / "test_manifest.jsonl"))),
    ]  # fmt: skip
    return out


def _predict(
    run: Path, variant: str, manifest: Path, store: Path, experts: Path | None = None
) -> list[str]:
    name = f"{variant}_experts" if experts else variant
    argv = _kit(
        "predict", "--checkpoint", str(run / "runs" / variant / "checkpoint.pt"),
        "--manifest", str(manifest), "--store", str(store),
        "--out", str(run / "predictions" / f"{name}.npz"),
        "--batch-size", "1", "--workers", "0", "--device", "cpu",
        "--allow-incomplete",  # the runs stop after 2 of their steps
    )  # fmt: skip
    return argv + (["--experts", str(experts)] if experts else [])


def run_stage(name: str, argv: list[str], log: Path) -> StageResult:
    """Run one stage as its own process (importing this copy of the kit); its wall time and
    peak resident memory."""
    import subprocess

    log.parent.mkdir(parents=True, exist_ok=True)
    kit_parent = str(Path(show3d_kit.__file__).resolve().parents[1])
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join(filter(None, [kit_parent, os.environ.get("PYTHONPATH")])),
    )
    started = time.perf_counter()
    with open(log, "w", encoding="utf-8") as f:
        f.write(" ".join(argv) + "\n")
        f.flush()
        cwd = source_checkout() or Path.cwd()
        proc = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, env=env, cwd=cwd)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    return StageResult(
        name, time.perf_counter() - started, usage.ru_maxrss * 1024, proc.returncode, str(log)
    )


def make_weights(run: Path, shrink: bool) -> None:
    """Random-init checkpoint files of the real encoders (timm layout), as a user's download would be."""
    import timm
    import torch
    from safetensors.torch import save_file

    torch.manual_seed(0)
    folder = run / "weights"
    folder.mkdir(parents=True, exist_ok=True)
    extra = (
        {k[len("backbone_") :]: v for k, v in SHRINK.items() if k.startswith("backbone_")}
        if shrink
        else {}
    )
    vit = timm.create_model(
        "vit_base_patch16_dinov3",
        pretrained=False,
        num_classes=0,
        dynamic_img_size=True,
        img_size=(512, 512),
        **extra,
    )
    resnet = timm.create_model("resnet50", pretrained=False, num_classes=0, global_pool="")
    for kind, model in (("vit", vit), ("resnet", resnet)):
        state = {k: v.contiguous() for k, v in model.state_dict().items()}
        save_file(state, str(folder / WEIGHTS_FILES[kind]))
        print(
            f"{folder / WEIGHTS_FILES[kind]}: {len(state)} tensors, {sum(v.numel() for v in state.values()):,} values"
        )


def _table(results: list[StageResult]) -> list[str]:
    lines = ["| stage | wall s | peak RSS GiB | exit |", "|---|---|---|---|"]
    for r in results:
        lines.append(
            f"| {r.name} | {r.seconds:,.1f} | {r.max_rss_bytes / 2**30:.2f} | {r.returncode} |"
        )
    total = sum(r.seconds for r in results)
    peak = max((r.max_rss_bytes for r in results), default=0)
    lines.append(f"| total | {total:,.1f} | {peak / 2**30:.2f} (max) | |")
    return lines


def rehearse(
    run: Path,
    *,
    global_batch: int,
    shrink: bool,
    resume: bool,
    synth_config: Path | None = None,
    mirror: Path | None = None,
) -> int:
    """Run every stage; 0 when all succeed, 1 at the first failure."""
    from show3d_kit.atomic import write_json, write_text_atomic

    record = run / "rehearse.json"
    done: dict[str, dict] = {}
    if resume and record.is_file():
        done = {
            r["name"]: r for r in json.loads(record.read_text())["stages"] if r["returncode"] == 0
        }
    results: list[StageResult] = []
    settings = {
        "global_batch": global_batch,
        "micro_batch": 1,
        "train_steps": TRAIN_STEPS,
        "shrink": shrink,
        "synth_config": str(synth_config or pipelines_dir() / SYNTH_CONFIG_NAME),
        "mirror": str(mirror) if mirror else "synthesized into RUN/mirror",
    }
    run.mkdir(parents=True, exist_ok=True)
    status = 0
    for name, argv in stages(
        run, global_batch=global_batch, shrink=shrink, synth_config=synth_config, mirror=mirror
    ):
        if name in done:
            results.append(StageResult(**done[name]))
            continue
        print(f"[rehearse] {name} ...", flush=True)
        result = run_stage(
            name, argv, run / "logs" / f"{name.replace(' ', '_').replace('+', '_')}.log"
        )
        results.append(result)
        print(
            f"[rehearse] {name}: {result.seconds:,.1f} s, peak RSS {result.max_rss_bytes / 2**30:.2f} GiB, exit {result.returncode}",
            flush=True,
        )
        write_json(record, {"settings": settings, "stages": [asdict(r) for r in results]}, indent=1)
        if result.returncode != 0:
            print(f"[rehearse] FAILED at {name}: see {result.log}", file=sys.stderr)
            status = 1
            break
    table = _table(results)
    write_text_atomic(run / "rehearse.md", "\n".join(table) + "\n")
    print("\n".join(table))
    if status == 0:
        print(f"[rehearse] every stage passed; {run / 'submission.zip'} validated")
    return status
