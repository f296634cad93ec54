"""Benchmark: ``evaluate`` of a complete 20,042-frame predictions.jsonl against labels.jsonl, as processes.

Writes, in a temporary folder, the frames of the official test manifest with
random fields (about 4 % of the frames without any target, left out of
labels.jsonl as the starter kit does; every frame predicted), then times whole
processes, interleaved, best of ``--repeat``:

- the baseline: a per-line ``json.loads`` loop with numpy (the official
  evaluator's way of reading), as its own script;
- the kit's CLI, ``python -m show3d_kit.cli.main evaluate P --labels L --json M``,
  with the labels cache warm (the second evaluate of the same labels) and cold
  (``SHOW3D_KIT_CACHE_DIR=off``);
- the evaluate command alone (``python -c "from show3d_kit.cli.evaluation ..."``),
  which shows the CLI's own import cost apart;
- with ``--official DIR`` (a checkout of the starter kit), its evaluator too,
  side by side, by hand only.

Wall and CPU (user + sys of the child) seconds are printed, with the ratios to
the baseline, and the metrics of every process are checked to agree to 1e-6.

    .venv/bin/python benchmarks/bench_evaluate.py [--repeat R] [--official DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from show3d_kit.submission.frames import read_frame_list
from show3d_kit.submission.jsonl import write_rows

REPO = Path(__file__).resolve().parents[1]
TEST_MANIFEST = REPO.parent / "shared" / "show3d-official" / "test_manifest_5fps_202607.jsonl"
if not TEST_MANIFEST.is_file():
    TEST_MANIFEST = Path("/work/shared/show3d-official/test_manifest_5fps_202607.jsonl")
KEYS = ("left_to_object", "right_to_object")
METRICS = ("ade_mm", "acc@10mm", "acc@50mm", "acc@100mm", "recall")

BASELINE = """
import json, sys
import numpy as np
KEYS = ("left_to_object", "right_to_object")
pred_path, labels_path, out_path = sys.argv[1:4]
labels = {}
with open(labels_path) as fh:
    for line in fh:
        if line.strip():
            d = json.loads(line)
            labels[d["sample_id"]] = {k: None if d.get(k) is None else np.asarray(d[k], dtype=np.float64) for k in KEYS}
preds = {}
with open(pred_path) as fh:
    for line in fh:
        if line.strip():
            d = json.loads(line)
            preds[d["sample_id"]] = d
out = {}
for k in KEYS:
    err, joints, w10, w50, w100, predicted, targets = 0.0, 0, 0, 0, 0, 0, 0
    for sid, lab in labels.items():
        if lab[k] is None:
            continue
        targets += 1
        p = preds.get(sid, {}).get(k)
        if p is None:
            continue
        e = np.linalg.norm(np.asarray(p, dtype=np.float64) - lab[k], axis=1)
        err += e.sum(); joints += e.size; predicted += 1
        w10 += int((e <= 10).sum()); w50 += int((e <= 50).sum()); w100 += int((e <= 100).sum())
    out[k] = {"ade_mm": err / joints, "acc@10mm": w10 / joints, "acc@50mm": w50 / joints,
              "acc@100mm": w100 / joints, "recall": predicted / targets}
json.dump({"fields": out}, open(out_path, "w"))
"""

OFFICIAL = """
import json, sys
from show3d.interaction_field import evaluate_label_jsonl
res = evaluate_label_jsonl(sys.argv[2], sys.argv[1])
out = {k: {"ade_mm": m.ade_mm, "recall": m.recall,
           **{f"acc@{t:g}mm": v for t, v in m.accuracy_by_threshold_mm.items()}}
       for k, m in res.fields.items()}
json.dump({"fields": out}, open(sys.argv[3], "w"))
"""


def make_files(tmp: Path) -> tuple[Path, Path, int]:
    ids = read_frame_list(TEST_MANIFEST).sample_ids
    n = len(ids)
    rng = np.random.default_rng(0)
    gt = {h: rng.normal(0, 80, (n, 21, 3)) for h in ("left", "right")}
    has = {h: rng.random(n) < 0.8 for h in gt}
    pred = {h: gt[h] + rng.normal(0, 30, (n, 21, 3)) for h in gt}
    keep = has["left"] | has["right"]
    write_rows(
        tmp / "labels.jsonl", ids[keep], {h: gt[h][keep] for h in gt}, {h: has[h][keep] for h in gt}
    )
    write_rows(tmp / "predictions.jsonl", ids, pred, {h: np.ones(n, bool) for h in gt})
    return tmp / "predictions.jsonl", tmp / "labels.jsonl", n


def run(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """``(wall s, CPU s)`` of one child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def commands(tmp: Path, pred: Path, labels: Path, official: Path | None) -> dict[str, tuple]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "SHOW3D_KIT_CACHE_DIR": str(tmp / "cache")}
    cold = {**env, "SHOW3D_KIT_CACHE_DIR": "off"}
    (tmp / "baseline.py").write_text(BASELINE)
    py = sys.executable
    kit = ["evaluate", str(pred), "--labels", str(labels)]
    cmds: dict[str, tuple] = {
        "baseline (per-line json.loads loop)": (
            [py, str(tmp / "baseline.py"), str(pred), str(labels), str(tmp / "base.json")],
            env,
            tmp / "base.json",
        ),
        "kit CLI, labels cache warm": (
            [py, "-m", "show3d_kit.cli.main", *kit, "--json", str(tmp / "warm.json")],
            env,
            tmp / "warm.json",
        ),
        "kit CLI, no labels cache": (
            [py, "-m", "show3d_kit.cli.main", *kit, "--json", str(tmp / "cold.json")],
            cold,
            tmp / "cold.json",
        ),
        "evaluate command alone, cache warm": (
            [py, "-c", "from show3d_kit.cli.evaluation import evaluate_cmd; evaluate_cmd()"]
            + kit[1:]
            + ["--json", str(tmp / "cmd.json")],
            env,
            tmp / "cmd.json",
        ),
    }
    if official is not None:
        (tmp / "official.py").write_text(OFFICIAL)
        off_env = {**os.environ, "PYTHONPATH": str(official)}
        cmds["official evaluator (starter kit)"] = (
            [py, str(tmp / "official.py"), str(pred), str(labels), str(tmp / "off.json")],
            off_env,
            tmp / "off.json",
        )
    return cmds


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--official", type=Path, default=None, help="a checkout of the starter kit")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        pred, labels, n = make_files(tmp)
        print(
            f"{n} predictions, {sum(1 for _ in open(labels))} labels, {pred.stat().st_size / 1e6:.1f} MB + {labels.stat().st_size / 1e6:.1f} MB"
        )
        cmds = commands(tmp, pred, labels, args.official)
        run(cmds["kit CLI, labels cache warm"][0], cmds["kit CLI, labels cache warm"][1])  # warm it
        best: dict[str, tuple[float, float]] = {}
        for _ in range(args.repeat):
            for name, (cmd, env, _) in cmds.items():
                wall, cpu = run(cmd, env)
                w0, c0 = best.get(name, (wall, cpu))
                best[name] = (min(w0, wall), min(c0, cpu))
        ref = json.loads(cmds["baseline (per-line json.loads loop)"][2].read_text())["fields"]
        base_wall, base_cpu = best["baseline (per-line json.loads loop)"]
        for name, (wall, cpu) in best.items():
            got = json.loads(cmds[name][2].read_text())["fields"]
            worst = max(abs(got[k][m] - ref[k][m]) for k in KEYS for m in METRICS)
            assert worst < 1e-6, (name, worst)
            print(
                f"{name:38s} wall {wall:6.2f} s ({base_wall / wall:4.1f}x)  "
                f"CPU {cpu:6.2f} s ({base_cpu / cpu:4.1f}x)  max metric diff {worst:.1e}"
            )


if __name__ == "__main__":
    main()
