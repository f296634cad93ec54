"""A tiny SHOW3D mirror written by hand in the official layout, independently of
``show3d-kit synth``: the "mirror that the kit did not write" of the tests.

It holds the awkward cases of FORMAT.md on purpose: untracked frames (in either
view), confidences of exactly 0.5, null landmarks, absent hand keys, frames
without an object pose, low object confidence, and ``t`` given as 3x1.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from show3d_kit.data.glb import write_glb

SUBJECT = "TST001"
SCENES = ("mug_pick-up_ab12", "mug_inspecting_cd34")
ALIAS = "mug"
N_FRAMES = 36
W, H = 32, 40


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random proper rotation (shared by the tests)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def mesh(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random closed-ish blob of 300 vertices, mm."""
    v = rng.normal(size=(300, 3))
    v = v / np.linalg.norm(v, axis=1, keepdims=True) * rng.uniform(30, 60, size=(300, 1))
    faces = rng.integers(0, 300, size=(200, 3))
    return v.astype(np.float32).astype(np.float64), faces


def write(root: Path, seed: int = 0) -> dict:
    """Write the mirror under ``root``; return what the tests need to know."""
    rng = np.random.default_rng(seed)
    verts, faces = mesh(rng)
    write_glb(root / "objects" / f"{ALIAS}.glb", verts, faces)
    manifest = []
    for si, scene in enumerate(SCENES):
        sdir = root / "scenes" / SUBJECT / scene
        (sdir / "camera_calibration").mkdir(parents=True)
        (sdir / "metadata").mkdir(parents=True)
        for view in ("headset0", "headset1"):
            vw = cv2.VideoWriter(
                str(sdir / f"{view}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 60, (W, H)
            )
            for f in range(N_FRAMES):
                img = np.full((H, W, 3), (f * 7 + (view == "headset1") * 100) % 256, np.uint8)
                vw.write(img)
            vw.release()
            by_index = {}
            for f in range(N_FRAMES):
                T = np.eye(4)
                T[:3, :3] = random_rotation(rng)
                T[:3, 3] = rng.normal(size=3) * 50 + (0 if view == "headset0" else 100)
                synth = (view == "headset0" and f == 12) or (view == "headset1" and f == 18)
                by_index[str(f)] = {"T_WorldFromCamera": T.tolist(), "is_synthesized": synth}
            calib = {
                "DistortionModel": "PinholePlane",
                "fx": 30.0,
                "fy": 30.0,
                "cx": 15.5,
                "cy": 19.5,
                "ImageSizeX": W,
                "ImageSizeY": H,
                "T_WorldFromCamera_by_index": by_index,
            }
            (sdir / "camera_calibration" / f"{view}.json").write_text(json.dumps(calib))
        (sdir / "metadata" / "frame_info.json").write_text(
            json.dumps({"fps": 60, "num_frames": N_FRAMES})
        )

        poses = {}
        hands = {}
        for f in range(N_FRAMES):
            R = random_rotation(rng)
            t = rng.normal(size=3) * 100
            conf_obj = 0.9
            if f == 24:
                conf_obj = 0.5  # exactly 0.5: not valid
            if f != 30:  # frame 30: no object pose at all
                poses[str(f)] = {
                    "confidence": conf_obj,
                    "R": R.tolist(),
                    "t": [[x] for x in t] if si == 1 else t.tolist(),
                }
            entry = {}
            for key in ("0", "1"):
                if key == "1" and f == 6:
                    continue  # absent right hand key
                lm = (rng.normal(size=(21, 3)) * 40 + t).tolist()
                conf = 0.95
                if key == "0" and f == 0:
                    conf = 0.5  # exactly 0.5: no target
                if key == "0" and f == 6:
                    lm = None  # null landmarks
                entry[key] = {"confidence": conf, "landmarks_3d_mm": lm}
            hands[str(f)] = {"hand_poses": entry}
        pdir = root / "object_pose" / "v1" / "scenes" / SUBJECT / scene
        pdir.mkdir(parents=True)
        (pdir / "object_pose.json").write_text(json.dumps(poses))
        hdir = root / "hand_pose" / "v2" / "scenes" / SUBJECT / scene
        hdir.mkdir(parents=True)
        (hdir / "hand_pose.json").write_text(json.dumps(hands))
        manifest.append({"object_alias": ALIAS, "scene_id": scene, "subject_id": SUBJECT})
    (root / "train_manifest.jsonl").write_text("".join(json.dumps(m) + "\n" for m in manifest))
    return {"vertices_mm": verts, "manifest": root / "train_manifest.jsonl"}


def official_labels(
    root: Path, vertices_mm: np.ndarray, fps: int, view_rule: str
) -> dict[str, dict]:
    """The label rule as FORMAT.md states it, written as plainly as possible
    (json, matmul, argmin), independent of the kit's implementation."""
    step = 60 // fps
    out: dict[str, dict] = {}
    for scene in SCENES:
        sdir = root / "scenes" / SUBJECT / scene
        c0 = json.loads((sdir / "camera_calibration" / "headset0.json").read_text())[
            "T_WorldFromCamera_by_index"
        ]
        c1 = json.loads((sdir / "camera_calibration" / "headset1.json").read_text())[
            "T_WorldFromCamera_by_index"
        ]
        poses = json.loads(
            (root / "object_pose/v1/scenes" / SUBJECT / scene / "object_pose.json").read_text()
        )
        hands = json.loads(
            (root / "hand_pose/v2/scenes" / SUBJECT / scene / "hand_pose.json").read_text()
        )
        for key in sorted(c0, key=int):
            f = int(key)
            if f % step:
                continue
            sid = f"{SUBJECT}/{scene}:{f:06d}"
            untracked = c0[key]["is_synthesized"] or (
                view_rule == "both" and c1[key]["is_synthesized"]
            )
            row = {"left_to_object": None, "right_to_object": None}
            pose = poses.get(key)
            if not untracked and pose is not None and pose["confidence"] > 0.5:
                R = np.array(pose["R"], dtype=float)
                t = np.array(pose["t"], dtype=float).reshape(3)
                posed = vertices_mm @ R.T + t
                for hk, name in (("0", "left_to_object"), ("1", "right_to_object")):
                    h = hands.get(key, {}).get("hand_poses", {}).get(hk)
                    if h is None or h["landmarks_3d_mm"] is None or not h["confidence"] > 0.5:
                        continue
                    p = np.array(h["landmarks_3d_mm"], dtype=float)
                    d = np.linalg.norm(posed[None] - p[:, None], axis=2)
                    row[name] = posed[np.argmin(d, axis=1)] - p
            out[sid] = row
    return out
