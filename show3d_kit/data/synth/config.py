"""The synthetic mirror's settings (``pipelines/synth.toml``), as a frozen dataclass.

Every field has a default, so an empty TOML file gives the kit's default demo
mirror. Sizes are those of the written videos (the calibration is for them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from show3d_kit.config import in_range


@dataclass(frozen=True)
class SynthConfig:
    """What to render and how messy to make it (see ``docs/synth.md``)."""

    # --- videos and cameras (docs/format.md "A mirror on disk", "Camera calibration") -----
    width_px: int = field(default=128, metadata=in_range(ge=16))
    height_px: int = field(default=160, metadata=in_range(ge=16))
    #: fx = fy = focal_ratio * width_px (1.0: about 53 deg wide, 64 deg high).
    focal_ratio: float = field(default=1.0, metadata=in_range(gt=0.0))
    frames_per_recording: int = field(default=240, metadata=in_range(ge=1))
    #: Distance between the two cameras of the headset.
    baseline_mm: float = field(default=100.0, metadata=in_range(gt=0.0))
    #: Each camera is turned outwards by this angle.
    toe_out_deg: float = field(default=4.0, metadata=in_range(gt=-90.0, lt=90.0))
    #: Surface samples per pixel of footprint at 300 mm (splat density).
    samples_per_px: float = field(default=1.0, metadata=in_range(gt=0.0))
    #: Gaussian sensor noise, grey levels (independent per view).
    noise_sigma: float = field(default=2.0, metadata=in_range(ge=0.0))
    # --- recordings --------------------------------------------------------
    train_subjects: int = field(default=3, metadata=in_range(ge=1))
    train_recordings: int = field(default=16, metadata=in_range(ge=1))
    #: Recordings of the one held-out test subject (0: no test subject).
    test_recordings: int = field(default=4, metadata=in_range(ge=0))
    objects: tuple[str, ...] = ("mug", "cansoup", "keyboard", "milk", "mustard", "dumbbell")
    actions: tuple[str, ...] = ("pick-up-put-down", "inspecting", "moving-around")
    #: The test manifest samples every ``test_stride``-th frame (12: 5 fps).
    test_stride: int = field(default=12, metadata=in_range(ge=1))
    #: Per-subject hand scale is drawn in [1 - s, 1 + s].
    hand_scale_spread: float = field(default=0.08, metadata=in_range(ge=0.0, lt=1.0))
    # --- messy parts of real data -----------------------------------------
    #: Mean number of runs per recording and view of ``is_synthesized`` poses.
    synthesized_runs: float = field(default=0.6, metadata=in_range(ge=0.0))
    #: Mean number of runs per recording without an object pose (no key).
    object_missing_runs: float = field(default=0.4, metadata=in_range(ge=0.0))
    #: Mean number of runs per recording with object confidence <= 0.5.
    object_low_confidence_runs: float = field(default=0.3, metadata=in_range(ge=0.0))
    #: Mean number of runs per recording and hand without a hand key.
    hand_missing_runs: float = field(default=0.3, metadata=in_range(ge=0.0))
    #: Mean number of runs per recording and hand with null landmarks.
    hand_null_runs: float = field(default=0.25, metadata=in_range(ge=0.0))
    #: Mean number of runs per recording and hand with confidence <= 0.5.
    hand_low_confidence_runs: float = field(default=0.3, metadata=in_range(ge=0.0))
    #: Longest messy run, frames.
    max_run_frames: int = field(default=10, metadata=in_range(ge=1))
    #: Fraction of recordings whose object ``t`` is written as a 3x1 nested list.
    t_column_fraction: float = field(default=0.3, metadata=in_range(ge=0.0, le=1.0))
    # --- inconsistent annotations (the cleaning stage's ground truth) -----
    #: Fraction of the sampled (every ``test_stride``-th) target frames made inconsistent.
    inconsistency_rate: float = field(default=0.015, metadata=in_range(ge=0.0, le=1.0))
    #: But at least this many of each kind.
    inconsistencies_min_per_kind: int = field(default=3, metadata=in_range(ge=0))
    #: Sampled frames kept clean on each side of an inconsistent frame.
    inconsistency_margin_samples: int = field(default=3, metadata=in_range(ge=0))

    def __post_init__(self) -> None:
        if self.width_px < 16 or self.height_px < 16:
            raise ValueError("synth: width_px and height_px must be at least 16")
        if self.width_px >= self.height_px:
            raise ValueError(
                "synth: frames are portrait (width_px < height_px), as the official videos"
            )
        if self.frames_per_recording < 2 * self.test_stride:
            raise ValueError("synth: frames_per_recording must be at least 2 * test_stride")
        if self.train_subjects < 1 or self.train_recordings < 1:
            raise ValueError("synth: need at least one training subject and recording")
        if not self.objects:
            raise ValueError("synth: objects is empty")
