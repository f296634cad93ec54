"""Check a submission (``.zip`` or ``predictions.jsonl``) against a manifest; list every problem.

Rules (docs/format.md "The submission"): ``predictions.jsonl`` at the root of the zip;
the rows are read by the kit's one reader of rows
(:mod:`show3d_kit.submission.jsonl`, which ``evaluate`` uses too: the official
reader's rules, so a UTF-8 byte-order mark, two objects on one line, a row
spread over several lines and numbers such as ``.5`` are invalid, as there),
plus the kit's refusals of what the official reader accepts quietly (NaN,
booleans or strings as numbers, a key twice; each problem says so); keys it
ignores are one warning. A ``sample_id`` not in the
manifest, a duplicate ``sample_id`` and a field whose shape is not (21, 3) are
rejected. A frame of the manifest without a row, or a hand that is ``null`` or
missing, is allowed by the challenge but lowers recall: the kit counts it as a
problem unless ``require_complete=False``, where it is a warning.

:func:`check_rows_against_frames` is shared with ``package``.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from show3d_kit.constants import FIELD_KEYS, HANDS, SUBMISSION_MEMBER
from show3d_kit.errors import KitError
from show3d_kit.submission.frames import FrameList, read_frame_list
from show3d_kit.submission.ids import index_of
from show3d_kit.submission.jsonl import scan_rows
from show3d_kit.submission.problems import Problems
from show3d_kit.submission.readers import kind_of
from show3d_kit.submission.zipfile_safe import read_submission_member


def check_rows_against_frames(
    sample_ids: np.ndarray, present: dict[str, np.ndarray], frames: FrameList
) -> tuple[Problems, Problems]:
    """``(unknown ids, incompleteness)``: rows not in the manifest; frames or hands not predicted."""
    unknown = Problems()
    incomplete = Problems()
    known = index_of(frames.sample_ids, sample_ids) >= 0
    unknown.extend(
        f"sample_id not in the manifest {frames.path}",
        [repr(s) for s in sample_ids[~known].tolist()],
    )
    have = index_of(sample_ids, frames.sample_ids) >= 0
    incomplete.extend(
        "frame of the manifest without a prediction",
        [repr(s) for s in frames.sample_ids[~have].tolist()],
    )
    for hand in HANDS:
        missing = known & ~present[hand]
        incomplete.extend(
            f"{FIELD_KEYS[hand]} not predicted (null or missing)",
            [repr(s) for s in sample_ids[missing].tolist()],
        )
    return unknown, incomplete


def validate_submission(
    path: str | Path, manifest: str | Path, *, require_complete: bool = True
) -> dict[str, Any]:
    """Check ``path`` against ``manifest``; returns ``{"valid", "problems", "warnings", ...}``.

    ``problems`` and ``warnings`` are lists of one-line strings (all of them).
    """
    path = Path(path)
    frames = read_frame_list(manifest)
    problems = Problems()
    warnings = Problems()
    report: dict[str, Any] = {"path": str(path), "manifest": str(manifest), "frames": len(frames)}
    try:
        kind = kind_of(path)
        if kind == "npz":
            raise KitError(
                "is a prediction .npz, not a submission; run `show3d-kit package` first", path=path
            )
        if kind == "zip":
            data = read_submission_member(path)
            name = f"{path}[{SUBMISSION_MEMBER}]"
            with zipfile.ZipFile(path) as zf:
                others = [n for n in zf.namelist() if n != SUBMISSION_MEMBER]
            warnings.extend("other member in the zip (ignored)", [repr(n) for n in others])
        else:
            if not path.is_file():
                raise KitError("file not found", path=path)
            data, name = path.read_bytes(), str(path)
    except KitError as err:
        problems.add("unreadable", str(err))
        return _finish(report, problems, warnings)
    rows, line_problems, line_warnings = scan_rows(data, name)
    problems.extend("bad line", line_problems)
    warnings.extend("key not read", line_warnings)
    report["rows"] = len(rows)
    unknown, incomplete = check_rows_against_frames(rows.sample_ids, rows.present, frames)
    for kind_name, examples in unknown.by_kind.items():
        problems.extend(kind_name, examples)
    for kind_name, examples in incomplete.by_kind.items():
        (problems if require_complete else warnings).extend(kind_name, examples)
    in_manifest = np.isin(rows.sample_ids, frames.sample_ids)
    report["hands_predicted"] = {h: int((rows.present[h] & in_manifest).sum()) for h in HANDS}
    report["expected_recall_upper_bound"] = {
        h: report["hands_predicted"][h] / len(frames) for h in HANDS
    }
    return _finish(report, problems, warnings)


def _finish(report: dict[str, Any], problems: Problems, warnings: Problems) -> dict[str, Any]:
    report["valid"] = not problems
    report["problems"] = problems.lines()
    report["problem_count"] = problems.count()
    report["problems_all"] = problems.as_dict()
    report["warnings"] = warnings.lines()
    return report
