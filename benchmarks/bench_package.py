"""Benchmark: ``package`` of the 20,042-frame official test manifest, as processes.

Random predictions for every frame of test_manifest_5fps_202607.jsonl, written
as a .npz; then, interleaved, best of ``--repeat``, whole processes:

- the kit's CLI, ``python -m show3d_kit.cli.main package P --manifest M --out Z --force``;
- the package command alone (``python -c "from show3d_kit.cli.submission ..."``),
  which shows the CLI's own import cost apart;
- a straightforward packager: ``json.dumps`` of each row's ``.tolist()``
  (the numbers formatted one at a time) and zipfile's default deflate.

Checks: two kit runs give byte-identical zips; the kit's zip holds exactly the
predicted float64 values (read back with ``json.loads``, the official reader's
parser); wall and CPU (user + sys of the child) seconds and ratios are printed.

    .venv/bin/python benchmarks/bench_package.py [--repeat R]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

from show3d_kit.submission.frames import read_frame_list
from show3d_kit.submission.predfile import read_predictions, write_predictions

REPO = Path(__file__).resolve().parents[1]
TEST_MANIFEST = REPO.parent / "shared" / "show3d-official" / "test_manifest_5fps_202607.jsonl"
if not TEST_MANIFEST.is_file():
    TEST_MANIFEST = Path("/work/shared/show3d-official/test_manifest_5fps_202607.jsonl")

BASELINE = """
import json, sys, zipfile
import numpy as np
npz = np.load(sys.argv[1])
ids, left, right = npz["sample_ids"], npz["left_to_object_mm"], npz["right_to_object_mm"]
lines = [json.dumps({"sample_id": s, "left_to_object": left[i].tolist(),
                     "right_to_object": right[i].tolist()}) for i, s in enumerate(ids.tolist())]
with zipfile.ZipFile(sys.argv[2], "w", zipfile.ZIP_DEFLATED) as zf:
    zf.writestr("predictions.jsonl", "\\n".join(lines) + "\\n")
"""


def run(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """``(wall s, CPU s)`` of one child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def check_zip(zip_path: Path, pred: Path) -> None:
    """Every number of the zip reads back (json.loads) as the predicted float64."""
    p = read_predictions(pred)
    row = {s: i for i, s in enumerate(p.sample_ids.tolist())}
    with zipfile.ZipFile(zip_path) as zf:
        lines = zf.read("predictions.jsonl").decode().splitlines()
    assert len(lines) == len(p)
    for line in lines:
        d = json.loads(line.strip())
        i = row[d["sample_id"]]
        assert np.array_equal(np.asarray(d["left_to_object"]), p.left_to_object_mm[i])
        assert np.array_equal(np.asarray(d["right_to_object"]), p.right_to_object_mm[i])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    ids = read_frame_list(TEST_MANIFEST).sample_ids
    n = len(ids)
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        pred = tmp / "p.npz"
        fields = {h: rng.normal(0, 60, (n, 21, 3)) for h in ("left", "right")}
        masks = {h: np.ones(n, bool) for h in ("left", "right")}
        write_predictions(pred, ids, fields, masks, {"made_by": "bench"})
        (tmp / "baseline.py").write_text(BASELINE)
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        py = sys.executable
        kit = ["package", str(pred), "--manifest", str(TEST_MANIFEST), "--force"]
        cmds = {
            "kit CLI": [py, "-m", "show3d_kit.cli.main", *kit, "--out", str(tmp / "kit.zip")],
            "package command alone": [
                py,
                "-c",
                "from show3d_kit.cli.submission import package_cmd; package_cmd()",
                *kit[1:],
                "--out",
                str(tmp / "cmd.zip"),
            ],
            "json.dumps-per-row baseline": [
                py,
                str(tmp / "baseline.py"),
                str(pred),
                str(tmp / "b.zip"),
            ],
        }
        best: dict[str, tuple[float, float]] = {}
        for _ in range(args.repeat):
            for name, cmd in cmds.items():
                wall, cpu = run(cmd, env)
                w0, c0 = best.get(name, (wall, cpu))
                best[name] = (min(w0, wall), min(c0, cpu))
        same = (
            hashlib.sha256((tmp / "kit.zip").read_bytes()).digest()
            == hashlib.sha256((tmp / "cmd.zip").read_bytes()).digest()
        )
        assert same, "two package runs of the same predictions gave different zips"
        check_zip(tmp / "kit.zip", pred)
        base_wall, base_cpu = best["json.dumps-per-row baseline"]
        for name, (wall, cpu) in best.items():
            print(
                f"{name:30s} wall {wall:6.2f} s ({base_wall / wall:4.1f}x)  CPU {cpu:6.2f} s ({base_cpu / cpu:4.1f}x)"
            )
        size = (tmp / "kit.zip").stat().st_size / 1e6
        print(
            f"{n} frames; zip {size:.1f} MB, byte-identical across runs, every float64 read back exactly"
        )


if __name__ == "__main__":
    main()
