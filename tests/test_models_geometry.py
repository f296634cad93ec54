"""Geometry of the JSSR stages on synthetic cameras (eq:epipolar, eq:support,
eq:surface-endpoint, eq:final / eq:gate, eq:gate-target, eq:soft-target)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from show3d_kit.constants import (
    EPIPOLAR_CANDIDATES_K,
    NUM_JOINTS,
    SOFT_TARGET_SIGMA_MM,
    SUPPORT_CANDIDATES,
    SUPPORT_RADIUS_MAX,
    SUPPORT_RADIUS_MIN,
)
from show3d_kit.geometry.camera import backproject, project
from show3d_kit.models.batch import StereoRig
from show3d_kit.models.jssr.epipolar import (
    EpipolarStage,
    depth_multipliers,
    epipolar_search,
    ray_candidates,
)
from show3d_kit.models.jssr.gate import ResidualGate, gated_field
from show3d_kit.models.jssr.support import build_support, support_radius
from show3d_kit.models.jssr.surface import SurfaceSelector, select_from_support
from show3d_kit.models.losses import gate_target, kl_to_selection, soft_target
from show3d_kit.models.sampling import project_to_views, sample_at_pixels
from show3d_kit.models.twoview import fuse_views

W, H = 160, 120
F_PX = 200.0


def intrinsics() -> torch.Tensor:
    K = torch.tensor([[F_PX, 0.0, (W - 1) / 2], [0.0, F_PX, (H - 1) / 2], [0.0, 0.0, 1.0]])
    return K.expand(1, 2, 3, 3).clone()


def rig(t1_m=(0.1, 0.0, 0.0), yaw_deg: float = 0.0) -> torch.Tensor:
    """(1, 2, 4, 4) camera-to-camera-0 transforms; camera 1 at t1, turned by yaw."""
    a = math.radians(yaw_deg)
    T1 = torch.eye(4)
    T1[:3, :3] = torch.tensor(
        [[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]]
    )
    T1[:3, 3] = torch.tensor(t1_m)
    return torch.stack([torch.eye(4), T1])[None]


def bump_maps(
    points_cam0_m: torch.Tensor, K: torch.Tensor, T: torch.Tensor, sigma_px: float = 1.5
) -> torch.Tensor:
    """(1, 2, C, H, W): channel c of each view is a Gaussian bump at point c's projection."""
    px, _, _ = project_to_views(points_cam0_m[None], K, T, (W, H))  # (1, V, C, 2)
    vv, uu = torch.meshgrid(
        torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32), indexing="ij"
    )
    d2 = (uu[None, None] - px[0, :, :, 0, None, None]) ** 2 + (
        vv[None, None] - px[0, :, :, 1, None, None]
    ) ** 2
    return torch.exp(-d2 / (2 * sigma_px**2))[None]  # (1, V, C, H, W)


def test_backproject_then_project_returns_the_pixel() -> None:
    K = intrinsics()[0, 0]
    g = torch.Generator().manual_seed(0)
    pix = torch.rand(50, 2, generator=g) * torch.tensor([W - 1.0, H - 1.0])
    depth = 0.2 + torch.rand(50, generator=g)
    pts = backproject(K[None], pix, depth)
    back, z = project(K[None], pts)
    torch.testing.assert_close(back, pix, atol=1e-4, rtol=0)
    torch.testing.assert_close(z, depth)
    # the ray candidates: every depth along the ray projects to the same camera-0 pixel
    mult = depth_multipliers(EPIPOLAR_CANDIDATES_K, 0.5)
    cands = ray_candidates(pix[None, None], depth[None, None], K[None], mult)  # (1, 1, 50, K, 3)
    px0, z0 = project(K, cands)
    torch.testing.assert_close(px0, pix[None, None, :, None].expand_as(px0), atol=1e-3, rtol=0)
    torch.testing.assert_close(z0, depth[None, None, :, None] * mult, rtol=1e-5, atol=1e-6)


def test_sampling_convention_reads_cell_centres() -> None:
    """A map whose value is the cell centre's u coordinate reads back u by bilinear sampling."""
    stride = 8
    h, w = H // stride, W // stride
    u_centres = (torch.arange(w, dtype=torch.float32) + 0.5) * stride - 0.5
    fmap = u_centres.view(1, 1, 1, w).expand(1, 1, h, w).contiguous()
    pix = torch.tensor(
        [[[u_centres[1].item() + 2.5, 40.0], [u_centres[5].item(), 10.0], [100.25, 77.0]]]
    )
    got = sample_at_pixels(fmap, pix, (W, H))[0, :, 0]
    torch.testing.assert_close(got, pix[0, :, 0])


def test_epipolar_search_finds_the_true_depth() -> None:
    K, T = intrinsics(), rig()
    truth = torch.tensor([[0.02, -0.01, 0.50], [-0.05, 0.03, 0.62]])  # two joints, camera 0, m
    maps = bump_maps(truth, K, T)  # (1, 2, 2, H, W): channel j peaks at joint j's endpoint
    uv0, z_true = project(K[0, 0], truth)
    coarse_depth = z_true * torch.tensor([0.9, 1.12])  # the coarse endpoint is off in depth only
    q = 40.0 * torch.eye(2)  # joint j attends channel j
    mult = depth_multipliers(EPIPOLAR_CANDIDATES_K, 0.5)
    ray = epipolar_search(
        q[None, None], uv0[None, None], coarse_depth[None, None], maps, K, T, (W, H), mult
    )
    assert ray.candidates_cam0_m.shape == (1, 1, 2, EPIPOLAR_CANDIDATES_K, 3)
    depths = ray.candidates_cam0_m[0, 0, :, :, 2]
    for j in range(2):
        nearest = int(torch.argmin((depths[j] - z_true[j]).abs()))
        prob = ray.prob[0, 0, j]
        assert int(torch.argmax(prob)) == nearest
        assert float(prob[max(nearest - 1, 0) : nearest + 2].sum()) > 0.9
        step = float(
            (
                ray.candidates_cam0_m[0, 0, j, nearest + 1]
                - ray.candidates_cam0_m[0, 0, j, nearest]
            ).norm()
        )
        assert float((ray.endpoint_cam0_m[0, 0, j] - truth[j]).norm()) < step


def test_epipolar_ray_goes_through_the_given_camera0_pixel() -> None:
    """The paper's rule: the ray through the predicted camera-0 2D endpoint; the depths
    around the coarse endpoint's camera-0 depth. None keeps the coarse endpoint's pixel."""
    K, T = intrinsics(), rig()
    torch.manual_seed(0)
    stage = EpipolarStage(dim=8, hidden=16, log_half_range=0.5)
    coarse = torch.tensor([0.02, -0.01, 0.50]).expand(1, 2, NUM_JOINTS, 3).clone()
    uv_coarse, z_coarse = project(K[0, 0], coarse)
    uv_view0 = uv_coarse + torch.tensor([7.0, -4.0])
    args = (
        torch.randn(1, 2, NUM_JOINTS, 8),
        coarse,
        torch.zeros(1, 2, NUM_JOINTS, 3),
        torch.zeros(1, 2, NUM_JOINTS, 3),
        torch.randn(1, 2, 8, H // 8, W // 8),
        StereoRig(K, T, (W, H)),
    )
    for uv_in, uv_want in ((uv_view0, uv_view0), (None, uv_coarse)):
        ray, _, _, _ = stage(*args, ray_uv0_px=uv_in)
        px, z = project(K[0, 0], ray.candidates_cam0_m)
        torch.testing.assert_close(px, uv_want[..., None, :].expand_as(px), atol=1e-3, rtol=0)
        mid = z[..., EPIPOLAR_CANDIDATES_K // 2 - 1 : EPIPOLAR_CANDIDATES_K // 2 + 1]
        assert bool((mid.min(-1).values < z_coarse).all() & (z_coarse < mid.max(-1).values).all())


def plane_prior(depth0_m: float, K: torch.Tensor, T: torch.Tensor, reliability: float = 0.9):
    """(1, 2, 2, H, W): the depth maps (mm, each camera's z) of the fronto-parallel plane
    ``z = depth0_m`` of camera 0 in both views (ray-plane intersection), and a reliability."""
    vv, uu = np.meshgrid(
        np.arange(H, dtype=np.float64), np.arange(W, dtype=np.float64), indexing="ij"
    )
    out = np.zeros((1, 2, 2, H, W), dtype=np.float32)
    for v in range(2):
        Kv, Tv = K[0, v].double().numpy(), T[0, v].double().numpy()
        rays = np.linalg.inv(Kv) @ np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)])  # z = 1
        dz = (Tv[:3, :3] @ rays)[2]  # the rays' camera-0 z per unit of camera-v depth
        out[0, v, 0] = (1000.0 * (depth0_m - Tv[2, 3]) / dz).reshape(H, W)
    out[0, :, 1] = reliability
    return torch.from_numpy(out)


def test_a_depth_prior_moves_f_ray_to_the_prior_depth() -> None:
    """The D4RT hook made from a depth prior (show3d_kit/models/jssr/aux_logits.py): with the
    prior the depth maps of a plane through the true endpoint, uninformative features and the
    search centred 20 % off in depth, f̂ray lands within about one depth step of the truth;
    one candidate's logit is the formula's (numpy); no value (reliability 0 or NaN depth)
    gives no term; the flag off, the prior is ignored."""
    from show3d_kit.models.jssr.aux_logits import prior_ray_logits

    K, T = intrinsics(), rig(yaw_deg=-5.0)
    truth = torch.tensor([0.03, -0.02, 0.55])
    joints_mm = torch.zeros(1, 2, NUM_JOINTS, 3)
    field_gt_mm = 1000.0 * truth.expand(1, 2, NUM_JOINTS, 3)
    coarse = truth.expand(1, 2, NUM_JOINTS, 3) * torch.tensor([1.0, 1.0, 0.8])  # off in depth
    uv0, _ = project(K[0, 0], truth.expand(1, 2, NUM_JOINTS, 3))
    torch.manual_seed(0)
    maps = torch.randn(1, 2, 8, H // 8, W // 8)  # uninformative features
    rep = torch.randn(1, 2, NUM_JOINTS, 8)
    prior = plane_prior(0.55, K, T)

    def ray_error_mm(stage: EpipolarStage, p: torch.Tensor | None) -> float:
        with torch.no_grad():
            _, field_ray, _, _ = stage(
                rep, coarse, joints_mm, joints_mm, maps, StereoRig(K, T, (W, H)), uv0, p
            )
        return float((field_ray - field_gt_mm).norm(dim=-1).mean())

    torch.manual_seed(1)
    on = EpipolarStage(dim=8, hidden=16, log_half_range=0.5, use_aux_logits=True)
    torch.manual_seed(1)
    off = EpipolarStage(dim=8, hidden=16, log_half_range=0.5)
    base = ray_error_mm(on, None)
    better = ray_error_mm(on, prior)
    assert better < 0.25 * base
    assert better < 15.0  # about one depth step (3.3 % of 0.44 m) from the truth
    assert ray_error_mm(off, prior) == pytest.approx(base)
    # one candidate's logit against the formula, in numpy
    mult = depth_multipliers(EPIPOLAR_CANDIDATES_K, 0.5)
    cands = ray_candidates(uv0, coarse[..., 2], K[:, 0], mult)
    logits = prior_ray_logits(cands, prior, K, T, 10.0)
    assert int(logits[0, 0, 0].argmax()) == int(torch.argmin((0.8 * mult - 1.0).abs()))
    c0 = cands[0, 0, 0, 3].double().numpy()
    want = 0.0
    for v in range(2):
        Tv = T[0, v].double().numpy()
        zc = 1000.0 * (Tv[:3, :3].T @ (c0 - Tv[:3, 3]))[2]  # the candidate's z in camera v
        z_all = [
            1000.0 * (Tv[:3, :3].T @ (c - Tv[:3, 3]))[2] for c in cands[0, 0, 0].double().numpy()
        ]
        rho = max(1.0, (max(z_all) - min(z_all)) / (math.sqrt(2 * math.pi) * 10.0))
        c_v = Tv[:3, :3].T @ (c0 - Tv[:3, 3])
        d = 1000.0 * (0.55 - Tv[2, 3]) / (Tv[:3, :3] @ (c_v / c_v[2]))[2]  # the plane there
        want += math.log(0.1 + 0.9 * rho * math.exp(-0.5 * ((zc - d) / 10.0) ** 2))
    assert float(logits[0, 0, 0, 3]) == pytest.approx(want, abs=2e-3)
    none = prior.clone()
    none[:, :, 1] = 0.0
    assert torch.equal(prior_ray_logits(cands, none, K, T, 10.0), torch.zeros_like(logits))
    none = prior.clone()
    none[:, :, 0] = float("nan")
    assert torch.equal(prior_ray_logits(cands, none, K, T, 10.0), torch.zeros_like(logits))


def expected_validity(cands: np.ndarray, K: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Independent numpy check: finite, in front of and inside both views."""
    ok = np.ones(cands.shape[0], dtype=bool)
    for v in range(2):
        R, t = T[v, :3, :3], T[v, :3, 3]
        X = (cands - t) @ R  # R^T (X - t), row vectors
        z = X[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K[v, 0, 0] * X[:, 0] / z + K[v, 0, 2]
            vv = K[v, 1, 1] * X[:, 1] / z + K[v, 1, 2]
        ok &= (
            np.isfinite(X).all(1)
            & (z > 0)
            & (u >= -0.5)
            & (u < W - 0.5)
            & (vv >= -0.5)
            & (vv < H - 0.5)
        )
    return ok


def test_epipolar_masking_removes_exactly_the_invalid_candidates() -> None:
    # camera 1 0.45 m ahead and 0.1 m aside: near candidates are behind it, mid ones project outside it
    K, T = intrinsics(), rig(t1_m=(0.1, 0.0, 0.45))
    uv0 = torch.tensor(
        [[[[70.0, 50.0], [300.0, 50.0]]]]
    )  # the second ray starts outside camera 0's image
    depth = torch.tensor([[[0.6, 0.6]]])
    mult = depth_multipliers(EPIPOLAR_CANDIDATES_K, 0.5)
    maps = torch.randn(1, 2, 8, H // 8, W // 8)
    q = torch.randn(1, 1, 2, 8)
    ray = epipolar_search(q, uv0, depth, maps, K, T, (W, H), mult)
    cands = ray.candidates_cam0_m[0, 0, 0].numpy()
    want = expected_validity(cands, K[0].numpy(), T[0].numpy())
    z1 = cands[:, 2] - 0.45
    assert (z1 <= 0).any() and (~want & (z1 > 0)).any() and want.any()  # all three kinds present
    np.testing.assert_array_equal(ray.valid[0, 0, 0].numpy(), want)
    prob = ray.prob[0, 0, 0]
    assert torch.all(prob[~torch.from_numpy(want)] == 0)
    torch.testing.assert_close(prob.sum(), torch.tensor(1.0))
    # no valid candidate at all: zero probabilities and a zero (finite) endpoint
    assert not ray.valid[0, 0, 1].any() and not bool(ray.any_valid[0, 0, 1])
    assert torch.all(ray.prob[0, 0, 1] == 0) and torch.all(ray.endpoint_cam0_m[0, 0, 1] == 0)


def hand_endpoints(seed: int = 0, spread_m: float = 0.03) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.tensor([0.0, 0.0, 0.45]) + spread_m * torch.randn(1, 2, NUM_JOINTS, 3, generator=g)


def test_support_has_945_candidates_and_centre_is_the_parent() -> None:
    parent = hand_endpoints()
    sup = build_support(parent)
    assert (
        sup.candidates_cam0_m.shape == (1, 2, SUPPORT_CANDIDATES, 3) and SUPPORT_CANDIDATES == 945
    )
    assert sup.source_joint.shape == (945,) and int(sup.source_joint[904]) == 20
    # k = j * 45 + p * 9 + l; centre offset (p = 0) at multiplier 1 (l = 4) is the parent endpoint
    centre = sup.candidates_cam0_m[:, :, torch.arange(NUM_JOINTS) * 45 + 4]
    torch.testing.assert_close(centre, parent, atol=1e-6, rtol=0)
    depth_ratio = sup.candidates_cam0_m[0, 0, 45 * 3 : 45 * 3 + 9, 2] / parent[0, 0, 3, 2]
    torch.testing.assert_close(depth_ratio, torch.exp(torch.linspace(-0.25, 0.25, 9)))
    # offsets: left/right/up/down by the radius in normalised image coordinates, same depth
    k = 3 * 45
    n = (
        sup.candidates_cam0_m[0, 0, k : k + 45 : 9, :2]
        / sup.candidates_cam0_m[0, 0, k : k + 45 : 9, 2:]
    )
    r = float(sup.radius[0, 0])
    torch.testing.assert_close(
        n - n[0], torch.tensor([[0, 0], [-r, 0], [r, 0], [0, -r], [0, r]]), atol=1e-6, rtol=0
    )
    torch.testing.assert_close(sup.z_base_m, parent[..., 2].median(dim=-1).values)


def test_support_radius_follows_the_spread_and_is_clamped() -> None:
    ok = torch.ones(1, 1, NUM_JOINTS, dtype=torch.bool)
    g = torch.Generator().manual_seed(1)
    base = torch.randn(1, 1, NUM_JOINTS, 2, generator=g)
    base = base - base.mean(-2, keepdim=True)
    base = base / base.pow(2).sum(-1).mean().sqrt()  # RMS spread 1
    assert float(support_radius(0.12 * base, ok)) == pytest.approx(0.06, rel=1e-5)
    assert float(support_radius(0.01 * base, ok)) == pytest.approx(SUPPORT_RADIUS_MIN)
    assert float(support_radius(2.0 * base, ok)) == pytest.approx(SUPPORT_RADIUS_MAX)


def test_support_masks_non_finite_and_non_positive_depth() -> None:
    parent = hand_endpoints()
    parent[0, 0, 3, 2] = -0.2  # behind camera 0
    parent[0, 0, 7, 0] = float("nan")
    sup = build_support(parent)
    valid = sup.valid[0, 0]
    assert not valid[3 * 45 : 4 * 45].any() and not valid[7 * 45 : 8 * 45].any()
    assert valid.sum() == 945 - 90 and sup.valid[0, 1].all()
    assert torch.isfinite(sup.radius).all() and torch.isfinite(sup.z_base_m).all()


def test_every_joint_can_select_any_candidate() -> None:
    parent = hand_endpoints()
    sup = build_support(parent)
    logits = torch.zeros(1, 2, NUM_JOINTS, 945)
    logits[0, 0, 0, 904] = 60.0  # joint 0 picks the centre candidate built from joint 20's endpoint
    prob, endpoint = select_from_support(logits, sup.valid, sup.candidates_cam0_m)
    torch.testing.assert_close(endpoint[0, 0, 0], parent[0, 0, 20], atol=1e-6, rtol=0)
    assert float(prob[0, 0, 0, 904]) > 0.999


def test_surface_selector_masks_candidates_outside_either_view() -> None:
    K, T = intrinsics(), rig(t1_m=(0.1, 0.0, 0.0), yaw_deg=-5.0)
    parent = hand_endpoints(spread_m=0.05)
    parent[0, 0, :, 0] += 0.16  # left hand near the right border of the images
    sup = build_support(parent)
    sel = SurfaceSelector(dim=8, hidden=16)
    res = sel(
        torch.randn(1, 2, NUM_JOINTS, 8), sup, torch.randn(1, 2, 8, H // 8, W // 8), K, T, (W, H)
    )
    for hand in range(2):
        want = expected_validity(sup.candidates_cam0_m[0, hand].numpy(), K[0].numpy(), T[0].numpy())
        np.testing.assert_array_equal(res.valid[0, hand].numpy(), want)
    assert not res.valid[0, 0].all() and res.valid[0, 0].any()
    assert torch.all(res.prob[0, 0][:, ~res.valid[0, 0]] == 0)


def test_gate_is_zero_without_valid_candidates_and_at_initialisation() -> None:
    gate = ResidualGate(dim=8, hidden=16)
    rep = torch.randn(1, 2, NUM_JOINTS, 8)
    pooled, ent, score = (
        torch.randn(1, 2, NUM_JOINTS, 48),
        torch.rand(1, 2, NUM_JOINTS),
        torch.randn(1, 2, NUM_JOINTS),
    )
    valid = torch.ones(1, 2, NUM_JOINTS, dtype=torch.bool)
    gamma0 = gate(rep, pooled, ent, score, valid)
    assert torch.equal(gamma0, torch.zeros_like(gamma0))
    f_par, f_surf = 50 * torch.randn(1, 2, NUM_JOINTS, 3), 50 * torch.randn(1, 2, NUM_JOINTS, 3)
    assert torch.equal(gated_field(f_par, f_surf, gamma0), f_par)
    torch.nn.init.normal_(gate.net[-1].weight)
    torch.nn.init.normal_(gate.net[-1].bias)
    valid[0, 1] = False
    gamma = gate(rep, pooled, ent, score, valid)
    assert torch.all(gamma[0, 0] != 0)
    assert torch.equal(gamma[0, 1], torch.zeros(NUM_JOINTS))
    final = gated_field(f_par, f_surf, gamma)
    assert torch.equal(final[0, 1], f_par[0, 1])


def test_gate_target_matches_its_closed_form() -> None:
    f_par = torch.zeros(4, 3)
    f_surf = torch.tensor([[10.0, 0, 0]] * 3 + [[0.0, 0, 0]])
    f_gt = torch.tensor([[5.0, 3.0, 0.0], [-5.0, 1.0, 0.0], [20.0, 0.0, 7.0], [3.0, 3.0, 3.0]])
    alpha = gate_target(f_gt, f_par, f_surf)
    torch.testing.assert_close(
        alpha, torch.tensor([0.5, 0.0, 1.0, 0.0])
    )  # inside, clipped at 0, at 1, d = 0
    g = torch.Generator().manual_seed(3)
    fp, fs, fg = (torch.randn(50, 3, generator=g) * 30 for _ in range(3))
    d = (fs - fp).numpy()
    want = np.clip(((fg - fp).numpy() * d).sum(1) / ((d * d).sum(1) + 1e-6), 0, 1)
    np.testing.assert_allclose(gate_target(fg, fp, fs).numpy(), want, rtol=1e-5, atol=1e-6)


def test_soft_target_and_kl() -> None:
    g = torch.Generator().manual_seed(4)
    cands = 0.4 + 0.05 * torch.randn(1, 1, 30, 3, generator=g)
    valid = torch.ones(1, 1, 30, dtype=torch.bool)
    valid[0, 0, 5] = False
    joints = 400 + 20 * torch.randn(1, 1, 2, 3, generator=g)
    f_gt = 1000 * cands[0, 0, 7] - joints  # joint's true endpoint sits on candidate 7
    f_gt[0, 0, 1] = 1000 * cands[0, 0, 5] - joints[0, 0, 1]  # joint 1's on the invalid candidate 5
    pi = soft_target(cands, joints, f_gt, valid)
    assert int(pi[0, 0, 0].argmax()) == 7 and pi[0, 0, :, 5].eq(0).all()
    torch.testing.assert_close(pi.sum(-1), torch.ones(1, 1, 2))
    f_k = 1000 * cands[0, 0] - joints[0, 0, 0]
    e = ((f_k - f_gt[0, 0, 0]) ** 2).sum(-1)
    ratio = pi[0, 0, 0, 3] / pi[0, 0, 0, 9]
    torch.testing.assert_close(
        ratio, torch.exp(-(e[3] - e[9]) / (2 * SOFT_TARGET_SIGMA_MM**2)), rtol=1e-4, atol=0
    )
    logits = torch.log(pi.clamp(min=1e-30))
    assert float(kl_to_selection(pi, logits, valid).abs().max()) < 1e-4
    assert float(kl_to_selection(pi, torch.zeros_like(logits), valid).min()) > 0.01


def test_two_view_calibration_maps_both_views_onto_the_same_point() -> None:
    K, T = intrinsics(), rig(t1_m=(0.1, 0.02, -0.01), yaw_deg=-12.0)
    g = torch.Generator().manual_seed(5)
    truth = torch.tensor([0.0, 0.0, 0.5]) + 0.05 * torch.randn(1, 7, 3, generator=g)  # camera 0, m
    px, depth, valid = project_to_views(truth, K, T, (W, H))
    assert valid.all()
    weight = torch.softmax(torch.randn(1, 2, 7, generator=g), dim=1)
    per_view, fused = fuse_views(px, depth, weight, K, T)
    torch.testing.assert_close(per_view, truth[:, None].expand(1, 2, 7, 3), atol=1e-5, rtol=0)
    torch.testing.assert_close(fused, truth, atol=1e-5, rtol=0)
    # a depth error in one view moves the fused point along that view's ray, by its weight
    depth2 = depth.clone()
    depth2[:, 1] *= 1.1
    _, fused2 = fuse_views(px, depth2, weight, K, T)
    moved = (fused2 - truth).norm(dim=-1)
    torch.testing.assert_close(
        moved,
        weight[:, 1] * 0.1 * (per_view[:, 1] - T[:, 1, None, :3, 3]).norm(dim=-1),
        atol=1e-5,
        rtol=1e-4,
    )
