"""The files of a run folder besides the checkpoint: ``run.json`` and ``log.jsonl``.

``run.json`` holds the variant, the resolved configs, the git commit, the input
hashes, the provenance (staleness.py), the status (``running`` / ``stopped`` /
``complete``), the steps and the timings; ``log.jsonl`` one line per optimizer step.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from show3d_kit.atomic import write_json, write_text_atomic
from show3d_kit.training.checkpoint import CHECKPOINT_NAME

RUN_JSON = "run.json"
LOG_JSONL = "log.jsonl"
#: The files a run writes into its folder (a redo with --force removes exactly these).
RUN_FILES = (CHECKPOINT_NAME, RUN_JSON, LOG_JSONL)


def read_run(run_dir: str | Path) -> dict[str, Any] | None:
    """``RUN_DIR/run.json`` or None."""
    path = Path(run_dir) / RUN_JSON
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def write_run(run_dir: Path, info: dict[str, Any]) -> None:
    write_json(run_dir / RUN_JSON, info, default=str)


def run_complete(run_dir: str | Path) -> bool:
    """Whether the run in ``run_dir`` finished all its steps (its checkpoint is the final one)."""
    info = read_run(run_dir)
    return bool(
        info and info.get("status") == "complete" and (Path(run_dir) / CHECKPOINT_NAME).is_file()
    )


def truncate_log(path: Path, last_step: int) -> None:
    """Keep the log lines of steps up to ``last_step`` (a resumption repeats the later ones)."""
    if not path.is_file():
        return
    keep = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            if json.loads(line)["step"] <= last_step:
                keep.append(line)
        except (ValueError, KeyError):
            break
    write_text_atomic(path, "".join(f"{line}\n" for line in keep))


def remove_run(run_dir: Path) -> None:
    """Remove the run's own files (``RUN_FILES``) from ``run_dir``; nothing else is touched."""
    for name in RUN_FILES:
        (run_dir / name).unlink(missing_ok=True)
