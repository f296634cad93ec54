"""The thresholds of the cleaning stage, loaded from ``pipelines/clean.toml``.

Every number a check of :mod:`show3d_kit.clean.checks` compares against lives
here, with its unit in its name. The values are physical bounds (how fast a hand
moves, how long a human finger bone is, how far an object held in front of a
headset can be), not fits to any data set.

Every threshold is a finite number of at least 0, frame rates and counts at least
1 where noted in :data:`RANGES`; a value outside its range is refused at load,
with the range named.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from show3d_kit.config import load_config

#: ``table.key`` -> (lowest, highest, lowest allowed itself) of the keys whose range is not
#: the default ``[0, inf)``.
RANGES: dict[str, tuple[float, float, bool]] = {
    "temporal.fps": (0.0, math.inf, False),
    "temporal.max_gap_frames": (1, math.inf, True),
    "bones.min_frames_for_median": (1, math.inf, True),
    "labels.extent_quantile": (0.0, 1.0, True),
}
_DEFAULT_RANGE = (0.0, math.inf, True)


class _Thresholds:
    """Refuses a threshold outside its range (:data:`RANGES`) when the table is built."""

    TABLE: ClassVar[str]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            key = f"{self.TABLE}.{f.name}"
            low, high, low_ok = RANGES.get(key, _DEFAULT_RANGE)
            if (
                not math.isfinite(value)
                or not (value >= low if low_ok else value > low)
                or value > high
            ):
                allowed = (
                    f"{'[' if low_ok else '('}{low:g}, {high:g}{']' if high < math.inf else ')'}"
                )
                raise ValueError(f"[{self.TABLE}] {f.name} = {value!r}: allowed range is {allowed}")


@dataclass(frozen=True)
class FiniteConfig(_Thresholds):
    TABLE: ClassVar[str] = "finite"

    #: All 21 joints within this distance of their centroid: a degenerate hand.
    min_hand_spread_mm: float = 1.0


@dataclass(frozen=True)
class RotationConfig(_Thresholds):
    TABLE: ClassVar[str] = "rotation"

    #: ``max(||R^T R - I||_F, |det R - 1|)`` above this: not a rotation (object and cameras).
    max_error: float = 1e-2


@dataclass(frozen=True)
class BoneConfig(_Thresholds):
    TABLE: ClassVar[str] = "bones"

    #: A bone whose length differs from the same hand's recording median by more than this fraction...
    max_relative_deviation: float = 0.25
    #: ...and by more than this many millimetres (short bones have noisy relative lengths).
    min_absolute_deviation_mm: float = 4.0
    #: Human bone lengths (constants.BONES: phalanges, metacarpals, palm arch), millimetres.
    min_length_mm: float = 5.0
    max_length_mm: float = 130.0
    #: Fewer valid frames of a hand in a recording than this: no recording median (range check only).
    min_frames_for_median: int = 3


@dataclass(frozen=True)
class TemporalConfig(_Thresholds):
    TABLE: ClassVar[str] = "temporal"

    #: Frame rate of the videos whose frame indices the manifest uses.
    fps: float = 60.0
    #: A hand's mean joint displacement from its neighbours' path, per second, above this is a jump (m/s).
    max_hand_speed_m_s: float = 1.0
    #: The neighbours must agree: their own speed below this fraction of the jump's.
    neighbour_agreement_ratio: float = 0.5
    #: The same test per joint in the palm frame (articulation, m/s): a finger joint jumping alone.
    max_joint_speed_m_s: float = 0.5
    #: Neighbours further than this (60 fps frames) do not count as neighbours.
    max_gap_frames: int = 30
    #: Same test on the object's centre (m/s): a pose glitch moves it faster than a hand can.
    max_object_speed_m_s: float = 1.0


@dataclass(frozen=True)
class HandPairConfig(_Thresholds):
    TABLE: ClassVar[str] = "hand_pair"

    #: Mean distance between the two hands' joints below this: the hands coincide (mm).
    coincide_mm: float = 5.0
    #: Swapped: the cross distances (each hand to the other's neighbour path) below this
    #: fraction of the own distances...
    swap_ratio: float = 0.5
    #: ...and the own distances above this (mm), so two hands close together are not "swapped".
    swap_min_own_mm: float = 30.0


@dataclass(frozen=True)
class LabelConfig(_Thresholds):
    TABLE: ClassVar[str] = "labels"

    #: A field vector longer than this is not plausible (mm).
    max_field_mm: float = 600.0
    #: Nearest-vertex rule: a joint's endpoint may be farther than another endpoint of the
    #: same frame by at most this (mm); the label is the nearest vertex (docs/format.md "The label rule").
    nearest_tolerance_mm: float = 0.01
    #: Object extent without the mesh: this upper quantile (its complement) of each labelled
    #: hand's farthest endpoint from the object's centre (object frame)...
    extent_quantile: float = 0.02
    #: ...widened by this fraction plus this margin (mm).
    extent_margin_fraction: float = 0.25
    extent_margin_mm: float = 30.0
    #: Fewer labelled hands of an object than this: no extent check for it.
    min_hands_for_extent: int = 50
    #: With ``--meshes``: an endpoint farther than this from every mesh vertex is not a vertex (mm).
    vertex_tolerance_mm: float = 1e-3


@dataclass(frozen=True)
class CameraConfig(_Thresholds):
    TABLE: ClassVar[str] = "cameras"

    #: The hand's median joint depth must exceed this in at least one camera (mm).
    min_depth_mm: float = 20.0
    #: The projected hand centre may lie at most this many image sizes outside the image.
    max_outside_image: float = 1.0
    #: One's own hand is within arm's reach of the headset (mm, hand centre to camera).
    max_hand_distance_mm: float = 1200.0
    #: An object with a target is within this distance of the headset (mm, object centre).
    max_object_distance_mm: float = 1500.0


@dataclass(frozen=True)
class CleanConfig:
    """All thresholds of ``show3d-kit clean`` (``pipelines/clean.toml``)."""

    finite: FiniteConfig = field(default_factory=FiniteConfig)
    rotation: RotationConfig = field(default_factory=RotationConfig)
    bones: BoneConfig = field(default_factory=BoneConfig)
    temporal: TemporalConfig = field(default_factory=TemporalConfig)
    hand_pair: HandPairConfig = field(default_factory=HandPairConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    cameras: CameraConfig = field(default_factory=CameraConfig)


def load_clean_config(path: str | Path | None) -> CleanConfig:
    """The config at ``path`` (unknown keys are refused), or the defaults when ``None``."""
    if path is None:
        return CleanConfig()
    return load_config(CleanConfig, path)
