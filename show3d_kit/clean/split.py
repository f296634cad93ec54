"""``show3d-kit split`` and ``split-check``: training and evaluation sets with no overlap.

The paper's ablation (Experiments, "Protocol") "randomly hold[s] out contiguous
clips, leaving 72,307 training and 12,201 evaluation targets with no temporal
overlap". Here:

- ``by = "clip"`` (default): each recording is cut into contiguous clips of
  ``clip_length_frames`` frames of the 60 fps video (clip ``c`` holds frames
  ``[c L, (c+1) L)``, ``clip_id`` ``<subject>/<scene>#<c>``). A clip is held out when
  ``sha256(f"{seed}:{clip_id}")`` mapped to ``[0, 1)`` is below ``holdout_fraction``:
  the same seed gives the same sides, and adding recordings moves no clip.
  A target is kept only when its whole temporal window (``TEMPORAL_WINDOW`` frames
  ``f + stride k``, ``k = -3..3``, clamped to the recording) lies in clips of its own
  side, on both sides, so no input frame of a training target is an evaluation
  frame or an evaluation target's neighbour, and the other way round.
- ``by = "subject"`` / ``"object"``: the subjects / object aliases in ``holdout``
  (e.g. the official dev split: XYZ109, LYA722) form the evaluation set; with an
  empty ``holdout`` they are chosen by the same seeded hash.

Frames without any target are not written (nothing to train or score on).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from show3d_kit.atomic import write_json
from show3d_kit.config import from_dict, load_config, to_dict
from show3d_kit.constants import (
    HANDS,
    PAPER_EVAL_TARGETS,
    PAPER_TRAIN_TARGETS,
    TEMPORAL_WINDOW,
    WINDOW_STRIDE_FRAMES,
)
from show3d_kit.data.schema import label_column, read_manifest, write_manifest
from show3d_kit.errors import KitError
from show3d_kit.provenance import provenance

SPLIT_BY: tuple[str, ...] = ("clip", "subject", "object")
TRAIN, EVAL = "train", "eval"
_HALF_WINDOW = TEMPORAL_WINDOW // 2


@dataclass(frozen=True)
class SplitConfig:
    """Settings of ``show3d-kit split`` (``pipelines/split.toml``)."""

    #: What is held out: ``clip``, ``subject`` or ``object``.
    by: str = "clip"
    #: Clip length in frames of the 60 fps video (120 = 2 s).
    clip_length_frames: int = 120
    #: Fraction of clips (or of subjects / objects when ``holdout`` is empty) held out.
    holdout_fraction: float = 0.15
    #: Seed of the hash that decides each clip's (subject's, object's) side.
    seed: int = 0
    #: Stride of the temporal window, in frames of the 60 fps video.
    window_stride_frames: int = WINDOW_STRIDE_FRAMES
    #: Subjects (``by = "subject"``) or object aliases (``by = "object"``) to hold out.
    holdout: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.by not in SPLIT_BY:
            raise ValueError(f"by = {self.by!r}: expected one of {', '.join(SPLIT_BY)}")
        if self.clip_length_frames < 1 or self.window_stride_frames < 1:
            raise ValueError("clip_length_frames and window_stride_frames must be positive")
        if not 0.0 < self.holdout_fraction < 1.0:
            raise ValueError(
                f"holdout_fraction = {self.holdout_fraction}: expected a value in (0, 1)"
            )
        if self.holdout and self.by == "clip":
            raise ValueError(
                "holdout lists subjects or objects: use it with by = 'subject' or 'object'"
            )


def load_split_config(
    path: str | Path | None, overrides: dict[str, Any] | None = None
) -> SplitConfig:
    """The config at ``path`` (or the defaults) with ``overrides`` (CLI options) on top."""
    if path is None:
        return from_dict(SplitConfig, dict(overrides or {}), where="")
    return load_config(SplitConfig, path, overrides)


def hash_unit(seed: int, key: str) -> float:
    """``sha256(f"{seed}:{key}")`` mapped to ``[0, 1)``: a seeded, order-free coin."""
    digest = hashlib.sha256(f"{seed}:{key}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


def clip_ids(subjects: np.ndarray, scenes: np.ndarray, clips: np.ndarray) -> np.ndarray:
    """``<subject>/<scene>#<clip>`` for each row."""
    return np.array(
        [f"{s}/{c}#{int(k):05d}" for s, c, k in zip(subjects, scenes, clips)], dtype=object
    )


def window_frames(frames: np.ndarray, lo: np.ndarray, hi: np.ndarray, stride: int) -> np.ndarray:
    """The temporal window (N, TEMPORAL_WINDOW): ``f + stride k``, clamped to ``[lo, hi]``."""
    k = np.arange(-_HALF_WINDOW, _HALF_WINDOW + 1)
    w = frames[:, None] + stride * k[None, :]
    return np.clip(w, lo[:, None], hi[:, None])


def _targets(df: pd.DataFrame) -> dict[str, np.ndarray]:
    return {h: df[label_column(h)].notna().to_numpy() for h in HANDS}


def _side_counts(df: pd.DataFrame) -> dict[str, Any]:
    t = _targets(df)
    rec = df["subject_id"].astype(str) + "/" + df["scene_id"].astype(str)
    return {
        "targets": int(sum(v.sum() for v in t.values())),
        **{f"{h}_targets": int(t[h].sum()) for h in HANDS},
        "frames": int(len(df)),
        "clips": int(df["clip_id"].nunique()),
        "recordings": int(rec.nunique()),
        "subjects": sorted(df["subject_id"].astype(str).unique().tolist()),
        "objects": sorted(df["object_alias"].astype(str).unique().tolist()),
    }


def _recording_bounds(df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    rec = df["subject_id"].astype(str) + "/" + df["scene_id"].astype(str)
    fr = df["frame_index"].astype(np.int64)
    return (
        fr.groupby(rec).transform("min").to_numpy(dtype=np.int64),
        fr.groupby(rec).transform("max").to_numpy(dtype=np.int64),
    )


def assign_sides(
    df: pd.DataFrame, config: SplitConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(clip_id, is_eval, kept)`` per row; ``kept`` is False where a clip split's window
    crosses into a clip of the other side."""
    subjects = df["subject_id"].astype(str).to_numpy()
    scenes = df["scene_id"].astype(str).to_numpy()
    frames = df["frame_index"].to_numpy(dtype=np.int64)
    L = config.clip_length_frames
    cids = clip_ids(subjects, scenes, frames // L)
    kept = np.ones(len(df), dtype=bool)
    if config.by == "clip":
        side_of: dict[str, bool] = {}

        def is_eval_clip(cid: str) -> bool:
            if cid not in side_of:
                side_of[cid] = hash_unit(config.seed, cid) < config.holdout_fraction
            return side_of[cid]

        is_eval = np.array([is_eval_clip(c) for c in cids], dtype=bool)
        lo, hi = _recording_bounds(df)
        win = window_frames(frames, lo, hi, config.window_stride_frames)
        win_clips = win // L
        for k in range(win.shape[1]):
            ids = clip_ids(subjects, scenes, win_clips[:, k])
            kept &= np.array([is_eval_clip(c) for c in ids], dtype=bool) == is_eval
        return cids, is_eval, kept
    keys = subjects if config.by == "subject" else df["object_alias"].astype(str).to_numpy()
    present = sorted(set(keys))
    if config.holdout:
        unknown = sorted(set(config.holdout) - set(present))
        if unknown:
            raise KitError(
                f"holdout {config.by}(s) not in the manifest: {', '.join(unknown)}",
                path=df.attrs.get("path"),
            )
        held = set(config.holdout)
    else:
        held = {k for k in present if hash_unit(config.seed, k) < config.holdout_fraction}
    return cids, np.isin(keys, sorted(held)), kept


def split_manifest(in_path: str | Path, out_dir: str | Path, config: SplitConfig) -> dict[str, Any]:
    """Split a clean manifest into ``out_dir/train.parquet``, ``eval.parquet`` and
    ``split_report.json``; return the report."""
    in_path, out_dir = Path(in_path), Path(out_dir)
    df = read_manifest(in_path, ("clean", "train")).reset_index(
        drop=True
    )  # a train side: validation
    t = _targets(df)
    n_targets = sum(v.astype(int) for v in t.values())
    cids, is_eval, kept = assign_sides(df, config)
    df = df.copy()
    df["clip_id"] = cids
    has_target = n_targets > 0
    train = df[has_target & kept & ~is_eval].reset_index(drop=True)
    evals = df[has_target & kept & is_eval].reset_index(drop=True)
    dropped = has_target & ~kept
    report: dict[str, Any] = {
        "input": str(in_path),
        "by": config.by,
        "seed": config.seed,
        "holdout": sorted(
            evals["subject_id" if config.by == "subject" else "object_alias"]
            .astype(str)
            .unique()
            .tolist()
        )
        if config.by != "clip"
        else [],
        "input_frames": int(len(df)),
        "input_targets": int(n_targets.sum()),
        "frames_without_targets": int((~has_target).sum()),
        "dropped_frames": int(dropped.sum()),
        "dropped_targets": int(n_targets[dropped].sum()),
        "dropped_targets_train_side": int(n_targets[dropped & ~is_eval].sum()),
        "dropped_targets_eval_side": int(n_targets[dropped & is_eval].sum()),
        TRAIN: _side_counts(train),
        EVAL: _side_counts(evals),
        "paper": {"train_targets": PAPER_TRAIN_TARGETS, "eval_targets": PAPER_EVAL_TARGETS},
        "config": to_dict(config),
    }
    for side in (TRAIN, EVAL):
        if report[side]["targets"] == 0:
            raise KitError(
                f"the {side} side is empty ({config.by} split, holdout_fraction {config.holdout_fraction}, "
                f"seed {config.seed}): nothing would be written",
                path=in_path,
            )
    tot = report[TRAIN]["targets"] + report[EVAL]["targets"]
    report["eval_target_fraction"] = report[EVAL]["targets"] / tot
    report["paper"]["eval_target_fraction"] = PAPER_EVAL_TARGETS / (
        PAPER_TRAIN_TARGETS + PAPER_EVAL_TARGETS
    )
    prov = provenance({"split": to_dict(config)}, {"clean": in_path})
    view_rule = df.attrs["view_rule"]
    mirror_root = df.attrs.get("mirror_root") or None
    write_manifest(
        train,
        out_dir / "train.parquet",
        TRAIN,
        view_rule=view_rule,
        mirror_root=mirror_root,
        provenance=prov,
    )
    write_manifest(
        evals,
        out_dir / "eval.parquet",
        EVAL,
        view_rule=view_rule,
        mirror_root=mirror_root,
        provenance=prov,
    )
    write_json(out_dir / "split_report.json", report)
    return report


def format_report(report: dict[str, Any]) -> str:
    """The split's counts as a small table."""
    lines = [
        f"{report['by']} split (seed {report['seed']}) of {report['input']}",
        f"input: {report['input_targets']} targets, {report['input_frames']} frames "
        f"({report['frames_without_targets']} without targets, not written)",
        f"dropped at clip boundaries: {report['dropped_targets']} targets in {report['dropped_frames']} frames",
        "",
        f"{'':<8}{'targets':>9}{'frames':>9}{'clips':>8}{'recordings':>12}{'subjects':>10}{'objects':>9}",
    ]
    for side in (TRAIN, EVAL):
        c = report[side]
        lines.append(
            f"{side:<8}{c['targets']:>9}{c['frames']:>9}{c['clips']:>8}{c['recordings']:>12}"
            f"{len(c['subjects']):>10}{len(c['objects']):>9}"
        )
    p = report["paper"]
    lines.append(
        f"eval fraction of targets {report['eval_target_fraction']:.3f} "
        f"(paper: {p['train_targets']} / {p['eval_targets']}, {p['eval_target_fraction']:.3f})"
    )
    if report["holdout"]:
        lines.append(f"held out: {', '.join(report['holdout'])}")
    return "\n".join(lines)


# --------------------------------------------------------------------------
# split-check
# --------------------------------------------------------------------------


def _split_config_of(df: pd.DataFrame) -> dict[str, Any]:
    cfg = (df.attrs.get("provenance") or {}).get("config", {})
    return cfg.get("split", {}) if isinstance(cfg, dict) else {}


def check_split(
    train_path: str | Path, eval_path: str | Path, *, stride_frames: int | None = None
) -> list[str]:
    """Every overlap between a training and an evaluation manifest, one line each ([] if none).

    Always: no shared ``sample_id`` or ``clip_id``. Clip splits: no frame of a training
    target's window inside an evaluation clip's frames or any evaluation target's window,
    and the other way round. Subject / object splits: no shared subject / object."""
    train = read_manifest(train_path, "train")
    evals = read_manifest(eval_path, "eval")
    problems: list[str] = []
    cfg_t, cfg_e = _split_config_of(train), _split_config_of(evals)
    by = cfg_t.get("by", "clip")
    if cfg_e.get("by", by) != by:
        problems.append(
            f"the two files come from different splits: by {by!r} and by {cfg_e.get('by')!r}"
        )
    for sid in sorted(set(train["sample_id"]) & set(evals["sample_id"])):
        problems.append(f"sample {sid} is in both files")
    for cid in sorted(set(train["clip_id"]) & set(evals["clip_id"])):
        problems.append(f"clip {cid} is in both files")
    if by == "subject":
        for s in sorted(set(train["subject_id"]) & set(evals["subject_id"])):
            problems.append(f"subject {s} is in both files")
    elif by == "object":
        for o in sorted(set(train["object_alias"]) & set(evals["object_alias"])):
            problems.append(f"object {o} is in both files")
    else:
        stride = stride_frames or int(
            cfg_t.get("window_stride_frames", SplitConfig.window_stride_frames)
        )
        clip_len = cfg_t.get("clip_length_frames")
        problems += _window_overlaps(train, evals, stride, clip_len)
    return problems


def _window_overlaps(
    train: pd.DataFrame, evals: pd.DataFrame, stride: int, clip_len: int | None
) -> list[str]:
    both = pd.concat([train.assign(_side=TRAIN), evals.assign(_side=EVAL)], ignore_index=True)
    lo, hi = _recording_bounds(both)
    win = window_frames(both["frame_index"].to_numpy(dtype=np.int64), lo, hi, stride)
    rec = (both["subject_id"].astype(str) + "/" + both["scene_id"].astype(str)).to_numpy()
    is_eval = (both["_side"] == EVAL).to_numpy()
    clip_of = both["clip_id"].astype(str).to_numpy()
    sample = both["sample_id"].astype(str).to_numpy()
    problems: list[str] = []
    for r in np.unique(rec):
        idx = np.flatnonzero(rec == r)
        top = int(win[idx].max()) + (clip_len or 0) + 1
        # forbidden[s]: frames of side s's clips and of its windows (the other side may use none)
        forbidden = {}
        for s_eval in (False, True):
            mask = np.zeros(top, dtype=bool)
            rows = idx[is_eval[idx] == s_eval]
            mask[win[rows].reshape(-1)] = True
            for cid in np.unique(clip_of[rows]):
                in_clip = rows[clip_of[rows] == cid]
                if clip_len:
                    c = int(cid.rsplit("#", 1)[1])
                    mask[c * clip_len : (c + 1) * clip_len] = True
                else:
                    mask[int(win[in_clip].min()) : int(win[in_clip].max()) + 1] = True
            forbidden[s_eval] = mask
        for i in idx:
            hits = forbidden[not is_eval[i]][win[i]]
            if hits.any():
                s, other = (EVAL, TRAIN) if is_eval[i] else (TRAIN, EVAL)
                frames = ", ".join(str(int(f)) for f in sorted(set(win[i][hits].tolist())))
                problems.append(
                    f"{s} sample {sample[i]}: window frame(s) {frames} inside {other} clips or {other} windows"
                )
    return problems


__all__ = [
    "SplitConfig",
    "check_split",
    "format_report",
    "hash_unit",
    "load_split_config",
    "split_manifest",
]
