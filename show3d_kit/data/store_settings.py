"""The frame store of each scale: its frame size and format, from ``pipelines/store.toml``.

``pipelines/store.toml`` holds the store settings of each ``SCALE`` (frame size,
format); the Makefile's ``STORE_SIZE`` and ``STORE_FORMAT`` read the same file, so the
rehearsal extracts exactly the store that ``make ... SCALE=full`` builds, and ``plan``
projects its size.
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
    """The stored frames' size and ``extract``'s ``--format`` of one scale. The size is one
    of ``max_side_px`` (``--max-side``: the longest side, the aspect kept; 0: native size)
    or ``size_px`` (``--size``: ``[width, height]`` exactly)."""

    format: str
    max_side_px: int | None = field(default=None, metadata=in_range(ge=0))
    size_px: tuple[int, int] | None = field(default=None, metadata=in_range(ge=1))

    def __post_init__(self) -> None:
        if self.format not in STORE_FORMATS:
            raise ValueError(f"format {self.format!r}: expected one of {', '.join(STORE_FORMATS)}")
        if (self.max_side_px is None) == (self.size_px is None):
            raise ValueError("give the store's size as one of max_side_px or size_px")

    @property
    def size_text(self) -> str:
        """The frame size as ``extract``'s option and the Makefile's ``STORE_SIZE`` write it:
        ``WxH``, or the longest side (:func:`parse_store_size` reads it back)."""
        if self.size_px is not None:
            return f"{self.size_px[0]}x{self.size_px[1]}"
        return str(self.max_side_px)

    def size_args(self) -> tuple[str, ...]:
        """The options of ``show3d-kit extract`` that give this store's frame size."""
        return ("--size" if self.size_px is not None else "--max-side", self.size_text)

    def extract_args(self) -> tuple[str, ...]:
        """The options of ``show3d-kit extract`` that make this store."""
        return (*self.size_args(), "--format", self.format)


@dataclass(frozen=True)
class StoreScales:
    smoke: StoreSettings
    full: StoreSettings


def parse_store_size(text: str) -> tuple[int | None, tuple[int, int] | None]:
    """``(max_side, size_px)`` of a frame size written as :attr:`StoreSettings.size_text`
    writes it: ``WxH`` exactly, or a longest side (``ValueError`` when it is neither)."""
    if "x" not in text:
        return int(text), None
    width, height = (int(v) for v in text.split("x"))
    return None, (width, height)


def load_store_settings(scale: str, path: str | Path | None = None) -> StoreSettings:
    """The store settings of ``scale`` (``smoke`` or ``full``) from ``pipelines/store.toml``."""
    path = Path(path or pipelines_dir() / STORE_SETTINGS_FILE)
    scales = load_config(StoreScales, path)
    known = [f.name for f in fields(StoreScales)]
    if scale not in known:
        raise KitError(f"unknown scale {scale!r}; expected one of {', '.join(known)}", path=path)
    return getattr(scales, scale)
