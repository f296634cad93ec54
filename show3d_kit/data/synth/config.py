"""The synthetic mirror's settings (``pipelines/synth.toml``), as a frozen dataclass.

Every field has a default, so an empty TOML file gives the kit's default demo
mirror. Sizes are those of the written videos (the calibration is for them).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SynthConfig:
    """What to render and how messy to make it (see ``docs/synth.md``)."""

    # --- videos and cameras (FORMAT.md "On-disk layout", calibration) -----
    width_px: int = 128
    height_px: int = 160
    #: fx = fy = focal_ratio * width_px (1.0: about 53 deg wide, 64 deg high).
    focal_ratio: float = 1.0
    frames_per_recording: int = 240
    #: Distance between the two cameras of the headset.
    baseline_mm: float = 100.0
    #: Each camera is turned outwards by this angle.
    toe_out_deg: float = 4.0
    #: Surface samples per pixel of footprint at 300 mm (splat density).
    samples_per_px: float = 1.0
    #: Gaussian sensor noise, grey levels (independent per view).
    noise_sigma: float = 2.0

    # --- recordings --------------------------------------------------------
    train_subjects: int = 3
    train_recordings: int = 16
    #: Recordings of the one held-out test subject (0: no test subject).
    test_recordings: int = 4
    objects: tuple[str, ...] = ("mug", "cansoup", "keyboard", "milk", "mustard", "dumbbell")
    actions: tuple[str, ...] = ("pick-up-put-down", "inspecting", "moving-around")
    #: The test manifest samples every ``test_stride``-th frame (12: 5 fps).
    test_stride: int = 12
    #: Per-subject hand scale is drawn in [1 - s, 1 + s].
    hand_scale_spread: float = 0.08

    # --- messy parts of real data -----------------------------------------
    #: Mean number of runs per recording and view of ``is_synthesized`` poses.
    synthesized_runs: float = 0.6
    #: Mean number of runs per recording without an object pose (no key).
    object_missing_runs: float = 0.4
    #: Mean number of runs per recording with object confidence <= 0.5.
    object_low_confidence_runs: float = 0.3
    #: Mean number of runs per recording and hand without a hand key.
    hand_missing_runs: float = 0.3
    #: Mean number of runs per recording and hand with null landmarks.
    hand_null_runs: float = 0.25
    #: Mean number of runs per recording and hand with confidence <= 0.5.
    hand_low_confidence_runs: float = 0.3
    #: Longest messy run, frames.
    max_run_frames: int = 10
    #: Fraction of recordings whose object ``t`` is written as a 3x1 nested list.
    t_column_fraction: float = 0.3

    # --- inconsistent annotations (the cleaning stage's ground truth) -----
    #: Fraction of the sampled (every ``test_stride``-th) target frames made inconsistent.
    inconsistency_rate: float = 0.015
    #: But at least this many of each kind.
    inconsistencies_min_per_kind: int = 3
    #: Sampled frames kept clean on each side of an inconsistent frame.
    inconsistency_margin_samples: int = 3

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
