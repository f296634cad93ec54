"""One reader for every prediction container the kit accepts.

- a prediction ``.npz`` (:mod:`show3d_kit.submission.predfile`);
- a ``predictions.jsonl`` (docs/format.md "The submission" rows, :mod:`show3d_kit.submission.jsonl`);
- a submission ``.zip`` with ``predictions.jsonl`` at its root, read safely
  (:mod:`show3d_kit.submission.zipfile_safe`).

The kind is told by the suffix (``.npz``, ``.jsonl``, ``.zip``), otherwise by
the content. Rows of a jsonl/zip become :class:`Predictions` with the metadata
``{"frame": "world", "units": "mm", "made_by": "jsonl", "source": path}``, and
``"ignored_keys": {key: rows holding it}`` when rows hold keys that are not read
(one warning names and counts them).
"""

from __future__ import annotations

import logging
import zipfile
from pathlib import Path

from show3d_kit.constants import SUBMISSION_MEMBER
from show3d_kit.errors import KitError
from show3d_kit.submission.jsonl import Rows, ignored_keys_warning, parse_rows
from show3d_kit.submission.predfile import Predictions, read_predictions
from show3d_kit.submission.zipfile_safe import read_submission_member

log = logging.getLogger(__name__)


def kind_of(path: str | Path) -> str:
    """``"npz"``, ``"jsonl"`` or ``"zip"``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".npz", ".jsonl", ".zip"):
        return suffix[1:]
    if not path.is_file():
        raise KitError("prediction file not found", path=path)
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
        return "npz" if "sample_ids.npy" in names else "zip"
    return "jsonl"


def read_rows_bytes(path: str | Path) -> tuple[bytes, str]:
    """The JSON-lines bytes of a ``.jsonl`` or of a submission zip's member, and the name to report."""
    path = Path(path)
    if kind_of(path) == "zip":
        return read_submission_member(path), f"{path}[{SUBMISSION_MEMBER}]"
    if not path.is_file():
        raise KitError("file not found", path=path)
    return path.read_bytes(), str(path)


def read_rows(path: str | Path) -> Rows:
    """Parsed rows of a ``.jsonl`` or submission ``.zip`` (the first problem raises); keys not
    read give one warning."""
    data, name = read_rows_bytes(path)
    rows = parse_rows(data, name)
    warning = ignored_keys_warning(rows.ignored_keys, name)
    if warning:
        log.warning("%s", warning)
    return rows


def rows_to_predictions(rows: Rows, source: str) -> Predictions:
    """:class:`Predictions` of rows from the readers of :mod:`show3d_kit.submission.jsonl`.

    They hold what ``make_predictions`` checks already (unique non-empty ids, finite
    (21, 3) fields where present, NaN elsewhere), so the arrays are taken as they are.
    """
    metadata: dict[str, object] = {
        "frame": "world",
        "units": "mm",
        "made_by": "jsonl",
        "source": source,
    }
    if rows.ignored_keys:
        metadata["ignored_keys"] = {k: count for k, (count, _) in rows.ignored_keys.items()}
    return Predictions(
        sample_ids=rows.sample_ids,
        left_to_object_mm=rows.fields_mm["left"],
        right_to_object_mm=rows.fields_mm["right"],
        left_predicted=rows.present["left"],
        right_predicted=rows.present["right"],
        metadata=metadata,
    )


def read_any_predictions(path: str | Path) -> Predictions:
    """:class:`Predictions` from a ``.npz``, a ``predictions.jsonl`` or a submission ``.zip``."""
    path = Path(path)
    if kind_of(path) == "npz":
        return read_predictions(path)
    return rows_to_predictions(read_rows(path), str(path))
