"""Is the geometry resolvable? The spread of the JSSR candidates in feature cells.

For the labelled hands of a manifest, with the *true* endpoints as parents (the
best case for the mechanism) and the model's input size and feature stride:

- the 945 support candidates (``eq:support``, :func:`show3d_kit.models.jssr.support.build_support`)
  projected into each view: how many distinct feature cells they fall on, and their
  extent (max − min, in cells, along u and v);
- the 32 ray depths (``eq:epipolar``, :func:`show3d_kit.models.jssr.epipolar.ray_candidates`)
  through each true endpoint's camera-0 pixel, projected into view 1 (in view 0 they
  share one pixel by construction): distinct cells and extent along the epipolar line.

If the candidates of a hand fall on one or two cells, feature sampling cannot tell
them apart and the surface selection has nothing to select from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from show3d_kit.constants import EPIPOLAR_CANDIDATES_K, MM_PER_M


def _cells(px: torch.Tensor, stride_px: float) -> tuple[np.ndarray, np.ndarray]:
    """``(distinct cells, extent in cells)`` of point sets ``px (N, P, 2)``."""
    cells = torch.floor(px / stride_px).to(torch.int64)
    key = cells[..., 0] * 100_000 + cells[..., 1]
    distinct = np.array([len(torch.unique(k)) for k in key])
    extent = (px.amax(dim=1) - px.amin(dim=1)) / stride_px  # (N, 2)
    return distinct, torch.linalg.norm(extent, dim=-1).numpy()


def _summary(values: np.ndarray) -> dict[str, float]:
    q = np.percentile(values, [10, 50, 90])
    return {
        "p10": float(q[0]),
        "median": float(q[1]),
        "p90": float(q[2]),
        "mean": float(values.mean()),
    }


def resolvability(
    manifest: str | Path,
    input_size_px: tuple[int, int],
    stride_px: int,
    log_depth_half_range: float,
    max_hands: int = 2000,
) -> dict[str, Any]:
    """The numbers of the module docstring (percentiles over hands / joints)."""
    from show3d_kit.datasets.field_dataset import camera_targets, load_manifest
    from show3d_kit.geometry.camera import inverse_transform, project, transform_points
    from show3d_kit.models.jssr.epipolar import depth_multipliers, ray_candidates
    from show3d_kit.models.jssr.support import build_support

    df = load_manifest(manifest)
    arr = {k: torch.from_numpy(v) for k, v in camera_targets(df, input_size_px).items()}
    ok = arr["has_target"] & arr["has_joints"]  # (N, 2)
    e_m = (
        arr["joints_cam0_mm"].double() + arr["field_cam0_mm"].double()
    ) / MM_PER_M  # (N, 2, 21, 3)
    K = arr["K_px"].double()  # (N, 2, 3, 3)
    T_from0 = inverse_transform(arr["T_cam0_from_cam_m"].double())  # view from camera 0
    support = build_support(e_m)
    out: dict[str, Any] = {
        "input_size_px": list(input_size_px),
        "feature_stride_px": stride_px,
        "grid_hw": [input_size_px[1] // stride_px, input_size_px[0] // stride_px],
    }
    rows, hands = torch.nonzero(ok, as_tuple=True)
    pick = torch.arange(len(rows))[:: max(1, len(rows) // max_hands)]
    rows, hands = rows[pick], hands[pick]
    for v in (0, 1):
        T = T_from0[rows, v][:, None]
        px, _ = project(
            K[rows, v][:, None], transform_points(T, support.candidates_cam0_m[rows, hands])
        )
        distinct, extent = _cells(px.float(), stride_px)
        out[f"support_view{v}"] = {
            "distinct_cells": _summary(distinct),
            "extent_cells": _summary(extent),
        }
    uv0, z0 = project(K[rows, 0][:, None, None], e_m[rows, hands][:, None])  # (n, 1, 21, 2)
    mult = depth_multipliers(EPIPOLAR_CANDIDATES_K, log_depth_half_range).double()
    ray = ray_candidates(uv0, z0, K[rows, 0], mult)  # (n, 1, 21, 32, 3)
    T1 = T_from0[rows, 1][:, None, None, None]
    px1, _ = project(K[rows, 1][:, None, None, None], transform_points(T1, ray))
    distinct, extent = _cells(px1.reshape(-1, EPIPOLAR_CANDIDATES_K, 2).float(), stride_px)
    out["ray_view1"] = {"distinct_cells": _summary(distinct), "extent_cells": _summary(extent)}
    out["hands"] = int(len(rows))
    return out


def format_lines(doc: dict[str, Any]) -> list[str]:
    """Markdown lines of :func:`resolvability`."""
    w, h = doc["input_size_px"]
    gh, gw = doc["grid_hw"]
    lines = [
        f"Resolvability at {w}x{h} px, feature stride {doc['feature_stride_px']} px ({gw}x{gh} cells), "
        f"true endpoints as parents, {doc['hands']} eval hands (median [p10, p90]):",
        "",
    ]
    for key, what in (
        ("support_view0", "945 support candidates, view 0"),
        ("support_view1", "945 support candidates, view 1"),
        ("ray_view1", "32 ray depths, view 1 (per joint)"),
    ):
        d, e = doc[key]["distinct_cells"], doc[key]["extent_cells"]
        lines.append(
            f"- {what}: {d['median']:.0f} distinct cells [{d['p10']:.0f}, {d['p90']:.0f}], "
            f"extent {e['median']:.1f} cells [{e['p10']:.1f}, {e['p90']:.1f}]"
        )
    return lines
