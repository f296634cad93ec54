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
from scipy.spatial.transform import Rotation, Slerp

from show3d_kit.constants import NUM_JOINTS, WRIST
from show3d_kit.data.glb import Mesh
from show3d_kit.data.synth.config import SynthConfig
from show3d_kit.data.synth.grasp import UP, Grasp, frame_from_x, plan_grasp
from show3d_kit.data.synth.hands import HandModel, joints_local, joints_world
from show3d_kit.data.synth.headset import camera_poses
from show3d_kit.data.synth.objects import rest_rotation

LEFT, RIGHT = 0, 1
#: Frame rate of the motion (its smooth noise is in Hz).
_FPS = 60.0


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


@dataclass(frozen=True)
class _Phases:
    """Frame times (fractional) of the interaction's keyframes, in order."""

    approach: float  # the active hand reaches its grasp pose
    close: float  # fingers closed: from here the hand moves with the object
    up: float  # the object is lifted
    hold: float  # the object is held, turned
    down: float  # the object is back on the table
    open: float  # fingers open: the hand leaves
    away: float  # the hand is back at rest


def _draw_phases(rng: np.random.Generator, n: int) -> _Phases:
    """Keyframe times at fixed fractions of the recording, each jittered by up to 2.5 %."""
    jitter = rng.uniform(-0.025, 0.025, size=7) * n
    times = np.array([0.20, 0.28, 0.42, 0.58, 0.72, 0.78, 0.95]) * n + np.sort(jitter)
    return _Phases(*times)


def _object_rest_pose(
    rng: np.random.Generator, alias: str, vertices_mm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(R0, t0_mm): the object standing on the table, turned about z, in front of the head."""
    R0 = _rot_z(rng.uniform(-np.pi, np.pi)) @ rest_rotation(alias)
    t0 = np.array(
        [rng.uniform(-50.0, 50.0), rng.uniform(300.0, 360.0), _rest_height(vertices_mm, R0)]
    )
    return R0, t0


def _object_path(
    rng: np.random.Generator,
    action: str,
    vertices_mm: np.ndarray,
    R0: np.ndarray,
    t0: np.ndarray,
    ph: _Phases,
    n: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame (R_obj, t_obj_mm): at rest, lifted and turned, put down (moved for "moving-around")."""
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
    t_end[2] = _rest_height(vertices_mm, R_end)
    return _keyframes(
        [ph.close, ph.up, ph.hold, ph.down],
        [R0, R_up, R_hold, R_end],
        [t0, c_up, c_up + rng.uniform(-25, 25, size=3), t_end],
        n,
    )


def _rest_poses(
    rng: np.random.Generator, t0: np.ndarray
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Both hands' rest (rotation, wrist position mm), left then right: beside and before the object."""
    rest_R, rest_p = [], []
    for h in (LEFT, RIGHT):
        side = -1.0 if h == LEFT else 1.0
        psi = np.deg2rad(rng.uniform(10.0, 35.0))
        fwd = np.array([-side * np.sin(psi), np.cos(psi), -0.15])
        rest_R.append(frame_from_x(fwd, UP))
        rest_p.append(
            np.array(
                [
                    t0[0] + side * rng.uniform(150, 200),
                    t0[1] - rng.uniform(110, 160),
                    rng.uniform(45, 85),
                ]
            )
        )
    return rest_R, rest_p


def _active_hand_pose(
    rng: np.random.Generator,
    ph: _Phases,
    rest_R: np.ndarray,
    rest_p: np.ndarray,
    grasp: Grasp,
    R0: np.ndarray,
    t0: np.ndarray,
    R_obj: np.ndarray,
    t_obj: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame (R, wrist mm): rest -> grasp, attached to the object, -> a new rest pose."""
    n = len(R_obj)
    T_obj_hand = np.eye(4)
    T_obj_hand[:3, :3] = R0.T @ grasp.R_world_hand
    T_obj_hand[:3, 3] = R0.T @ (grasp.wrist_mm - t0)
    f = np.arange(n, dtype=np.float64)
    attached_R = R_obj @ T_obj_hand[:3, :3]
    attached_p = np.einsum("tij,j->ti", R_obj, T_obj_hand[:3, 3]) + t_obj
    rest2_p = rest_p + rng.uniform(-40, 40, size=3) * np.array([1, 1, 0.3])
    R_a, p_a = _keyframes(
        [0.0, ph.approach], [rest_R, grasp.R_world_hand], [rest_p, grasp.wrist_mm], n
    )
    R_b, p_b = _keyframes(
        [ph.open, ph.away], [attached_R[-1], rest_R], [attached_p[-1], rest2_p], n
    )
    # lift over the table on the way there and back
    p_a[:, 2] += 45.0 * np.sin(np.pi * np.clip(f / ph.approach, 0, 1))
    p_b[:, 2] += 45.0 * np.sin(np.pi * np.clip((f - ph.open) / (ph.away - ph.open), 0, 1))
    phase_a = f < ph.close
    phase_b = f >= ph.open
    R = np.where(phase_a[:, None, None], R_a, np.where(phase_b[:, None, None], R_b, attached_R))
    p = np.where(phase_a[:, None], p_a, np.where(phase_b[:, None], p_b, attached_p))
    return R, p


def _active_hand_flex(
    ph: _Phases, n: int, idle_flex: np.ndarray, grasp_flex: np.ndarray
) -> np.ndarray:
    """(n, 5) flexion: idle, opens on the approach, closes to the grasp, opens again and relaxes."""
    f = np.arange(n, dtype=np.float64)
    open_w = ease((f - 0.5 * ph.approach) / (0.5 * ph.approach)) * (
        1.0 - ease((f - ph.approach) / (ph.close - ph.approach))
    )
    close_w = ease((f - ph.approach) / (ph.close - ph.approach)) * (
        1.0 - ease((f - ph.open) / (0.5 * (ph.away - ph.open)))
    )
    return (
        idle_flex[None] * (1.0 - open_w - close_w)[:, None]
        + 0.05 * open_w[:, None]
        + grasp_flex[None] * close_w[:, None]
    )


def _idle_hand_motion(
    rng: np.random.Generator,
    ph: _Phases,
    n: int,
    action: str,
    t0: np.ndarray,
    rest_p: np.ndarray,
    idle_flex: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame (wrist mm, flexion) of the idle hand: drifts, sometimes reaches towards the object and back."""
    f = np.arange(n, dtype=np.float64)
    reach = rng.uniform(0.1, 0.5) if action != "pick-up-put-down" else rng.uniform(0.0, 0.25)
    toward = (t0 - rest_p) * np.array([1.0, 1.0, 0.0]) * reach
    w_reach = ease((f - ph.up) / (ph.hold - ph.up)) * (
        1.0 - ease((f - ph.down) / (ph.away - ph.down))
    )
    p = rest_p + w_reach[:, None] * toward + smooth_noise(rng, n, 3, 25.0, _FPS)
    flex = idle_flex[None] + smooth_noise(rng, n, 5, 0.12, _FPS) + 0.2 * w_reach[:, None]
    return p, flex


def _joints_above_table(
    hands: tuple[HandModel, HandModel], flex: np.ndarray, hand_R: np.ndarray, hand_p: np.ndarray
) -> np.ndarray:
    """(2, T, 21, 3) world joints, each frame's hand raised so that its skin stays above the table."""
    joints = np.zeros((2, hand_R.shape[1], NUM_JOINTS, 3))
    for h in (LEFT, RIGHT):
        joints[h] = joints_world(joints_local(hands[h], flex[h], h == LEFT), hand_R[h], hand_p[h])
        # keep the skin above the table (about a finger radius)
        deficit = np.maximum(0.0, 9.0 - joints[h][..., 2].min(axis=1))
        joints[h][..., 2] += deficit[:, None]
    return joints


def _head_cameras(
    rng: np.random.Generator,
    config: SynthConfig,
    t0: np.ndarray,
    t_obj: np.ndarray,
    wrist_active: np.ndarray,
) -> np.ndarray:
    """(2, T, 4, 4) camera poses: the head sways and looks at the object and the active hand."""
    n = len(t_obj)
    head = np.array([0.3 * t0[0], t0[1] - rng.uniform(260.0, 310.0), rng.uniform(360.0, 410.0)])
    head = head[None] + smooth_noise(rng, n, 3, 1.0, _FPS) * np.array([22.0, 15.0, 10.0])
    gaze = 0.7 * t_obj + 0.3 * wrist_active + smooth_noise(rng, n, 3, 30.0, _FPS)
    # follow the gaze with a lag of about 0.1 s (a causal exponential filter)
    lagged = np.empty_like(gaze)
    lagged[0] = gaze[0]
    for i in range(1, n):
        lagged[i] = 0.88 * lagged[i - 1] + 0.12 * gaze[i]
    roll = np.deg2rad(smooth_noise(rng, n, 1, 3.0, _FPS)[:, 0])
    return camera_poses(config, head, lagged, roll)


def make_recording(
    config: SynthConfig,
    alias: str,
    action: str,
    mesh: Mesh,
    hands: tuple[HandModel, HandModel],
    rng: np.random.Generator,
) -> RecordingTruth:
    """Draw the motion of one recording (see the module docstring).

    The draws from ``rng`` happen in a fixed order (object, phases, hands, head):
    a seed gives the same recording.
    """
    n = config.frames_per_recording
    v = mesh.vertices_mm
    R0, t0 = _object_rest_pose(rng, alias, v)
    ph = _draw_phases(rng, n)
    R_obj, t_obj = _object_path(rng, action, v, R0, t0, ph, n)

    active = int(rng.integers(0, 2))
    other = 1 - active
    rest_R, rest_p = _rest_poses(rng, t0)
    grasp = plan_grasp(rng, alias, hands[active], active == LEFT, R0, t0, rest_p[active], v)
    hand_R = np.zeros((2, n, 3, 3))
    hand_p = np.zeros((2, n, 3))
    flex = np.zeros((2, n, 5))
    hand_R[active], hand_p[active] = _active_hand_pose(
        rng, ph, rest_R[active], rest_p[active], grasp, R0, t0, R_obj, t_obj
    )
    idle_flex = rng.uniform(0.15, 0.35, size=5)
    flex[active] = _active_hand_flex(ph, n, idle_flex, grasp.flex)
    hand_R[other] = rest_R[other]
    hand_p[other], flex[other] = _idle_hand_motion(rng, ph, n, action, t0, rest_p[other], idle_flex)
    # small tremor on both hands
    hand_p += np.stack([smooth_noise(rng, n, 3, 3.0, _FPS) for _ in range(2)])
    flex[active] += smooth_noise(rng, n, 5, 0.04, _FPS)
    flex = np.clip(flex, 0.0, 1.0)
    joints = _joints_above_table(hands, flex, hand_R, hand_p)

    T_cam = _head_cameras(rng, config, t0, t_obj, joints[active][:, WRIST])
    return RecordingTruth(
        n_frames=n,
        R_obj=R_obj,
        t_obj_mm=t_obj,
        hand_R=hand_R,
        joints_mm=joints,
        T_world_from_cam=T_cam,
        active_hand=active,
    )
