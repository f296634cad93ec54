"""One recording's true motion: the object, both hands and the headset, per frame.

A recording is an interaction with one object resting on the table (``z = 0``):
one hand (the active one) approaches it, grasps it (fingertips near the
surface), lifts and turns it, puts it down and leaves; the other hand idles
nearby and drifts, sometimes towards the object. Joint to object distances
thus range from contact to about 25 cm. The head follows the action smoothly.
Everything is a smooth function of time drawn from the recording's generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation, Slerp

from show3d_kit.constants import NUM_JOINTS, PALM_CENTER, WRIST
from show3d_kit.data.glb import Mesh
from show3d_kit.data.synth.config import SynthConfig
from show3d_kit.data.synth.hands import HandModel, joints_local, joints_world
from show3d_kit.data.synth.headset import camera_poses
from show3d_kit.data.synth.objects import rest_rotation

LEFT, RIGHT = 0, 1
#: Objects grasped from above (flat or lying), the others from the side.
_TOP_GRASP = ("keyboard", "dumbbell")


@dataclass(frozen=True)
class RecordingTruth:
    """The true scene of one recording; hands indexed 0 = left, 1 = right."""

    n_frames: int
    R_obj: np.ndarray  # (T, 3, 3) world from object
    t_obj_mm: np.ndarray  # (T, 3)
    hand_R: np.ndarray  # (2, T, 3, 3) world from hand
    joints_mm: np.ndarray  # (2, T, 21, 3) world
    T_world_from_cam: np.ndarray  # (2, T, 4, 4)
    active_hand: int


def ease(x: np.ndarray) -> np.ndarray:
    """Smooth 0 -> 1 ramp (cosine), clamped outside [0, 1]."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0.0, 1.0))


def smooth_noise(
    rng: np.random.Generator, n: int, dims: int, amplitude: float, fps: float
) -> np.ndarray:
    """``(n, dims)`` sum of three random sinusoids per dimension (0.1 to 0.8 Hz), peak about ``amplitude``."""
    t = np.arange(n) / fps
    out = np.zeros((n, dims))
    for _ in range(3):
        f = rng.uniform(0.1, 0.8, size=dims)
        ph = rng.uniform(0.0, 2.0 * np.pi, size=dims)
        out += np.sin(2.0 * np.pi * f[None] * t[:, None] + ph[None]) / 3.0
    return amplitude * out


def _frame(x_axis: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """Rotation with columns (x, y, z): ``x`` given, ``z`` as close to ``z_hint`` as orthogonality allows."""
    x = x_axis / np.linalg.norm(x_axis)
    z = z_hint - (z_hint @ x) * x
    z /= np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def _rot_z(angle: float) -> np.ndarray:
    return Rotation.from_rotvec([0.0, 0.0, angle]).as_matrix()


def _keyframes(
    times: list[float], Rs: list[np.ndarray], ts: list[np.ndarray], n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame (R, t) eased between keyframes at frame times ``times`` (held outside)."""
    f = np.arange(n, dtype=np.float64)
    R_out = np.zeros((n, 3, 3))
    t_out = np.zeros((n, 3))
    R_out[:] = Rs[0]
    t_out[:] = ts[0]
    for k in range(len(times) - 1):
        a, b = times[k], times[k + 1]
        sel = f >= a
        w = ease((f[sel] - a) / max(b - a, 1e-9))
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([Rs[k], Rs[k + 1]])))
        R_out[sel] = slerp(w).as_matrix()
        t_out[sel] = (1.0 - w)[:, None] * ts[k] + w[:, None] * ts[k + 1]
    return R_out, t_out


def _rest_height(vertices_mm: np.ndarray, R: np.ndarray) -> float:
    return float(-(vertices_mm @ R.T)[:, 2].min())


def _fit_grasp(
    model: HandModel,
    left: bool,
    flex: np.ndarray,
    R_hand: np.ndarray,
    palm_start: np.ndarray,
    approach: np.ndarray,
    tree: cKDTree,
    gap_mm: float,
) -> np.ndarray:
    """Wrist position: slide the hand along ``approach`` until its nearest joint is ``gap_mm`` from a vertex."""
    local = joints_local(model, flex[None], left)[0]
    wrist = palm_start - R_hand @ local[PALM_CENTER]
    for _ in range(6):
        pts = local @ R_hand.T + wrist
        d, _ = tree.query(pts)
        step = float(d.min()) - gap_mm
        if abs(step) < 0.5:
            break
        wrist = wrist + step * approach
    return wrist


def make_recording(
    config: SynthConfig,
    alias: str,
    action: str,
    mesh: Mesh,
    hands: tuple[HandModel, HandModel],
    rng: np.random.Generator,
) -> RecordingTruth:
    """Draw the motion of one recording (see the module docstring)."""
    n = config.frames_per_recording
    fps = 60.0
    v = mesh.vertices_mm
    # --- object at rest, then lifted, turned and put down -------------------
    R0 = _rot_z(rng.uniform(-np.pi, np.pi)) @ rest_rotation(alias)
    t0 = np.array([rng.uniform(-50.0, 50.0), rng.uniform(300.0, 360.0), _rest_height(v, R0)])
    jitter = rng.uniform(-0.025, 0.025, size=7) * n
    k_app, k_close, k_up, k_hold, k_down, k_open, k_away = np.array(
        [0.20, 0.28, 0.42, 0.58, 0.72, 0.78, 0.95]
    ) * n + np.sort(jitter)
    lift = np.array([rng.uniform(-30, 30), rng.uniform(-50, 0), rng.uniform(80.0, 140.0)])
    turn1 = Rotation.from_rotvec(rng.normal(size=3) * np.deg2rad(12.0)).as_matrix()
    turn2 = np.eye(3)
    R_end = _rot_z(rng.uniform(-0.3, 0.3)) @ R0
    t_end = t0.copy()
    if action == "inspecting":
        ax = rng.normal(size=3)
        turn1 = Rotation.from_rotvec(
            ax / np.linalg.norm(ax) * np.deg2rad(rng.uniform(35, 60))
        ).as_matrix()
        ax2 = rng.normal(size=3)
        turn2 = Rotation.from_rotvec(
            ax2 / np.linalg.norm(ax2) * np.deg2rad(rng.uniform(20, 40))
        ).as_matrix()
    elif action == "moving-around":
        lift[:2] += rng.uniform(-80, 80, size=2)
        t_end[:2] += rng.uniform(-90, 90, size=2)
        R_end = _rot_z(rng.uniform(-0.8, 0.8)) @ R0
    c_up = t0 + lift
    R_up = turn1 @ R0
    R_hold = turn2 @ R_up
    t_end[2] = _rest_height(v, R_end)
    R_obj, t_obj = _keyframes(
        [k_close, k_up, k_hold, k_down],
        [R0, R_up, R_hold, R_end],
        [t0, c_up, c_up + rng.uniform(-25, 25, size=3), t_end],
        n,
    )
    tree0 = cKDTree(v @ R0.T + t0)

    # --- hands: rest poses ---------------------------------------------------
    active = int(rng.integers(0, 2))
    up = np.array([0.0, 0.0, 1.0])
    rest_R, rest_p = [], []
    for h in (LEFT, RIGHT):
        side = -1.0 if h == LEFT else 1.0
        psi = np.deg2rad(rng.uniform(10.0, 35.0))
        fwd = np.array([-side * np.sin(psi), np.cos(psi), -0.15])
        rest_R.append(_frame(fwd, up))
        rest_p.append(
            np.array(
                [
                    t0[0] + side * rng.uniform(150, 200),
                    t0[1] - rng.uniform(110, 160),
                    rng.uniform(45, 85),
                ]
            )
        )
    # --- the active hand's grasp, in the object's rest pose -------------------
    left = active == LEFT
    model = hands[active]
    grasp_flex = np.concatenate([[rng.uniform(0.4, 0.7)], rng.uniform(0.45, 0.8, size=4)])
    side = -1.0 if left else 1.0
    if alias in _TOP_GRASP:
        approach = np.array([0.0, 0.0, -1.0])
        if alias == "dumbbell":
            axis_w = R0[:, 2]
            fingers = np.cross(up, axis_w)
            fingers *= np.sign(fingers[1]) or 1.0
            along = axis_w * rng.uniform(-25, 25)
        else:
            long_w = R0[:, 0]
            along = long_w * np.sign(long_w[0] * side or 1.0) * rng.uniform(40, 80)
            fingers = np.array([-side * 0.4, 1.0, 0.0])
        R_g = _frame(fingers, up)
        palm_start = t0 + along + np.array([0.0, 0.0, 120.0])
    else:
        to_obj = t0[:2] - rest_p[active][:2]
        ang = np.arctan2(to_obj[1], to_obj[0]) + np.deg2rad(rng.uniform(-25, 25))
        approach = np.array([np.cos(ang), np.sin(ang), 0.0])
        thumb_w = up * (1.0 if not left else -1.0) + rng.normal(size=3) * 0.15
        z_h = -approach
        y_h = thumb_w - (thumb_w @ z_h) * z_h
        y_h /= np.linalg.norm(y_h)
        R_g = np.stack([np.cross(y_h, z_h), y_h, z_h], axis=-1)
        height = t0[2] + rng.uniform(-0.15, 0.2) * 2 * t0[2]
        palm_start = np.array([t0[0], t0[1], height]) - approach * 150.0
    wrist_g = _fit_grasp(
        model, left, grasp_flex, R_g, palm_start, approach, tree0, rng.uniform(5.0, 11.0)
    )
    T_obj_hand = np.eye(4)
    T_obj_hand[:3, :3] = R0.T @ R_g
    T_obj_hand[:3, 3] = R0.T @ (wrist_g - t0)

    f = np.arange(n, dtype=np.float64)
    hand_R = np.zeros((2, n, 3, 3))
    hand_p = np.zeros((2, n, 3))
    flex = np.zeros((2, n, 5))
    # the active hand: rest -> grasp, attached to the object, -> a new rest pose
    attached_R = R_obj @ T_obj_hand[:3, :3]
    attached_p = np.einsum("tij,j->ti", R_obj, T_obj_hand[:3, 3]) + t_obj
    rest2_p = rest_p[active] + rng.uniform(-40, 40, size=3) * np.array([1, 1, 0.3])
    R_a, p_a = _keyframes([0.0, k_app], [rest_R[active], R_g], [rest_p[active], wrist_g], n)
    R_b, p_b = _keyframes(
        [k_open, k_away], [attached_R[-1], rest_R[active]], [attached_p[-1], rest2_p], n
    )
    arc_a = 45.0 * np.sin(np.pi * np.clip(f / k_app, 0, 1))
    arc_b = 45.0 * np.sin(np.pi * np.clip((f - k_open) / (k_away - k_open), 0, 1))
    p_a[:, 2] += arc_a
    p_b[:, 2] += arc_b
    phase_a = f < k_close
    phase_b = f >= k_open
    hand_R[active] = np.where(
        phase_a[:, None, None], R_a, np.where(phase_b[:, None, None], R_b, attached_R)
    )
    hand_p[active] = np.where(phase_a[:, None], p_a, np.where(phase_b[:, None], p_b, attached_p))
    idle_flex = rng.uniform(0.15, 0.35, size=5)
    open_w = ease((f - 0.5 * k_app) / (0.5 * k_app)) * (1.0 - ease((f - k_app) / (k_close - k_app)))
    close_w = ease((f - k_app) / (k_close - k_app)) * (
        1.0 - ease((f - k_open) / (0.5 * (k_away - k_open)))
    )
    flex[active] = (
        idle_flex[None] * (1.0 - open_w - close_w)[:, None]
        + 0.05 * open_w[:, None]
        + grasp_flex[None] * close_w[:, None]
    )
    # the idle hand: drifts, sometimes reaches towards the object and back
    other = 1 - active
    reach = rng.uniform(0.1, 0.5) if action != "pick-up-put-down" else rng.uniform(0.0, 0.25)
    toward = (t0 - rest_p[other]) * np.array([1.0, 1.0, 0.0]) * reach
    w_reach = ease((f - k_up) / (k_hold - k_up)) * (1.0 - ease((f - k_down) / (k_away - k_down)))
    hand_R[other] = rest_R[other]
    hand_p[other] = rest_p[other] + w_reach[:, None] * toward + smooth_noise(rng, n, 3, 25.0, fps)
    flex[other] = idle_flex[None] + smooth_noise(rng, n, 5, 0.12, fps) + 0.2 * w_reach[:, None]
    # small tremor on both hands
    hand_p += np.stack([smooth_noise(rng, n, 3, 3.0, fps) for _ in range(2)])
    flex[active] += smooth_noise(rng, n, 5, 0.04, fps)
    flex = np.clip(flex, 0.0, 1.0)

    joints = np.zeros((2, n, NUM_JOINTS, 3))
    for h in (LEFT, RIGHT):
        joints[h] = joints_world(joints_local(hands[h], flex[h], h == LEFT), hand_R[h], hand_p[h])
        # keep the skin above the table (about a finger radius)
        deficit = np.maximum(0.0, 9.0 - joints[h][..., 2].min(axis=1))
        joints[h][..., 2] += deficit[:, None]

    # --- the head -------------------------------------------------------------
    head = np.array([0.3 * t0[0], t0[1] - rng.uniform(260.0, 310.0), rng.uniform(360.0, 410.0)])
    head = head[None] + smooth_noise(rng, n, 3, 1.0, fps) * np.array([22.0, 15.0, 10.0])
    wrist_active = joints[active][:, WRIST]
    gaze = 0.7 * t_obj + 0.3 * wrist_active + smooth_noise(rng, n, 3, 30.0, fps)
    # follow the gaze with a lag of about 0.1 s (a causal exponential filter)
    lagged = np.empty_like(gaze)
    lagged[0] = gaze[0]
    for i in range(1, n):
        lagged[i] = 0.88 * lagged[i - 1] + 0.12 * gaze[i]
    roll = np.deg2rad(smooth_noise(rng, n, 1, 3.0, fps)[:, 0])
    T_cam = camera_poses(config, head, lagged, roll)
    return RecordingTruth(
        n_frames=n,
        R_obj=R_obj,
        t_obj_mm=t_obj,
        hand_R=hand_R,
        joints_mm=joints,
        T_world_from_cam=T_cam,
        active_hand=active,
    )
