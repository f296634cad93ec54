"""The official submission zip (docs/format.md "The submission") and its report.

:func:`package` reads predictions (anything ``read_any_predictions`` reads) and
the test manifest (official ``.jsonl`` or a parquet manifest), checks them
before writing anything, and writes ``NAME.zip`` with ``predictions.jsonl`` at
its root, one row per manifest frame in manifest order, numbers by ``repr``
(exact float64). Beside it, ``NAME.json`` reports frames, hands predicted,
expected recall, the declared view mode and external data, the zip's sha256 and
the prediction file's metadata.

Checks (all are listed at once, then nothing is written): every manifest frame
has a prediction with both hands; no prediction for a frame outside the
manifest; every number finite (the reader refuses non-finite values); an
existing output is refused unless ``force``. The zip and its report are one
unit (:mod:`show3d_kit.submission.file_unit`): both are written or neither,
never a report beside another zip, temporaries removed on failure, SIGINT and
SIGTERM, and what a SIGKILL left removed by the next run. The zip member has a
fixed timestamp, so the same predictions give the same bytes.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import logging
import zipfile
from pathlib import Path
from typing import Any

from show3d_kit import __version__, strict_json
from show3d_kit.constants import HANDS, SUBMISSION_MEMBER
from show3d_kit.errors import KitError
from show3d_kit.ownership import refuse_foreign_file
from show3d_kit.provenance import file_sha256, git_commit
from show3d_kit.submission.file_unit import recover, write_unit
from show3d_kit.submission.frames import read_frame_list
from show3d_kit.submission.ids import index_of
from show3d_kit.submission.jsonl import format_rows
from show3d_kit.submission.problems import ProblemsError
from show3d_kit.submission.readers import read_any_predictions
from show3d_kit.submission.validate import check_rows_against_frames

VIEW_MODES: tuple[str, ...] = ("multi-view", "single-view")
#: Deflate level of the zip: 1 (zlib level 6 costs 6x the time for 8% smaller files on 20,042 frames).
COMPRESS_LEVEL = 1
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)

log = logging.getLogger(__name__)


def report_path_of(zip_path: str | Path) -> Path:
    """``NAME.json`` beside ``NAME.zip``."""
    return Path(zip_path).with_suffix(".json")


def zip_bytes(payload: bytes) -> bytes:
    """The submission zip holding ``payload`` as ``predictions.jsonl`` at its root (deterministic)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        info = zipfile.ZipInfo(SUBMISSION_MEMBER, date_time=_ZIP_DATE)
        info.compress_type = zipfile.ZIP_DEFLATED
        info.external_attr = 0o644 << 16
        zf.writestr(info, payload, compresslevel=COMPRESS_LEVEL)
    return buf.getvalue()


def package(
    predictions: str | Path,
    manifest: str | Path,
    out_path: str | Path,
    *,
    view_mode: str = "multi-view",
    external_data: bool = False,
    force: bool = False,
) -> dict[str, Any]:
    """Check and write the submission zip and its report (module docstring); returns the report."""
    out_path = Path(out_path)
    if view_mode not in VIEW_MODES:
        raise KitError(f"unknown view mode {view_mode!r}; expected one of {', '.join(VIEW_MODES)}")
    if out_path.suffix.lower() != ".zip":
        raise KitError("the submission must be a .zip", path=out_path)
    report_path = report_path_of(out_path)
    for note in recover([out_path, report_path]):
        log.warning("package: %s", note)
    for p in (out_path, report_path):
        if p.exists() and not force:
            raise KitError("already exists; pass --force to replace it", path=p)
        refuse_foreign_file(p)  # --force replaces only the kit's own outputs
    preds = read_any_predictions(predictions)
    frames = read_frame_list(manifest)
    if not (index_of(frames.sample_ids, preds.sample_ids) >= 0).any():
        raise KitError(
            f"none of its {len(preds)} samples is in the manifest {manifest} (predictions of another manifest?)",
            path=predictions,
        )
    unknown, incomplete = check_rows_against_frames(
        preds.sample_ids, {h: preds.predicted(h) for h in HANDS}, frames
    )
    for kind, examples in incomplete.by_kind.items():
        unknown.extend(kind, examples)
    if unknown:
        raise ProblemsError("refusing to package", unknown, path=str(predictions))
    ordered = preds.take(index_of(preds.sample_ids, frames.sample_ids))
    payload = format_rows(
        ordered.sample_ids,
        {h: ordered.field(h) for h in HANDS},
        {h: ordered.predicted(h) for h in HANDS},
    )
    archive = zip_bytes(payload)
    n = len(frames)
    hands = {h: int(ordered.predicted(h).sum()) for h in HANDS}
    report = {
        "zip": str(out_path),
        "sha256": hashlib.sha256(archive).hexdigest(),
        "member": SUBMISSION_MEMBER,
        "member_bytes": len(payload),
        "frames": n,
        "hands_predicted": hands,
        # Every target frame is predicted with both hands: the recall the leaderboard should see.
        "expected_recall": {h: hands[h] / n for h in HANDS},
        "view_mode": view_mode,
        "external_data": bool(external_data),
        "manifest": {"path": str(manifest), "sha256": file_sha256(manifest)},
        "predictions": {
            "path": str(predictions),
            "sha256": file_sha256(predictions),
            "metadata": preds.metadata,
        },
        "kit_version": __version__,
        "git_commit": git_commit(),
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }
    text = strict_json.dumps(report, indent=2, sort_keys=True, default=str) + "\n"
    write_unit({out_path: archive, report_path: text.encode("utf-8")})
    return report


def format_report(report: dict[str, Any]) -> str:
    """The short human report of :func:`package`."""
    h = report["hands_predicted"]
    return (
        f"wrote {report['zip']} ({report['frames']} frames; left {h['left']}, right {h['right']} predicted)\n"
        f"  expected recall: left {report['expected_recall']['left']:.3f}, right {report['expected_recall']['right']:.3f}\n"
        f"  view mode: {report['view_mode']}; external data: {'yes' if report['external_data'] else 'no'}\n"
        f"  sha256: {report['sha256']}\n"
        f"  made by: {report['predictions']['metadata'].get('made_by')}\n"
        f"  report: {report_path_of(report['zip'])}\n"
    )
