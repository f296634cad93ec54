"""Benchmark: how long a ``show3d-kit`` command takes to start, as a whole process.

Runs, interleaved so that the machine's load hits all of them alike, a bare
interpreter (``python -c pass``), ``show3d-kit --help`` and ``show3d-kit
validate --help`` (plus any command lines given), and prints each one's median
wall time and its excess over the bare interpreter. The goal: ``--help`` within
0.3 s as a process.

    .venv/bin/python benchmarks/bench_startup.py [--runs 15] ["report --help" ...]
"""

from __future__ import annotations

import argparse
import os
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: What the ``show3d-kit`` console script runs.
KIT = [sys.executable, "-c", "import sys; from show3d_kit.cli.main import main; sys.exit(main())"]


def _time_once(argv: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, env=env, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=15, help="runs of each command line")
    parser.add_argument("commands", nargs="*", help="extra show3d-kit command lines to time")
    args = parser.parse_args()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cases = {"python -c pass": [sys.executable, "-c", "pass"]}
    for line in ["--help", "validate --help", *args.commands]:
        cases[f"show3d-kit {line}"] = KIT + shlex.split(line)
    times: dict[str, list[float]] = {name: [] for name in cases}
    for argv in cases.values():  # warm the file cache once
        _time_once(argv, env)
    for _ in range(args.runs):
        for name, argv in cases.items():
            times[name].append(_time_once(argv, env))
    base = statistics.median(times["python -c pass"])
    print(f"{'command':32s} {'median s':>9s} {'min s':>7s} {'minus python':>13s} {'ratio':>6s}")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:32s} {med:9.3f} {min(ts):7.3f} {med - base:13.3f} {med / base:6.2f}")


if __name__ == "__main__":
    main()
