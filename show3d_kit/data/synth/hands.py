"""21-joint hands in UmeTrack order (docs/format.md "Joint order"): kinematics and skin.

The hand frame has its origin at the wrist: ``x`` points along the fingers,
``y`` to the thumb side of a right hand, ``z`` out of the back of the hand
(right-handed for a right hand). A left hand is the mirror image (``y -> -y``
in the hand frame), still placed by a proper rotation. Lengths are those of an
adult hand (wrist to middle tip about 18 cm), times a per-subject scale.

The skin is a set of capsules around the bones (:data:`constants.BONES` plus
the palm and a piece of forearm) and spheres at the joints, sampled once and
carried along by the joints, so each skin point keeps its texture.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from show3d_kit.constants import BONES, FINGER_CHAINS, NUM_JOINTS, PALM_CENTER, WRIST
from show3d_kit.data.synth.texture import skin_albedo

#: Base (MCP) joints of the four fingers in the canonical right hand, mm (hand frame).
_FINGER_BASE_MM = np.array(
    [[84.0, 22.0, 0.0], [88.0, 3.0, 0.0], [82.0, -15.0, -1.0], [73.0, -31.0, -3.0]]
)
#: Proximal, middle, distal phalanx of index, middle, ring, pinky, mm.
_PHALANX_MM = np.array(
    [[40.0, 24.0, 21.0], [45.0, 28.0, 23.0], [42.0, 27.0, 22.0], [33.0, 20.0, 19.0]]
)
#: Finger spread (rotation about z), degrees, with fingers straight.
_SPREAD_DEG = np.array([9.0, 0.0, -8.0, -17.0])
_THUMB_BASE_MM = np.array([30.0, 36.0, -12.0])
_THUMB_MM = np.array([33.0, 29.0])
_THUMB_OPEN = np.array([0.55, 0.80, -0.25])
_THUMB_CLOSED = np.array([0.60, -0.30, -0.74])
_FOREARM_MM = 100.0
_WRIST_RADIUS_MM = 17.0


@dataclass(frozen=True)
class HandModel:
    """One subject's hand: a scale and small per-bone length variations."""

    scale: float
    finger_base_mm: np.ndarray  # (4, 3)
    phalanx_mm: np.ndarray  # (4, 3)
    thumb_base_mm: np.ndarray  # (3,)
    thumb_mm: np.ndarray  # (2,)


def make_hand_model(rng: np.random.Generator, scale_spread: float) -> HandModel:
    """A plausible adult hand; bone lengths vary by a few per cent around the scale."""
    s = float(rng.uniform(1.0 - scale_spread, 1.0 + scale_spread))
    jit = lambda shape: 1.0 + 0.03 * rng.uniform(-1.0, 1.0, size=shape)  # noqa: E731
    return HandModel(
        scale=s,
        finger_base_mm=_FINGER_BASE_MM * s * jit((4, 1)),
        phalanx_mm=_PHALANX_MM * s * jit((4, 3)),
        thumb_base_mm=_THUMB_BASE_MM * s * jit(1),
        thumb_mm=_THUMB_MM * s * jit(2),
    )


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def joints_local(model: HandModel, flex: np.ndarray, left: bool) -> np.ndarray:
    """Joints ``(T, 21, 3)`` in the hand frame for per-finger flexion ``flex`` ``(T, 5)`` in [0, 1].

    ``flex[:, 0]`` is the thumb (opposition towards the palm), 1..4 index..pinky:
    the MCP, PIP and DIP joints bend by about 80, 100 and 65 degrees at full flexion.
    """
    flex = np.clip(np.asarray(flex, dtype=np.float64), 0.0, 1.0)
    T = flex.shape[0]
    out = np.zeros((T, NUM_JOINTS, 3))
    for k in range(4):
        chain = FINGER_CHAINS[k + 1]  # (wrist, base, inter, distal, tip)
        f = flex[:, k + 1]
        phi = np.deg2rad(_SPREAD_DEG[k] * (1.0 - 0.6 * f))
        angles = np.deg2rad(np.stack([8.0 + 72.0 * f, 6.0 + 94.0 * f, 4.0 + 62.0 * f], -1))
        alpha = np.cumsum(angles, axis=-1)  # (T, 3)
        d = np.stack(
            [
                np.cos(alpha) * np.cos(phi)[:, None],
                np.cos(alpha) * np.sin(phi)[:, None],
                -np.sin(alpha),
            ],
            -1,
        )  # (T, 3, 3)
        p = np.broadcast_to(model.finger_base_mm[k], (T, 3)).copy()
        out[:, chain[1]] = p
        for seg in range(3):
            p = p + model.phalanx_mm[k, seg] * d[:, seg]
            out[:, chain[2 + seg]] = p
    f0 = flex[:, 0][:, None]
    d1 = _unit((1.0 - 0.6 * f0) * _THUMB_OPEN + 0.6 * f0 * _THUMB_CLOSED)
    d2 = _unit((1.0 - f0) * _THUMB_OPEN + f0 * _THUMB_CLOSED + 0.25 * np.array([0.0, 0.0, -1.0]))
    thumb = FINGER_CHAINS[0]  # (wrist, intermediate, distal, tip)
    out[:, thumb[1]] = model.thumb_base_mm
    out[:, thumb[2]] = out[:, thumb[1]] + model.thumb_mm[0] * d1
    out[:, thumb[3]] = out[:, thumb[2]] + model.thumb_mm[1] * d2
    out[:, WRIST] = 0.0
    out[:, PALM_CENTER] = 0.5 * out[:, FINGER_CHAINS[2][1]] + np.array(
        [0.0, 0.0, -6.0 * model.scale]
    )
    if left:
        out[..., 1] *= -1.0
    return out


def joints_world(
    local: np.ndarray, R_world_from_hand: np.ndarray, wrist_world_mm: np.ndarray
) -> np.ndarray:
    """``(T, 21, 3)`` world joints from hand-frame joints and the hand's pose per frame."""
    return np.einsum("tij,tkj->tki", R_world_from_hand, local) + wrist_world_mm[:, None, :]


# --- skin -------------------------------------------------------------------

#: Capsules: the 24 bones, wrist to palm centre, and the forearm (joint index 21 is virtual).
_FOREARM = NUM_JOINTS
_CAPSULES: tuple[tuple[int, int], ...] = BONES + ((WRIST, PALM_CENTER), (WRIST, _FOREARM))


def _capsule_radius_mm(a: int, b: int) -> float:
    if b == _FOREARM:
        return 24.0
    if (a, b) == (WRIST, PALM_CENTER):
        return _WRIST_RADIUS_MM
    if a == WRIST:
        return 13.0 if b == FINGER_CHAINS[0][1] else 12.0
    for chain in FINGER_CHAINS:
        if b in chain:
            seg = chain.index(b)  # 2: proximal phalanx, 3: middle, 4: distal
            return {2: 9.0, 3: 8.0, 4: 7.0}.get(seg, 9.0)
    return 9.0  # palm arch


@dataclass(frozen=True)
class HandSkin:
    """Skin samples: per capsule (bone), columns ``(s, r cos a, r sin a)``; per joint, sphere directions."""

    cap_joints: np.ndarray  # (C, 2) int: joint at s = 0 and at s = 1 (21: the forearm's end)
    cap_slices: tuple[tuple[int, int], ...]  # columns of cap_q belonging to each capsule
    cap_q: np.ndarray  # (3, Nc) float32: s in [0, 1], r cos(a), r sin(a)
    cap_nq: np.ndarray  # (2, Nc) float32: cos(a), sin(a)
    sph_j: np.ndarray  # (Ns,) int
    sph_dir: np.ndarray  # (3, Ns) hand frame
    sph_r: np.ndarray  # (Ns,) mm
    albedo: np.ndarray  # (Nc + Ns,) float32

    @property
    def size(self) -> int:
        return self.cap_q.shape[1] + len(self.sph_j)


def make_skin(
    model: HandModel,
    left: bool,
    spacing_mm: float,
    base_albedo: float,
    salt: int,
    rng: np.random.Generator,
) -> HandSkin:
    """Sample the skin on a jittered grid about ``spacing_mm`` apart; albedo from the rest pose."""
    rest = joints_local(model, np.full((1, 5), 0.3), left)[0]
    rest = np.concatenate([rest, [[-_FOREARM_MM * model.scale, 0.0, 0.0]]])
    qs, nqs, slices = [], [], []
    start = 0
    for a, b in _CAPSULES:
        r = _capsule_radius_mm(a, b) * model.scale
        length = float(np.linalg.norm(rest[b] - rest[a]))
        # the forearm comes closest to the cameras: sample it twice as densely
        sp = spacing_mm / (2.0**0.5 if b == _FOREARM else 1.0)
        ns = max(int(np.ceil(length / sp)), 1)
        nt = max(int(np.ceil(2.0 * np.pi * r / sp)), 6)
        gs, gt = np.meshgrid((np.arange(ns) + 0.5) / ns, (np.arange(nt) + 0.5) / nt, indexing="ij")
        gs = np.clip(gs.ravel() + (rng.random(gs.size) - 0.5) / ns, 0.0, 1.0)
        ang = 2.0 * np.pi * (gt.ravel() + (rng.random(gt.size) - 0.5) / nt)
        if (
            b == _FOREARM
        ):  # a cone from the wrist's width to the forearm's: no open rim at the wrist
            r = _WRIST_RADIUS_MM * model.scale + (r - _WRIST_RADIUS_MM * model.scale) * gs
        qs.append(np.stack([gs, r * np.cos(ang), r * np.sin(ang)], -1))
        nqs.append(np.stack([np.cos(ang), np.sin(ang)], -1))
        slices.append((start, start + gs.size))
        start += gs.size
    radius_of_joint = np.zeros(NUM_JOINTS)
    for a, b in _CAPSULES:
        r = _capsule_radius_mm(a, b) * model.scale
        for j in (a, b):
            if j < NUM_JOINTS and b != _FOREARM:
                radius_of_joint[j] = max(radius_of_joint[j], r)
    sj, sd, sr = [], [], []
    for j in range(NUM_JOINTS):
        r = radius_of_joint[j]
        n = max(int(4.0 * np.pi * r * r / spacing_mm**2), 12)
        i = np.arange(n) + 0.5
        z = 1.0 - 2.0 * i / n
        phi = np.pi * (1.0 + 5**0.5) * i + rng.uniform(0, 2 * np.pi)
        rho = np.sqrt(1.0 - z * z)
        sd.append(np.stack([rho * np.cos(phi), rho * np.sin(phi), z], -1))
        sj.append(np.full(n, j))
        sr.append(np.full(n, r))
    skin = HandSkin(
        cap_joints=np.array(_CAPSULES),
        cap_slices=tuple(slices),
        cap_q=np.ascontiguousarray(np.concatenate(qs).T, dtype=np.float32),
        cap_nq=np.ascontiguousarray(np.concatenate(nqs).T, dtype=np.float32),
        sph_j=np.concatenate(sj),
        sph_dir=np.concatenate(sd).T.copy(),
        sph_r=np.concatenate(sr),
        albedo=np.zeros(0, np.float32),
    )
    skin = _drop_hidden(skin, model, left)
    pts, _ = skin_points(skin, rest, np.eye(3))
    return dataclasses.replace(
        skin, albedo=skin_albedo(pts.T, base_albedo, salt).astype(np.float32)
    )


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of points to the segment ``a b``, and the position ``t`` in [0, 1] of the nearest point."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-9), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1), t


def _drop_hidden(skin: HandSkin, model: HandModel, left: bool, margin_mm: float = 1.5) -> HandSkin:
    """Remove samples that lie inside another capsule in an open, a half-closed and a closed hand.

    About a third of the samples (overlapping palm capsules, joint spheres) are
    never visible; dropping them makes the renderer faster, not different.
    """
    owner = np.full(skin.size, -1)
    for c, (lo, hi) in enumerate(skin.cap_slices):
        owner[lo:hi] = c
    hidden = np.ones(skin.size, bool)
    for f in (0.0, 0.5, 1.0):
        J = joints_local(model, np.full((1, 5), f), left)[0]
        J = np.concatenate([J, [[-_FOREARM_MM * model.scale, 0.0, 0.0]]])
        pts = skin_points(skin, J, np.eye(3))[0].T.astype(np.float64)
        inside = np.zeros(skin.size, bool)
        for c, (a, b) in enumerate(skin.cap_joints):
            r = _capsule_radius_mm(int(a), int(b)) * model.scale
            dist, t = _segment_distance(pts, J[a], J[b])
            if b == _FOREARM:
                r = _WRIST_RADIUS_MM * model.scale + (r - _WRIST_RADIUS_MM * model.scale) * t
            inside |= (dist < r - margin_mm) & (owner != c)
        hidden &= inside
    keep = ~hidden
    n_cap = skin.cap_q.shape[1]
    slices, start = [], 0
    for lo, hi in skin.cap_slices:
        n = int(keep[lo:hi].sum())
        slices.append((start, start + n))
        start += n
    ks = keep[n_cap:]
    kc = keep[:n_cap]
    return dataclasses.replace(
        skin,
        cap_slices=tuple(slices),
        cap_q=np.ascontiguousarray(skin.cap_q[:, kc]),
        cap_nq=np.ascontiguousarray(skin.cap_nq[:, kc]),
        sph_j=skin.sph_j[ks],
        sph_dir=np.ascontiguousarray(skin.sph_dir[:, ks]),
        sph_r=skin.sph_r[ks],
    )


def skin_points(
    skin: HandSkin, joints: np.ndarray, R_world_from_hand: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Skin points and outward normals ``(3, M)`` (float32) of one frame from its joints ``(21, 3)``
    and hand rotation.

    The forearm runs back from the wrist along the hand's ``-x``; ``(22, 3)``
    joints give its end explicitly.
    """
    if len(joints) == NUM_JOINTS:
        scale = np.linalg.norm(joints[FINGER_CHAINS[2][1]] - joints[WRIST]) / _FINGER_BASE_MM[1, 0]
        fore = joints[WRIST] - _FOREARM_MM * scale * R_world_from_hand[:, 0]
        joints = np.concatenate([joints, fore[None]])
    A = joints[skin.cap_joints[:, 0]]
    axis = joints[skin.cap_joints[:, 1]] - A
    d = axis / np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-9)
    lateral = R_world_from_hand[:, 1]
    ref = np.where(
        (np.abs(d @ lateral) > 0.95)[:, None], R_world_from_hand[:, 2][None], lateral[None]
    )
    e1 = ref - (np.einsum("ij,ij->i", ref, d))[:, None] * d
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(d, e1)
    n_cap = skin.cap_q.shape[1]
    pts = np.empty((3, skin.size), np.float32)
    nrm = np.empty((3, skin.size), np.float32)
    q, nq = skin.cap_q, skin.cap_nq
    M = np.stack([axis, e1, e2], axis=2).astype(np.float32)  # (C, 3, 3): columns axis, e1, e2
    A32 = A.astype(np.float32)[:, :, None]
    for c, (lo, hi) in enumerate(skin.cap_slices):
        np.matmul(M[c], q[:, lo:hi], out=pts[:, lo:hi])
        pts[:, lo:hi] += A32[c]
        np.matmul(M[c, :, 1:], nq[:, lo:hi], out=nrm[:, lo:hi])
    n_sph = R_world_from_hand @ skin.sph_dir
    nrm[:, n_cap:] = n_sph
    pts[:, n_cap:] = joints[skin.sph_j].T + skin.sph_r[None] * n_sph
    return pts, nrm
