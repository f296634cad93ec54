"""The kit's trainer against the official starter kit's, on the identical model and the same frames.

Usage: python benchmarks/bench_vs_official_train.py --official DIR [--work WORK]
           [--image-size 64] [--batch 16] [--steps 12] [--threads 1] [--workers 1] [--rounds 3]

The model: the official baseline (ResNet-50, global average pool, MLP 512-512 with
dropout 0.5, 126 outputs), the kit's ``official_resnet50`` row
(``pipelines/variants/official_resnet50.science.toml``: ResNet-50, random init); both
from random initialisation (no ImageNet weights can be downloaded here; the official
trainer's ``pretrained=True`` is turned off, see below).

The data: WORK is a work folder of ``make demo`` (``mirror/``, ``store/``,
``split/train.parquet``, ``split/eval.parquet``); without ``--work`` the kit's
synthetic default is made under ``--cache`` (``show3d-kit synth``, ``ingest --fps 30``,
``extract``, ``clean``, ``split``, as the Makefile does). The training frames are the
train manifest's target rows (the rows the kit trains on); their headset0 frames are
exported from the kit's store, as PNG (the same pixels the kit reads), in the layout
``show3d.extract_images --save-labels`` writes and the official trainer reads:
``FRAMES/<subject>/<scene>/headset0/<frame:06d>.png``, ``FRAMES/index.jsonl`` and
``FRAMES/labels.jsonl`` (world-frame fields); its ``--root`` is the mirror (the
official dataset reads ``camera_calibration/headset0.json`` there). The eval
manifest's frames go to a second such folder for the official predictor.

Each round runs, as whole processes in turn (interleaved, the same load for both):

- the official trainer, ``show3d.interaction_field.baseline.train`` with ``DIR`` on
  the PYTHONPATH of that process only, through a small runner script that patches
  what stops it on this machine, nothing of its step: ``torch.device("cuda")`` is
  the CPU, ``InterFieldModel(pretrained=True)`` is ``pretrained=False``, its
  hard-coded ``ALL_SUBJECTS`` are the manifest's subjects (``--val-subjects`` given
  empty: every subject trains), and its DataLoader stops after ``--steps`` batches
  (one epoch: a constant learning rate) and notes when each step ended;
- the kit's ``show3d-kit train --variant official_resnet50`` with a train config of
  the same settings (AdamW, lr 1e-4 for every parameter, weight decay 1e-4, a
  constant schedule, no gradient clipping, batch ``--batch``, ``max_steps``).

Same image size (``--image-size`` square, both resize with INTER_AREA), batch, steps,
DataLoader workers and threads (``OMP_NUM_THREADS``/``MKL_NUM_THREADS``). Each keeps
its own augmentation (official: photometric, on float images in the workers; kit:
the paired flip, probability 0.5). Printed per trainer, medians over the rounds:
samples/s over steps 2..N (step 1 holds the warm-up), time from the process's start
to the end of step 1 (official: the runner's clock; kit: the first line of its
``log.jsonl``, polled every 10 ms), and peak RSS (``os.wait4``: the largest process
of its tree, the trainer or a worker); then each as kit / official. Untimed, after
the last round: both models of that round predict the eval frames (official: its
``predict_frames_dir``, world frame by its rotation; kit: ``show3d-kit predict``)
and the kit's ``evaluate`` scores both on the eval manifest's labels.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from show3d_kit.constants import HANDS, VIEWS
from show3d_kit.data.frame_store import FrameStore
from show3d_kit.data.schema import label_column, read_manifest, stack_column

REPO = Path(__file__).resolve().parents[1]
MODEL_CONFIG = REPO / "pipelines" / "variants" / "official_resnet50.science.toml"
FIELDS = {"left": "left_to_object", "right": "right_to_object"}

#: Runs the official trainer in its own process (DIR on its PYTHONPATH); argv: steps,
#: subjects (comma-separated), the file to write the step times to, then train.py's own.
OFFICIAL_RUNNER = r"""
import json, sys, time, types
import torch
from torch.utils.data import DataLoader
import show3d.interaction_field.baseline.train as T
from show3d.interaction_field.baseline.model import InterFieldModel

steps, subjects, times_path = int(sys.argv[1]), sys.argv[2].split(","), sys.argv[3]
STEP_ENDS = []


class CpuTorch(types.ModuleType):
    # train.py asks for torch.device("cuda"): the CPU here; everything else is torch.
    def __getattr__(self, name):
        return getattr(torch, name)

    @staticmethod
    def device(*args, **kwargs):
        return torch.device("cpu")


class StepsLoader(DataLoader):
    # The first `steps` batches (the loader restarted if an epoch is shorter); the time
    # each step ended (when the loop asks for the next batch, and after the last).
    def __iter__(self):
        it = super().__iter__()
        for i in range(steps):
            if i:
                STEP_ENDS.append(time.time())
            try:
                batch = next(it)
            except StopIteration:
                it = super().__iter__()
                batch = next(it)
            yield batch
        STEP_ENDS.append(time.time())

    def __len__(self):
        return steps


T.torch = CpuTorch("torch")
def random_init_model(*args, pretrained=True, **kwargs):
    return InterFieldModel(*args, pretrained=False, **kwargs)  # no weights to download here


T.InterFieldModel = random_init_model
T.ALL_SUBJECTS = subjects
T.DataLoader = StepsLoader
sys.argv = ["train", *sys.argv[4:]]
T.main()
json.dump(STEP_ENDS, open(times_path, "w"))
"""

#: The official predictor over an exported frames folder, one process, untimed;
#: argv: checkpoint, frames folder, mirror, image size, predictions.jsonl.
OFFICIAL_PREDICT = r"""
import sys
import torch
from show3d.interaction_field import write_submission_jsonl
from show3d.interaction_field.baseline.predict import load_model, predict_frames_dir

ckpt, frames, root, size, out = sys.argv[1:6]
model = load_model(ckpt, torch.device("cpu"))
records = predict_frames_dir(model, frames, root, None, torch.device("cpu"),
                             image_size=int(size), batch_size=64, workers=0)
write_submission_jsonl(out, records)
"""


def kit(*args: str) -> list[str]:
    return [sys.executable, "-m", "show3d_kit.cli.main", "-q", *args]


def make_default(cache: Path) -> Path:
    """The kit's synthetic default under ``cache`` (made once): mirror, store, split."""
    steps = [
        ("mirror/train_manifest.jsonl", ["synth", "--out", "mirror", "--workers", "2"]),
        (
            "raw.parquet",
            [
                "ingest",
                "--root",
                "mirror",
                "--manifest",
                "mirror/train_manifest.jsonl",
                "--fps",
                "30",
                "--meshes",
                "mirror/objects",
                "--view-rule",
                "headset0",
                "--out",
                "raw.parquet",
            ],
        ),  # fmt: skip
        ("store/store.json", ["extract", "--manifest", "raw.parquet", "--out", "store"]),
        (
            "clean.parquet",
            [
                "clean",
                "raw.parquet",
                "--out",
                "clean.parquet",
                "--out-rejected",
                "rejected.parquet",
            ],
        ),
        ("split/train.parquet", ["split", "clean.parquet", "--out", "split"]),
    ]
    cache.mkdir(parents=True, exist_ok=True)
    for done, args in steps:
        if not (cache / done).exists():
            print(f"making {cache / done}: show3d-kit {' '.join(args)}", flush=True)
            subprocess.run(kit(*args), cwd=cache, check=True)
    return cache


def target_rows(df):
    """The rows the kit trains on: at least one hand's label (FieldDataset, targets_only)."""
    keep = np.zeros(len(df), dtype=bool)
    for hand in HANDS:
        keep |= df[label_column(hand)].notna().to_numpy()
    return df[keep].reset_index(drop=True)


def export_frames(df, store: FrameStore, out: Path, labels: bool) -> list[str]:
    """``df``'s headset0 frames from the kit's store as the official extractor lays them out;
    returns the subjects."""
    out.mkdir(parents=True, exist_ok=True)
    index, label_rows = [], []
    fields = {h: stack_column(df, label_column(h)) for h in HANDS}
    for i, row in enumerate(df.itertuples()):
        subject, scene, frame = str(row.subject_id), str(row.scene_id), int(row.frame_index)
        rel = f"{subject}/{scene}/{VIEWS[0]}/{frame:06d}.png"
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(out / rel), store.get(subject, scene, VIEWS[0], frame))
        sample = {"sample_id": row.sample_id, "subject_id": subject, "scene_id": scene}
        index.append({**sample, "frame_index": frame, "view": VIEWS[0], "image": rel})
        label = {"sample_id": row.sample_id}
        for h in HANDS:
            values, present = fields[h]
            label[FIELDS[h]] = values[i].tolist() if present[i] else None
        label_rows.append(label)
    (out / "index.jsonl").write_text("".join(json.dumps(r) + "\n" for r in index))
    if labels:
        (out / "labels.jsonl").write_text("".join(json.dumps(r) + "\n" for r in label_rows))
    return sorted({r["subject_id"] for r in index})


def train_config(path: Path, args: argparse.Namespace) -> None:
    path.write_text(
        f"epochs = 1000\nglobal_batch = {args.batch}\nmicro_batch = {args.batch}\n"
        f"lr_backbone = {args.lr}\nlr_head = {args.lr}\nweight_decay = {args.weight_decay}\n"
        'schedule = "constant"\nwarmup_steps = 0\ngrad_clip_norm = 0.0\nflip_probability = 0.5\n'
        f"seed = 0\ncheckpoint_every_steps = {args.steps}\nworkers = {args.workers}\n"
        f'device = "cpu"\nbf16 = false\nmax_steps = {args.steps}\nprogress = false\n'
    )


def run_timed(cmd: list[str], env: dict[str, str], first_line: Path | None) -> dict[str, float]:
    """Run ``cmd``; its wall seconds, peak RSS (GiB, os.wait4) and, with ``first_line``, when
    that file first held a line (seconds after the start)."""
    seen: dict[str, float] = {}
    stop = threading.Event()
    start = time.time()

    def poll() -> None:
        while not stop.is_set():
            if first_line is not None and first_line.is_file() and first_line.stat().st_size:
                seen["first"] = time.time() - start
                return
            time.sleep(0.01)

    watcher = threading.Thread(target=poll, daemon=True)
    watcher.start()
    with open(os.devnull, "wb") as null:
        proc = subprocess.Popen(cmd, env=env, stdout=null, stderr=subprocess.PIPE)
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    stop.set()
    watcher.join()
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[:6])} ... failed ({proc.returncode}):\n{err[-3000:]}")
    return {"start": start, "wall": time.time() - start, "rss": usage.ru_maxrss / 2**20, **seen}


def official_round(args, files: dict[str, Path], subjects, env, r: int) -> dict[str, float]:
    out, times = files["tmp"] / f"official_{r}", files["tmp"] / f"official_{r}.times.json"
    cmd = [
        sys.executable, str(files["runner"]), str(args.steps), ",".join(subjects), str(times),
        "--frames-dir", str(files["train_frames"]), "--root", str(files["mirror"]),
        "--val-subjects", "--epochs", "1", "--batch-size", str(args.batch),
        "--lr", str(args.lr), "--weight-decay", str(args.weight_decay),
        "--workers", str(args.workers), "--image-size", str(args.image_size),
        "--out", str(out / "interfield.pt"), "--seed", "0",
    ]  # fmt: skip
    res = run_timed(cmd, env, None)
    ends = json.loads(times.read_text())
    res["first"] = ends[0] - res["start"]
    res["samples_per_s"] = (len(ends) - 1) * args.batch / (ends[-1] - ends[0])
    res["checkpoint"] = out / "interfield.pt"  # type: ignore[assignment]
    return res


def kit_round(args, files: dict[str, Path], env, r: int) -> dict[str, float]:
    run_dir = files["tmp"] / f"kit_{r}"
    cmd = kit(
        "train", "--variant", "official_resnet50", "--config", str(files["config"]),
        "--model-config", str(MODEL_CONFIG), "--train", str(files["train"]),
        "--store", str(files["store"]), "--out", str(run_dir),
        "--set", f"model.input_size_px=[{args.image_size}, {args.image_size}]",
    )  # fmt: skip
    res = run_timed(cmd, env, run_dir / "log.jsonl")
    lines = [json.loads(x) for x in (run_dir / "log.jsonl").read_text().splitlines()]
    if len(lines) != args.steps:
        raise SystemExit(f"{run_dir}: {len(lines)} steps logged, expected {args.steps}")
    res["samples_per_s"] = (len(lines) - 1) * args.batch / sum(x["step_time_s"] for x in lines[1:])
    res["checkpoint"] = run_dir / "checkpoint.pt"  # type: ignore[assignment]
    return res


def score(files, args, official_ckpt: Path, kit_ckpt: Path, envs) -> dict[str, float]:
    """ADE of both models on the eval frames, by the kit's evaluate (untimed)."""
    tmp, ade = files["tmp"], {}
    off_pred, kit_pred = tmp / "official_predictions.jsonl", tmp / "kit_predictions.npz"
    (tmp / "official_predict.py").write_text(OFFICIAL_PREDICT)
    subprocess.run(
        [sys.executable, str(tmp / "official_predict.py"), str(official_ckpt),
         str(files["eval_frames"]), str(files["mirror"]), str(args.image_size), str(off_pred)],
        env=envs["official"], check=True,
    )  # fmt: skip
    subprocess.run(
        kit("predict", "--checkpoint", str(kit_ckpt), "--manifest", str(files["eval"]),
            "--store", str(files["store"]), "--out", str(kit_pred), "--allow-incomplete",
            "--device", "cpu"),
        env=envs["kit"], check=True,
    )  # fmt: skip
    for name, pred in (("official", off_pred), ("kit", kit_pred)):
        metrics = tmp / f"{name}_metrics.json"
        subprocess.run(
            kit("evaluate", str(pred), "--labels", str(files["eval"]), "--by", "none",
                "--json", str(metrics)),
            env=envs["kit"], check=True, stdout=subprocess.DEVNULL,
        )  # fmt: skip
        fields = json.loads(metrics.read_text())["fields"]
        ade[name] = statistics.fmean(fields[FIELDS[h]]["ade_mm"] for h in HANDS)
    return ade


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--official", type=Path, required=True, help="a starter-kit checkout")
    ap.add_argument("--work", type=Path, help="a `make demo` work folder (default: --cache)")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "bench_vs_official")
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--weight-decay", type=float, default=1e-4)
    args = ap.parse_args()
    if not (args.official / "show3d" / "interaction_field" / "baseline" / "train.py").is_file():
        raise SystemExit(f"{args.official}: not a starter-kit checkout (no show3d/ there)")
    work = args.work or make_default(args.cache)
    threads = {"OMP_NUM_THREADS": str(args.threads), "MKL_NUM_THREADS": str(args.threads)}
    base = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    envs = {
        "official": {**base, **threads, "PYTHONPATH": str(args.official.resolve())},
        "kit": {**base, **threads, "PYTHONPATH": str(REPO)},
    }
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        files = {
            "tmp": tmp, "mirror": work / "mirror", "store": work / "store",
            "train": work / "split" / "train.parquet", "eval": work / "split" / "eval.parquet",
            "train_frames": tmp / "frames_train", "eval_frames": tmp / "frames_eval",
            "runner": tmp / "official_train.py", "config": tmp / "train.toml",
        }  # fmt: skip
        store = FrameStore(files["store"])
        train_df = target_rows(read_manifest(files["train"], ("train", "clean", "raw")))
        subjects = export_frames(train_df, store, files["train_frames"], labels=True)
        eval_df = read_manifest(files["eval"], ("eval", "clean", "raw"))
        export_frames(eval_df, store, files["eval_frames"], labels=True)
        files["runner"].write_text(OFFICIAL_RUNNER)
        train_config(files["config"], args)
        print(
            f"{len(train_df)} training frames ({', '.join(subjects)}) of {work}, "
            f"{len(eval_df)} eval frames; ResNet-50 + MLP, random init, "
            f"{args.image_size}x{args.image_size}, batch {args.batch}, {args.steps} steps, "
            f"{args.workers} worker(s), {args.threads} thread(s), {args.rounds} rounds"
        )
        load_before = os.getloadavg()
        results: dict[str, list[dict[str, float]]] = {"official": [], "kit": []}
        for r in range(args.rounds):
            results["official"].append(official_round(args, files, subjects, envs["official"], r))
            results["kit"].append(kit_round(args, files, envs["kit"], r))
            o, k = results["official"][-1], results["kit"][-1]
            print(
                f"round {r + 1}: samples/s official {o['samples_per_s']:.2f} kit "
                f"{k['samples_per_s']:.2f}; first step {o['first']:.1f} s / {k['first']:.1f} s",
                flush=True,
            )
        load_after = os.getloadavg()
        med = {
            name: {m: statistics.median(x[m] for x in rs) for m in ("samples_per_s", "first", "rss", "wall")}
            for name, rs in results.items()
        }  # fmt: skip
        for name, m in med.items():
            print(
                f"{name:>9}: {m['samples_per_s']:6.2f} samples/s, first step after "
                f"{m['first']:5.1f} s, peak RSS {m['rss']:.2f} GiB, process {m['wall']:.1f} s"
            )
        o, k = med["official"], med["kit"]
        print(
            f"kit / official (medians of {args.rounds} rounds): samples/s "
            f"{k['samples_per_s'] / o['samples_per_s']:.2f}x, time to the first step "
            f"{k['first'] / o['first']:.2f}x, peak RSS {k['rss'] / o['rss']:.2f}x; load average "
            f"{load_before[0]:.1f} before, {load_after[0]:.1f} after, on {os.cpu_count()} CPUs"
        )
        ade = score(
            files,
            args,
            results["official"][-1]["checkpoint"],
            results["kit"][-1]["checkpoint"],
            envs,  # type: ignore[arg-type]
        )
        print(
            f"ADE after {args.steps} steps (mean of both hands, kit's evaluate, "
            f"{len(eval_df)} eval frames): official {ade['official']:.2f} mm, kit {ade['kit']:.2f} mm"
        )


if __name__ == "__main__":
    main()
