"""Benchmark: ``evaluate`` of a 20,042-frame predictions.jsonl as a whole process, against the
official evaluator's script on the same files in the same run (goal: at least 2x faster,
identical numbers), against the official library's call, and against the parse-only floor
(goal: at most 2x of it).

Writes, in a temporary folder, the frames of the official test manifest with random
fields (about 4 % of the frames without any target, left out of labels.jsonl as the
starter kit does; every frame predicted), then times whole processes, interleaved,
the median of ``--repeat`` rounds:

- the official evaluator's script, ``python -m show3d.interaction_field.baseline.evaluate
  --labels L --predictions P``, from a checkout of the starter kit given by ``--official``
  (never part of the kit nor of its tests; make one from a clone with
  ``git --git-dir=REPO/.git archive HEAD show3d | tar -x -C DIR``);
- the official library's call, ``evaluate_label_jsonl(L, P)`` from ``--official`` in a
  process of its own (ADE, acc@ and recall; no temporal ACC, no breakdowns);
- the parse-only floor: a process that imports numpy and orjson only, parses every line
  of both files with ``orjson.loads`` (the cyclic garbage collector off, as the kit's
  reader has it) and makes each hand's fields one float64 array: what any evaluator of
  these files does at least (no check, no matching, no metric);
- the kit's CLI, ``python -m show3d_kit.cli.main evaluate P --labels L --json M``, with its
  default breakdowns (by object, subject, joint) and with ``--by none``.

Every process runs once untimed first (their bytecode caches written:
``PYTHONDONTWRITEBYTECODE`` is left out of the children's environment), then
``--repeat`` interleaved rounds; the medians are printed.

Numbers: the official script prints ADE to 0.01 mm, recall and acc@ to 0.001; the kit's
numbers, rounded the same way, must print the same. Then, untimed, the official
library's ``evaluate_label_jsonl`` on the same files gives every number at full precision,
and the kit's must agree to 1e-9 (the sums run in another order). The official script's
ACC line is not compared: it groups by scene at ``--fps 10``, the kit's ACC is per
recording at 60 fps frame indices (docs/evaluate.md).

Wall and CPU (user + sys of the child) seconds are printed with the ratios, and the load
average before and after (the ratio of CPU seconds is the steadier one on a shared machine).
The kit reads each file with its one reader of the format
(:mod:`show3d_kit.submission.jsonl`), the floor with orjson alone.

    .venv/bin/python benchmarks/bench_evaluate.py --official DIR [--repeat R]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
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
GOAL = 2.0
OFFICIAL_LIB = "official library (evaluate_label_jsonl)"
FLOOR_NAME = "parse-only floor (numpy + orjson)"

#: Calls the official library (from --official) once, untimed: every number at full precision.
OFFICIAL_NUMBERS = """
import json, sys
from show3d.interaction_field import evaluate_label_jsonl
res = evaluate_label_jsonl(sys.argv[1], sys.argv[2])
out = {k: {"ade_mm": m.ade_mm, "recall": m.recall,
           **{f"acc@{t:g}mm": v for t, v in m.accuracy_by_threshold_mm.items()}}
       for k, m in res.fields.items()}
json.dump(out, open(sys.argv[3], "w"))
"""

#: The parse-only floor (module docstring): argv: the files.
FLOOR = """
import gc, sys
import numpy as np
import orjson
gc.disable()
for path in sys.argv[1:]:
    with open(path, "rb") as f:
        rows = [orjson.loads(line) for line in f.read().splitlines() if line.strip()]
    for key in ("left_to_object", "right_to_object"):
        field = np.array([r[key] for r in rows if r.get(key) is not None], dtype=np.float64)
"""

_PRINTED = re.compile(
    r"^\s*(\w+_to_object)\s*: ADE ([\d.]+) mm \| recall ([\d.]+) \(\d+/\d+\) \| "
    r"acc@10mm=([\d.]+) acc@50mm=([\d.]+) acc@100mm=([\d.]+)\s*$"
)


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


def run(cmd: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """``(wall s, CPU s, stdout)`` of one child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    done = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stdout


def printed_official(stdout: str) -> dict[str, dict[str, str]]:
    """The official script's per-field numbers, as printed."""
    out = {}
    for line in stdout.splitlines():
        m = _PRINTED.match(line)
        if m:
            out[m.group(1)] = dict(zip(("ade_mm", "recall", *METRICS[1:4]), m.groups()[1:]))
    if set(out) != set(KEYS):
        raise SystemExit(f"could not read the official script's numbers from:\n{stdout}")
    return out


def printed_like_official(fields: dict) -> dict[str, dict[str, str]]:
    """The kit's numbers rounded as the official script prints them."""
    return {
        k: {
            "ade_mm": f"{fields[k]['ade_mm']:.2f}",
            "recall": f"{fields[k]['recall']:.3f}",
            **{m: f"{fields[k][m]:.3f}" for m in METRICS[1:4]},
        }
        for k in KEYS
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--official",
        type=Path,
        required=True,
        help="a checkout of the official starter kit (the folder holding show3d/)",
    )
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    if not (args.official / "show3d" / "interaction_field" / "baseline" / "evaluate.py").is_file():
        raise SystemExit(f"{args.official}: not a checkout of the starter kit (no show3d/ there)")
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        pred, labels, n = make_files(tmp)
        with open(labels) as fh:
            n_labels = sum(1 for _ in fh)
        print(
            f"{n} predictions, {n_labels} labels, "
            f"{pred.stat().st_size / 1e6:.1f} MB + {labels.stat().st_size / 1e6:.1f} MB"
        )
        base_env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        kit_env = {**base_env, "PYTHONPATH": str(REPO)}
        off_env = {**base_env, "PYTHONPATH": str(args.official)}
        (tmp / "official_numbers.py").write_text(OFFICIAL_NUMBERS)
        (tmp / "floor.py").write_text(FLOOR)
        kit = [py, "-m", "show3d_kit.cli.main", "evaluate", str(pred), "--labels", str(labels)]
        official_name = "official script (baseline/evaluate.py)"
        cmds: dict[str, tuple[list[str], dict[str, str]]] = {
            official_name: (
                [py, "-m", "show3d.interaction_field.baseline.evaluate"]
                + ["--labels", str(labels), "--predictions", str(pred)],
                off_env,
            ),
            OFFICIAL_LIB: (
                [
                    py,
                    str(tmp / "official_numbers.py"),
                    str(labels),
                    str(pred),
                    str(tmp / "off.json"),
                ],
                off_env,
            ),
            FLOOR_NAME: ([py, str(tmp / "floor.py"), str(pred), str(labels)], base_env),
            "kit evaluate (default breakdowns)": (
                [*kit, "--json", str(tmp / "kit.json")],
                kit_env,
            ),
            "kit evaluate --by none": (
                [*kit, "--by", "none", "--json", str(tmp / "kit_none.json")],
                kit_env,
            ),
        }
        for cmd, env in cmds.values():  # untimed: bytecode caches, files in the page cache
            run(cmd, env)
        load_before = os.getloadavg()
        times: dict[str, list[tuple[float, float]]] = {name: [] for name in cmds}
        official_stdout = ""
        for _ in range(args.repeat):
            for name, (cmd, env) in cmds.items():
                wall, cpu, stdout = run(cmd, env)
                if name == official_name:
                    official_stdout = stdout
                times[name].append((wall, cpu))
        load_after = os.getloadavg()
        best = {
            name: (statistics.median(w for w, _ in t), statistics.median(c for _, c in t))
            for name, t in times.items()
        }

        printed = printed_official(official_stdout)
        full = json.loads((tmp / "off.json").read_text())
        worst = 0.0
        for out in ("kit.json", "kit_none.json"):
            fields = json.loads((tmp / out).read_text())["fields"]
            if printed_like_official(fields) != printed:
                raise SystemExit(f"{out}: printed numbers differ: {fields} vs {printed}")
            diff = max(abs(fields[k][m] - full[k][m]) for k in KEYS for m in METRICS)
            worst = max(worst, diff)
            if diff > 1e-9:
                raise SystemExit(f"{out}: differs from the official numbers by {diff:.2e}")
        ades = ", ".join(f"{k} ADE {printed[k]['ade_mm']} mm" for k in KEYS)
        print(
            f"numbers: identical to the official script's as printed ({ades}); "
            f"full precision max |diff| {worst:.1e} (official library, untimed)"
        )
        off_wall, off_cpu = best[official_name]
        for name, (wall, cpu) in best.items():
            print(
                f"{name:40s} wall {wall:6.2f} s ({off_wall / wall:4.1f}x)  "
                f"CPU {cpu:6.2f} s ({off_cpu / cpu:4.1f}x of the official script's)"
            )
        headline = best["kit evaluate (default breakdowns)"]
        wall_x, cpu_x = off_wall / headline[0], off_cpu / headline[1]
        (lib_wall, lib_cpu), (floor_wall, floor_cpu) = best[OFFICIAL_LIB], best[FLOOR_NAME]
        print(
            f"ratio official script / kit evaluate: wall {wall_x:.1f}x, CPU {cpu_x:.1f}x "
            f"(goal >= {GOAL:g}x); official library's call / kit: wall "
            f"{lib_wall / headline[0]:.2f}x, CPU {lib_cpu / headline[1]:.2f}x (goal >= {GOAL:g}x)"
        )
        print(
            f"kit evaluate / parse-only floor: wall {headline[0] / floor_wall:.2f}x, CPU "
            f"{headline[1] / floor_cpu:.2f}x (goal <= {GOAL:g}x); --by none: CPU "
            f"{best['kit evaluate --by none'][1] / floor_cpu:.2f}x"
        )
        print(
            f"medians of {args.repeat} interleaved rounds; load average {load_before[0]:.1f}"
            f" before, {load_after[0]:.1f} after, on {os.cpu_count()} CPUs"
        )
        if min(wall_x, cpu_x) < GOAL:
            raise SystemExit(1)


if __name__ == "__main__":
    main()
