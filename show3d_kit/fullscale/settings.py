"""Where the full-scale tools find the kit's configs, and the frame store of each scale.

``pipelines/store.toml`` holds the store settings of each ``SCALE`` (longest side,
format); the Makefile's ``MAX_SIDE`` and ``STORE_FORMAT`` read the same file, so the
rehearsal extracts exactly the store that ``make ... SCALE=full`` builds.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

from show3d_kit.config import in_range, load_config
from show3d_kit.constants import STORE_FORMATS
from show3d_kit.errors import KitError
from show3d_kit.resources import pipelines_dir

STORE_SETTINGS_FILE = "store.toml"


@dataclass(frozen=True)
class StoreSettings:
    """``extract``'s ``--max-side`` (0: native size) and ``--format`` of one scale."""

    max_side_px: int = field(metadata=in_range(ge=0))
    format: str

    def __post_init__(self) -> None:
        if self.format not in STORE_FORMATS:
            raise ValueError(f"format {self.format!r}: expected one of {', '.join(STORE_FORMATS)}")

    def extract_args(self) -> tuple[str, ...]:
        """The options of ``show3d-kit extract`` that make this store."""
        return ("--max-side", str(self.max_side_px), "--format", self.format)


@dataclass(frozen=True)
class StoreScales:
    smoke: StoreSettings
    full: StoreSettings


def load_store_settings(scale: str, path: str | Path | None = None) -> StoreSettings:
    """The store settings of ``scale`` (``smoke`` or ``full``) from ``pipelines/store.toml``."""
    path = Path(path or pipelines_dir() / STORE_SETTINGS_FILE)
    scales = load_config(StoreScales, path)
    known = [f.name for f in fields(StoreScales)]
    if scale not in known:
        raise KitError(f"unknown scale {scale!r}; expected one of {', '.join(known)}", path=path)
    return getattr(scales, scale)
