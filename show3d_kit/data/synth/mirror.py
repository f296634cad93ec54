"""Write a synthetic SHOW3D mirror in the official layout (docs/format.md "A mirror on
disk"), plus its truth file.

``generate_mirror(out_dir, config, seed)`` draws subjects, objects and
recordings, the true motion of each, the messy and the inconsistent
annotations, renders both headset videos and writes:

- the official per-recording files (:mod:`show3d_kit.data.synth.layout`),
- ``objects/<alias>.glb`` (procedural, or copied from ``meshes_dir``),
- ``train_manifest.jsonl`` (training recordings) and ``test_manifest.jsonl``
  (every ``test_stride``-th frame of the held-out test subject's recordings),
  in the official manifests' formats,
- ``synth_truth.json``: the seed, the resolved config and the list of
  inconsistent annotations (read by the cleaning scorer only).

Deterministic by seed: every random draw comes from a generator spawned from
``seed`` for one purpose and one recording, so the JSON files are byte-identical
and the decoded frames identical, whatever the number of worker processes.
The whole mirror is written atomically.
"""

from __future__ import annotations

import math
import multiprocessing
import shutil
import string
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from show3d_kit import strict_json
from show3d_kit.atomic import atomic_dir
from show3d_kit.config import to_dict
from show3d_kit.constants import make_sample_id
from show3d_kit.data.glb import Mesh, read_glb, write_glb
from show3d_kit.data.synth.config import SynthConfig
from show3d_kit.data.synth.corrupt import (
    KINDS,
    Annotations,
    add_messy,
    apply_inconsistency,
    clean_annotations,
    eligible_frames,
    has_target,
    plan_inconsistencies,
)
from show3d_kit.data.synth.hands import HandModel, make_hand_model
from show3d_kit.data.synth.headset import intrinsics
from show3d_kit.data.synth.layout import VideoPair, write_annotations
from show3d_kit.data.synth.motion import RecordingTruth, make_recording
from show3d_kit.data.synth.objects import procedural_mesh
from show3d_kit.data.synth.render import Background, TableTexture, render_view
from show3d_kit.data.synth.scene import frame_points, make_surfaces
from show3d_kit.errors import KitError
from show3d_kit.ownership import check_replaceable_folder
from show3d_kit.progress import progress_bar

TRUTH_FILE = "synth_truth.json"
TRAIN_MANIFEST = "train_manifest.jsonl"
TEST_MANIFEST = "test_manifest.jsonl"


@dataclass(frozen=True)
class Recording:
    """One planned recording: who, what, its true motion and its annotations."""

    index: int
    subject_id: str
    scene_id: str
    alias: str
    is_test: bool
    truth: RecordingTruth
    ann: Annotations
    hands: tuple[HandModel, HandModel]
    skin_tone: float
    render_seed: np.random.SeedSequence


def _subject_ids(rng: np.random.Generator, n: int) -> list[str]:
    out: list[str] = []
    while len(out) < n:
        name = (
            "".join(rng.choice(list(string.ascii_uppercase), size=3))
            + f"{int(rng.integers(0, 1000)):03d}"
        )
        if name not in out:
            out.append(name)
    return out


def load_meshes(aliases: tuple[str, ...], meshes_dir: Path | None) -> dict[str, Mesh]:
    """Procedural meshes, or the ``<alias>.glb`` files of ``meshes_dir``."""
    out = {}
    for alias in aliases:
        if meshes_dir is None:
            out[alias] = procedural_mesh(alias)
        else:
            path = Path(meshes_dir) / f"{alias}.glb"
            if not path.is_file():
                raise KitError(
                    f"no mesh for object {alias!r} (expected {alias}.glb)", path=meshes_dir
                )
            out[alias] = read_glb(path)
    return out


def plan_mirror(
    config: SynthConfig, seed: int, meshes: dict[str, Mesh]
) -> tuple[list[Recording], list[dict]]:
    """Every recording's motion and annotations, with the inconsistencies applied; and their truth rows."""
    n_train, n_test = config.train_recordings, config.test_recordings
    root = np.random.SeedSequence(seed)
    plan_ss, *rec_ss = root.spawn(1 + n_train + n_test)
    rng = np.random.default_rng(plan_ss)
    n_subjects = config.train_subjects + (1 if n_test else 0)
    subjects = _subject_ids(rng, n_subjects)
    models = [make_hand_model(rng, config.hand_scale_spread) for _ in subjects]
    hand_pairs = [
        (m, m) for m in models
    ]  # one subject, one hand size (the left hand is its mirror)
    tones = rng.uniform(0.5, 0.72, size=n_subjects)
    n_obj = len(config.objects)
    recordings: list[Recording] = []
    scenes_seen: set[tuple[str, str]] = set()
    for r in range(n_train + n_test):
        is_test = r >= n_train
        if is_test:
            s = n_subjects - 1
            alias = config.objects[(2 * (r - n_train) + 1) % n_obj]
        else:
            s = r % config.train_subjects
            alias = config.objects[(r // config.train_subjects + 2 * s) % n_obj]
        action = config.actions[int(rng.integers(0, len(config.actions)))]
        while True:
            scene = f"{alias}_{action}_{int(rng.integers(0, 1 << 16)):04x}"
            if (subjects[s], scene) not in scenes_seen:
                scenes_seen.add((subjects[s], scene))
                break
        motion_ss, messy_ss, render_ss = rec_ss[r].spawn(3)
        truth = make_recording(
            config, alias, action, meshes[alias], hand_pairs[s], np.random.default_rng(motion_ss)
        )
        messy_rng = np.random.default_rng(messy_ss)
        ann = clean_annotations(
            truth, bool(messy_rng.random() < config.t_column_fraction), messy_rng
        )
        add_messy(ann, config, messy_rng)
        recordings.append(
            Recording(
                r,
                subjects[s],
                scene,
                alias,
                is_test,
                truth,
                ann,
                hand_pairs[s],
                float(tones[s]),
                render_ss,
            )
        )
    # inconsistencies, on training recordings only (the test subject's labels stay as tracked)
    train = [rec for rec in recordings if not rec.is_test]
    sampled_targets = sum(
        int(has_target(rec.ann, f).any())
        for rec in train
        for f in range(0, rec.truth.n_frames, config.test_stride)
    )
    per_kind = max(
        config.inconsistencies_min_per_kind,
        math.ceil(config.inconsistency_rate * sampled_targets / len(KINDS)),
    )
    candidates = {rec.index: eligible_frames(rec.ann, config) for rec in train}
    picks = plan_inconsistencies(candidates, per_kind, config, rng)
    truth_rows = []
    for r, frame, kind in sorted(picks):
        rec = recordings[r]
        scope = apply_inconsistency(rec.ann, frame, kind, rng)
        truth_rows.append(
            {
                "sample_id": make_sample_id(rec.subject_id, rec.scene_id, frame),
                "subject_id": rec.subject_id,
                "scene_id": rec.scene_id,
                "frame_index": int(frame),
                "scope": scope,
                "kind": kind,
            }
        )
    return recordings, truth_rows


#: Shared with forked workers: the table texture and the meshes of the mirror being written.
_TABLE: TableTexture | None = None
_MESHES: dict[str, Mesh] = {}


def _render_recording(args: tuple[Recording, SynthConfig, Path]) -> int:
    """Render and write one recording's videos and annotation files; returns its frame count."""
    rec, config, root = args
    assert _TABLE is not None
    intr = intrinsics(config)
    surf_ss, noise_ss = rec.render_seed.spawn(2)
    surf = make_surfaces(
        config,
        _MESHES[rec.alias],
        rec.hands,
        rec.skin_tone,
        1000 + rec.index,
        np.random.default_rng(surf_ss),
    )
    noise_rng = np.random.default_rng(noise_ss)
    noise_bank = noise_rng.normal(
        0.0, config.noise_sigma, size=(16, intr.height_px, intr.width_px)
    ).astype(np.float32)
    background = Background(intr, _TABLE)
    videos = VideoPair(root, rec.subject_id, rec.scene_id, intr)
    try:
        for f in range(rec.truth.n_frames):
            pts = frame_points(surf, rec.truth, f)
            for view in (0, 1):
                T = rec.truth.T_world_from_cam[view, f]  # the true pose, also in synthesized frames
                noise = noise_bank[int(noise_rng.integers(0, len(noise_bank)))]
                out = render_view(pts, T, intr, background.key(T), noise)
                videos.write(view, out.image)
    finally:
        videos.close()
    write_annotations(root, rec.subject_id, rec.scene_id, intr, rec.ann)
    return rec.truth.n_frames


def _write_jsonl(path: Path, rows: list[dict]) -> None:
    path.write_text(
        "".join(strict_json.dumps(row, sort_keys=True, indent=None) + "\n" for row in rows),
        encoding="utf-8",
    )


def generate_mirror(
    out_dir: str | Path,
    config: SynthConfig,
    seed: int,
    meshes_dir: str | Path | None = None,
    *,
    force: bool = False,
    workers: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """Write the synthetic mirror to ``out_dir`` (see the module docstring); returns a summary.

    ``workers`` > 1 renders recordings in parallel processes (same output).
    """
    global _TABLE
    start = time.perf_counter()
    out_dir = Path(out_dir)
    check_replaceable_folder(out_dir, "synth")  # never a folder the kit did not make
    if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
        raise KitError(
            "output folder exists and is not empty (use --force to replace it)", path=out_dir
        )
    meshes = load_meshes(config.objects, Path(meshes_dir) if meshes_dir is not None else None)
    recordings, truth_rows = plan_mirror(config, seed, meshes)
    _TABLE = TableTexture(np.random.default_rng(np.random.SeedSequence([seed, 7])))
    _MESHES.clear()
    _MESHES.update(meshes)
    with atomic_dir(out_dir, command="synth") as tmp:
        jobs = [(rec, config, tmp) for rec in recordings]
        bar = progress_bar(
            total=len(jobs), desc="synth: recordings", unit="rec", disable=not progress
        )
        if workers > 1:
            with multiprocessing.get_context("fork").Pool(workers) as pool:
                for _ in pool.imap_unordered(_render_recording, jobs):
                    bar.update()
        else:
            for job in jobs:
                _render_recording(job)
                bar.update()
        bar.close()
        objects_dir = tmp / "objects"
        objects_dir.mkdir()
        for alias, mesh in meshes.items():
            if meshes_dir is None:
                write_glb(objects_dir / f"{alias}.glb", mesh.vertices_mm, mesh.faces)
            else:
                shutil.copyfile(Path(meshes_dir) / f"{alias}.glb", objects_dir / f"{alias}.glb")
        _write_jsonl(
            tmp / TRAIN_MANIFEST,
            [
                {"object_alias": rec.alias, "scene_id": rec.scene_id, "subject_id": rec.subject_id}
                for rec in recordings
                if not rec.is_test
            ],
        )
        _write_jsonl(
            tmp / TEST_MANIFEST,
            [
                {
                    "frame_index": f,
                    "object_alias": rec.alias,
                    "sample_id": make_sample_id(rec.subject_id, rec.scene_id, f),
                    "scene_id": rec.scene_id,
                    "subject_id": rec.subject_id,
                }
                for rec in recordings
                if rec.is_test
                for f in range(0, rec.truth.n_frames, config.test_stride)
            ],
        )
        truth_doc = {
            "seed": int(seed),
            "config": _jsonable(to_dict(config)),
            "inconsistencies": truth_rows,
        }
        (tmp / TRUTH_FILE).write_text(
            strict_json.dumps(truth_doc, indent=1, sort_keys=True) + "\n", encoding="utf-8"
        )
    per_kind = {kind: sum(1 for row in truth_rows if row["kind"] == kind) for kind in KINDS}
    train = [rec for rec in recordings if not rec.is_test]
    sampled_targets = sum(
        int(has_target(rec.ann, f).any())
        for rec in train
        for f in range(0, rec.truth.n_frames, config.test_stride)
    )
    return {
        "out": str(out_dir),
        "seed": int(seed),
        "recordings": len(recordings),
        "train_recordings": len(train),
        "test_recordings": len(recordings) - len(train),
        "frames": int(sum(rec.truth.n_frames for rec in recordings)),
        "subjects": sorted({rec.subject_id for rec in recordings}),
        "test_subject": next((rec.subject_id for rec in recordings if rec.is_test), None),
        "objects": list(config.objects),
        "inconsistencies": per_kind,
        "sampled_train_targets": sampled_targets,
        "seconds": round(time.perf_counter() - start, 2),
    }


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value
