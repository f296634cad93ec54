"""Benchmark: how long a ``show3d-kit`` command takes to start, as a whole process.

Runs, interleaved so that the machine's load hits all of them alike, a bare
interpreter (``python -c pass``), ``show3d-kit --help`` and ``show3d-kit
validate --help`` (plus any command lines given), and prints each one's median
wall time and its excess over the bare interpreter. The goal: ``--help`` within
0.3 s as a process.

    .venv/bin/python benchmarks/bench_startup.py [--runs 15] [--against DIR] ["report --help" ...]

``--against DIR`` times the same commands of another source tree too (e.g. an older
commit unpacked with ``git archive``), interleaved with this one's.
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


def _time_once(argv: list[str], tree: Path) -> float:
    """Wall time of one process running ``argv`` with ``tree``'s show3d_kit."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    start = time.perf_counter()
    subprocess.run(argv, env=env, check=True, stdout=subprocess.DEVNULL, cwd=tree)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=15, help="runs of each command line")
    parser.add_argument("--against", type=Path, default=None, help="another source tree to time")
    parser.add_argument("commands", nargs="*", help="extra show3d-kit command lines to time")
    args = parser.parse_args()
    trees = {"": ROOT} if args.against is None else {"": ROOT, "[against] ": args.against}
    cases = {"python -c pass": ([sys.executable, "-c", "pass"], ROOT)}
    for label, tree in trees.items():
        for line in ["--help", "validate --help", *args.commands]:
            cases[f"{label}show3d-kit {line}"] = (KIT + shlex.split(line), tree)
    times: dict[str, list[float]] = {name: [] for name in cases}
    for argv, tree in cases.values():  # warm the file cache once
        _time_once(argv, tree)
    for _ in range(args.runs):
        for name, (argv, tree) in cases.items():
            times[name].append(_time_once(argv, tree))
    base = statistics.median(times["python -c pass"])
    print(f"{'command':42s} {'median s':>9s} {'min s':>7s} {'minus python':>13s} {'ratio':>6s}")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:42s} {med:9.3f} {min(ts):7.3f} {med - base:13.3f} {med / base:6.2f}")


if __name__ == "__main__":
    main()
