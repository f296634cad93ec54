"""Temporal subsampling of a manifest: keep the frames whose index is a multiple of ``every``.

``make science`` trains on the train side of its 60-fps split sampled at 10 fps (every 6th
frame, the official baseline's rate): the temporal window ``f + 6k`` of such a frame holds
only such frames, so the frame store (and the feature store, the CPU's largest cost) needs
a sixth of the train side's frames; the eval side keeps every frame (>= 2,000 targets).
"""

from __future__ import annotations

from pathlib import Path

from show3d_kit.data.schema import manifest_metadata, read_manifest, write_manifest
from show3d_kit.errors import KitError


def subsample(manifest: str | Path, every: int, out: str | Path) -> tuple[int, int]:
    """Write the rows of ``manifest`` with ``frame_index % every == 0`` to ``out`` (same kind,
    view rule and provenance); returns ``(rows kept, rows read)``."""
    if every < 1:
        raise KitError(f"--every must be at least 1, got {every}")
    meta = manifest_metadata(manifest)
    kind = meta["kind"]
    df = read_manifest(manifest, ("raw", "clean", "train", "eval"))
    kept = df[df["frame_index"] % every == 0].reset_index(drop=True)
    if kept.empty:
        raise KitError(f"no frame index is a multiple of {every}", path=manifest)
    provenance = {**meta["provenance"], "subsampled_from": str(manifest), "every": every}
    write_manifest(
        kept,
        out,
        kind,
        view_rule=meta["view_rule"],
        mirror_root=meta["mirror_root"],
        provenance=provenance,
    )
    return len(kept), len(df)
