"""Where the tests find ``shared/`` (the official manifests and meshes): beside the
repository, as CI lays it, else the workspace's copy. Tests that need it skip without it."""

from __future__ import annotations

from pathlib import Path

_CANDIDATES = (Path(__file__).resolve().parents[2] / "shared", Path("/work/shared"))
SHARED: Path = next((p for p in _CANDIDATES if (p / "show3d-official").is_dir()), _CANDIDATES[0])
OFFICIAL: Path = SHARED / "show3d-official"
OFFICIAL_MESHES: Path = OFFICIAL / "objects"
TEST_MANIFEST: Path = OFFICIAL / "test_manifest_5fps_202607.jsonl"
TRAIN_MANIFEST: Path = OFFICIAL / "train_manifest_202607.jsonl"
