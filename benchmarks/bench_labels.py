"""Label building: the spatial-index rule against the brute-force rule, same input.

Usage: python benchmarks/bench_labels.py [--manifest raw.parquet --meshes DIR] [--frames N]

With a manifest, every hand with landmarks on a frame with an object pose is
relabelled both ways. Without one, a workload is made from the official meshes
in ../shared/show3d-official/objects (the kit itself never needs them): random
rigid poses and hands near the object. Prints both times, checks the outputs
are identical, and prints the speed-up ratio (goal: at least 20x).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from show3d_kit.data.glb import read_glb
from show3d_kit.data.label_rule import MeshIndex, fields_brute_force, fields_indexed
from show3d_kit.data.schema import read_manifest, stack_column

SHARED_OBJECTS = Path(__file__).resolve().parents[2] / "shared" / "show3d-official" / "objects"


def workload_from_manifest(
    manifest: Path, meshes: Path
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    df = read_manifest(manifest, ("raw", "clean", "train", "eval"))
    jobs = []
    for alias, group in df.groupby("object_alias"):
        V = read_glb(meshes / f"{alias}.glb").vertices_mm
        has_pose = group["object_R_world_from_object"].map(lambda v: v is not None).to_numpy()
        g = group[has_pose]
        R, _ = stack_column(g, "object_R_world_from_object", (3, 3))
        t, _ = stack_column(g, "object_t_world_mm", (3,))
        for hand in ("left", "right"):
            J, present = stack_column(g, f"{hand}_landmarks_world_mm")
            if present.any():
                jobs.append((V, R[present], t[present], J[present]))
    return jobs


def workload_synthetic(
    frames: int, seed: int = 0
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    jobs = []
    for path in sorted(SHARED_OBJECTS.glob("*.glb")):
        V = read_glb(path).vertices_mm
        q = rng.normal(size=(frames, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        w, x, y, z = q.T
        R = np.stack(
            [
                np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
            ],
            1,
        )
        t = rng.normal(size=(frames, 3)) * 300
        J = t[:, None] + rng.normal(size=(frames, 21, 3)) * 120
        jobs.append((V, R, t, J))
    return jobs


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--manifest", type=Path)
    ap.add_argument("--meshes", type=Path)
    ap.add_argument(
        "--frames", type=int, default=400, help="frames per official mesh (synthetic workload)"
    )
    args = ap.parse_args()
    jobs = (
        workload_from_manifest(args.manifest, args.meshes)
        if args.manifest
        else workload_synthetic(args.frames)
    )
    n = sum(len(j[1]) for j in jobs)

    t0 = time.perf_counter()
    slow = [
        np.stack([fields_brute_force(V, R[i], t[i], J[i]) for i in range(len(R))])
        for V, R, t, J in jobs
    ]
    t_brute = time.perf_counter() - t0

    t0 = time.perf_counter()
    fast = [fields_indexed(MeshIndex(V), R, t, J) for V, R, t, J in jobs]  # index build included
    t_index = time.perf_counter() - t0

    identical = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(slow, fast))
    print(f"hands labelled        {n}")
    print(f"brute force           {t_brute:.3f} s")
    print(f"spatial index         {t_index:.3f} s (index build included)")
    print(f"identical output      {identical}")
    print(f"speed-up ratio        {t_brute / t_index:.1f}x (goal >= 20x)")
    if not identical:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
