"""The process torchrun starts for each GPU of a multi-GPU job: ``python -m show3d_kit.launch.worker JOB.pkl``."""

from __future__ import annotations

import pickle
import sys
from pathlib import Path


def main(argv: list[str]) -> None:
    job = pickle.loads(Path(argv[0]).read_bytes())
    job.target(*job.args)


if __name__ == "__main__":
    main(sys.argv[1:])
