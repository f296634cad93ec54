"""What the report reads: the ablation table, the prediction files and the evaluation manifest.

``show3d-kit train-all`` writes ``RESULTS_DIR/ablation.md`` and ``ablation.csv``
(the columns of the paper's Table 1, ``tab:block-ablation``) and one prediction
file per variant somewhere below ``RESULTS_DIR`` (the kit's ``.npz``, see
:mod:`show3d_kit.submission.predfile`). Every ``.npz`` below ``RESULTS_DIR``
that is a kit prediction file is a candidate; its name is its metadata's
``variant`` (else ``made_by``, else its folder). ``--pred NAME=PATH`` adds a
prediction set or replaces the discovered one of that name.

Alignment with the evaluation manifest is by ``sample_id``. A prediction file
naming a sample the manifest does not hold is refused with one
:class:`~show3d_kit.errors.KitError`; the one exception is a *discovered* file
that shares no sample at all with the manifest (e.g. test-set predictions kept
beside the evaluation ones): it is skipped and listed as skipped.
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import numpy as np
import pandas as pd

from show3d_kit.constants import ABLATION_VARIANTS, HANDS
from show3d_kit.data.schema import labels_of, landmarks_column, read_manifest, stack_column
from show3d_kit.errors import KitError
from show3d_kit.submission.predfile import FORMAT_NAME, Predictions, read_predictions

ABLATION_CSV = "ablation.csv"
ABLATION_MD = "ablation.md"
#: The columns ``train-all`` writes (the paper's Table 1 without the LB score).
ABLATION_COLUMNS: tuple[str, ...] = ("Method", "Left", "Right", "Mean ADE (mm)", "Acc@10 (%)")
#: ``ablation.csv``'s columns (training.ablation.CSV_COLUMNS) behind the report's display names.
CSV_TO_DISPLAY: dict[str, str] = {
    "method": "Method",
    "left_ade_mm": "Left",
    "right_ade_mm": "Right",
    "mean_ade_mm": "Mean ADE (mm)",
    "acc10_percent": "Acc@10 (%)",
}


@dataclasses.dataclass(frozen=True)
class EvalSet:
    """The evaluation manifest's rows with their labels and landmarks (world mm)."""

    df: pd.DataFrame
    path: Path
    gt_mm: dict[str, np.ndarray]  # hand -> (N, 21, 3)
    has_target: dict[str, np.ndarray]  # hand -> (N,) bool
    landmarks_mm: dict[str, np.ndarray]  # hand -> (N, 21, 3), NaN where absent
    has_landmarks: dict[str, np.ndarray]  # hand -> (N,) bool

    def __len__(self) -> int:
        return len(self.df)

    @property
    def sample_ids(self) -> np.ndarray:
        return self.df["sample_id"].to_numpy().astype(str)


@dataclasses.dataclass(frozen=True)
class PredictionSet:
    """One variant's predictions aligned to the rows of an :class:`EvalSet`."""

    name: str
    path: Path
    fields_mm: dict[str, np.ndarray]  # hand -> (N_eval, 21, 3), NaN where not predicted
    predicted: dict[str, np.ndarray]  # hand -> (N_eval,) bool
    metadata: dict


@dataclasses.dataclass(frozen=True)
class Skipped:
    path: Path
    reason: str


def read_eval(path: str | Path) -> EvalSet:
    """The evaluation manifest (any labelled kind; ``split`` writes ``eval``)."""
    path = Path(path)
    df = read_manifest(path).reset_index(drop=True)
    labels = labels_of(df)
    lm = {h: stack_column(df, landmarks_column(h)) for h in HANDS}
    if not any(labels[h][1].any() for h in HANDS):
        raise KitError(
            "the evaluation manifest has no targets (no labelled hand on any frame)", path=path
        )
    return EvalSet(
        df=df,
        path=path,
        gt_mm={h: labels[h][0] for h in HANDS},
        has_target={h: labels[h][1] for h in HANDS},
        landmarks_mm={h: lm[h][0] for h in HANDS},
        has_landmarks={h: lm[h][1] for h in HANDS},
    )


def read_ablation_table(results_dir: Path) -> pd.DataFrame:
    """``RESULTS_DIR/ablation.csv`` as written by ``train-all``; columns :data:`ABLATION_COLUMNS`."""
    path = results_dir / ABLATION_CSV
    if not path.is_file():
        raise KitError(f"no {ABLATION_CSV}; run `show3d-kit train-all` first", path=results_dir)
    try:
        table = pd.read_csv(io.StringIO(path.read_text(encoding="utf-8")))
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise KitError(f"not a readable CSV ({str(err).splitlines()[0]})", path=path) from None
    missing = [c for c in CSV_TO_DISPLAY if c not in table.columns]
    if missing:
        raise KitError(
            f"columns missing: {', '.join(missing)} (expected {', '.join(CSV_TO_DISPLAY)}, as train-all writes)",
            path=path,
        )
    return table.rename(columns=CSV_TO_DISPLAY)


def _is_prediction_file(path: Path) -> bool:
    """Whether an ``.npz`` announces the kit's prediction format (other ``.npz`` files are not ours)."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return "format" in npz.files and str(npz["format"]) == FORMAT_NAME
    except Exception:  # an unreadable or foreign npz is simply not a prediction file
        return False


def name_of(preds: Predictions, path: Path, results_dir: Path | None) -> str:
    """A prediction set's name: metadata ``variant``; else its folder when that is an
    ablation variant; else ``made_by``; else its folder's (or file's) name."""
    variant = preds.metadata.get("variant")
    if isinstance(variant, str) and variant:
        return variant
    in_subfolder = results_dir is not None and path.parent != results_dir
    if in_subfolder and path.parent.name in ABLATION_VARIANTS:
        return path.parent.name
    made_by = preds.metadata.get("made_by")
    if isinstance(made_by, str) and made_by and made_by != "unknown":
        return made_by
    return path.parent.name if in_subfolder else path.stem


def parse_pred_option(text: str) -> tuple[str, Path]:
    """``NAME=PATH`` of ``--pred``."""
    name, sep, path = text.partition("=")
    if not sep or not name.strip() or not path.strip():
        raise KitError(f"--pred takes NAME=PATH, got {text!r}")
    return name.strip(), Path(path.strip())


def align(preds: Predictions, name: str, path: Path, ev: EvalSet) -> PredictionSet:
    """Put ``preds`` on the rows of ``ev`` by ``sample_id``; an unknown sample is a :class:`KitError`."""
    row_of = {s: i for i, s in enumerate(ev.sample_ids.tolist())}
    rows = np.array([row_of.get(s, -1) for s in preds.sample_ids.tolist()], dtype=np.int64)
    unknown = rows < 0
    if unknown.any():
        raise KitError(
            f"{int(unknown.sum())} of {len(rows)} predicted samples are not in the evaluation manifest "
            f"{ev.path} (first: {preds.sample_ids[unknown][0]!r}); predictions of another set?",
            path=path,
        )
    n = len(ev)
    fields, masks = {}, {}
    for hand in HANDS:
        f = np.full((n, 21, 3), np.nan)
        m = np.zeros(n, dtype=bool)
        f[rows] = preds.field(hand)
        m[rows] = preds.predicted(hand)
        fields[hand], masks[hand] = f, m
    return PredictionSet(
        name=name, path=path, fields_mm=fields, predicted=masks, metadata=dict(preds.metadata)
    )


def variant_order(names: list[str]) -> list[str]:
    """The paper's row order (:data:`ABLATION_VARIANTS`) first, then the others by name."""
    rank = {v: i for i, v in enumerate(ABLATION_VARIANTS)}
    return sorted(names, key=lambda n: (rank.get(n, len(rank)), n))


def gather_predictions(
    results_dir: Path, ev: EvalSet, explicit: dict[str, Path] | None = None
) -> tuple[list[PredictionSet], list[Skipped]]:
    """The prediction sets of the report: discovered below ``results_dir``, then ``explicit`` ones."""
    explicit = dict(explicit or {})
    found: dict[str, Path] = {}
    skipped: list[Skipped] = []
    sample_ids = set(ev.sample_ids.tolist())
    loaded: dict[Path, Predictions] = {}
    for path in sorted(results_dir.rglob("*.npz")):
        if any(part.startswith(".") for part in path.relative_to(results_dir).parts):
            continue  # temporaries of atomic writes
        if not _is_prediction_file(path):
            skipped.append(Skipped(path, "not a show3d-kit prediction file"))
            continue
        preds = read_predictions(path)
        name = name_of(preds, path, results_dir)
        if name in explicit:
            skipped.append(Skipped(path, f"replaced by --pred {name}={explicit[name]}"))
            continue
        if not sample_ids.intersection(preds.sample_ids.tolist()):
            skipped.append(Skipped(path, "shares no sample with the evaluation manifest"))
            continue
        if name in found:
            raise KitError(
                f"two prediction files are named {name!r}: {found[name]} and {path}; "
                f"choose one with --pred {name}=PATH",
                path=results_dir,
            )
        found[name] = path
        loaded[path] = preds
    for name, path in explicit.items():
        loaded[path] = read_predictions(path)
        found[name] = path
    if not found:
        raise KitError(
            "no prediction file of the evaluation manifest's samples found (looked for *.npz below it); "
            "run `show3d-kit train-all` or pass --pred NAME=PATH",
            path=results_dir,
        )
    sets = [align(loaded[found[n]], n, found[n], ev) for n in variant_order(list(found))]
    return sets, skipped
