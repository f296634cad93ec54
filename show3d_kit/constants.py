"""Every fixed fact of the task and the paper, in one place.

Imports nothing of the kit. Sources: the official starter kit (restated in docs/format.md:
joint order, label rule, submission keys, metric thresholds) and the JSSR paper
with its supplement (the constants of the geometric stage and its losses).

Units are part of the names: ``_MM`` millimetres, ``_M`` metres, ``_PX`` pixels.
"""

from __future__ import annotations

from typing import Final

# --- joints (21 UmeTrack landmarks, as in HOT3D; docs/format.md "Joint order")
NUM_JOINTS: Final = 21
JOINT_NAMES: Final[tuple[str, ...]] = (
    "thumb_tip",
    "index_tip",
    "middle_tip",
    "ring_tip",
    "pinky_tip",
    "wrist",
    "thumb_intermediate",
    "thumb_distal",
    "index_proximal",
    "index_intermediate",
    "index_distal",
    "middle_proximal",
    "middle_intermediate",
    "middle_distal",
    "ring_proximal",
    "ring_intermediate",
    "ring_distal",
    "pinky_proximal",
    "pinky_intermediate",
    "pinky_distal",
    "palm_center",
)


def joint_index(name: str) -> int:
    """The index of the joint ``name`` in :data:`JOINT_NAMES` (the submission's joint order)."""
    try:
        return JOINT_NAMES.index(name)
    except ValueError:
        raise ValueError(f"no joint named {name!r}; joints: {', '.join(JOINT_NAMES)}") from None


WRIST: Final = joint_index("wrist")
PALM_CENTER: Final = joint_index("palm_center")
FINGERTIPS: Final[tuple[int, ...]] = (0, 1, 2, 3, 4)

# Kinematic chains from the wrist to each fingertip, and the palm arch.
FINGER_CHAINS: Final[tuple[tuple[int, ...], ...]] = (
    (5, 6, 7, 0),
    (5, 8, 9, 10, 1),
    (5, 11, 12, 13, 2),
    (5, 14, 15, 16, 3),
    (5, 17, 18, 19, 4),
)
PALM_ARCH: Final[tuple[int, ...]] = (6, 8, 11, 14, 17)


def _bones() -> tuple[tuple[int, int], ...]:
    out: list[tuple[int, int]] = []
    for chain in FINGER_CHAINS + (PALM_ARCH,):
        out.extend(zip(chain[:-1], chain[1:]))
    return tuple(out)


#: (parent, child) joint pairs: the finger chains then the palm arch (24 bones).
BONES: Final[tuple[tuple[int, int], ...]] = _bones()

# --- hands -----------------------------------------------------------------
HANDS: Final[tuple[str, ...]] = ("left", "right")
#: Keys of ``hand_pose.json`` v2: left is "0", right is "1".
HAND_POSE_KEYS: Final[dict[str, str]] = {"left": "0", "right": "1"}
#: Submission / label keys of the two fields.
FIELD_KEYS: Final[dict[str, str]] = {"left": "left_to_object", "right": "right_to_object"}

# --- views -----------------------------------------------------------------
VIEWS: Final[tuple[str, ...]] = ("headset0", "headset1")
VIDEO_FPS: Final = 60
#: Official frame size (portrait): ImageSizeX wide, ImageSizeY high.
OFFICIAL_IMAGE_WIDTH_PX: Final = 1024
OFFICIAL_IMAGE_HEIGHT_PX: Final = 1280

# --- label rule (docs/format.md "The label rule") ---------------------------
#: A hand (and the object) count only with confidence strictly above this.
CONFIDENCE_THRESHOLD: Final = 0.5
#: Which views' ``is_synthesized`` flags remove a frame's targets.
#: "headset0": the starter kit's labels.jsonl rule (single view), the kit's default,
#: so that local scores are those of the leaderboard's labels.
#: "both": the starter kit's multi-view dataset rule (either view synthesized).
VIEW_RULES: Final[tuple[str, ...]] = ("headset0", "both")
DEFAULT_VIEW_RULE: Final = "headset0"

# --- submission ------------------------------------------------------------
SAMPLE_ID_FORMAT: Final = "{subject}/{scene}:{frame:06d}"
SUBMISSION_MEMBER: Final = "predictions.jsonl"


def make_sample_id(subject: str, scene: str, frame_index: int) -> str:
    """The official ``sample_id``: ``<subject>/<scene_id>:<frame_index, 6 digits>``."""
    return SAMPLE_ID_FORMAT.format(subject=subject, scene=scene, frame=int(frame_index))


def object_alias_of_scene(scene_id: str) -> str:
    """The object alias is the scene id up to its first ``_`` (docs/format.md "A mirror on disk")."""
    return scene_id.split("_", 1)[0]


# --- metrics (docs/format.md "The metrics") ---------------------------------
ACC_THRESHOLDS_MM: Final[tuple[float, ...]] = (10.0, 50.0, 100.0)

# --- the JSSR paper and its supplement -------------------------------------
#: Stereo pairs a temporal variant sees: the target and six neighbours.
TEMPORAL_WINDOW: Final = 7
#: Video frames between the frames of a temporal window (``f + stride k``, ``k = -3..3``).
#: The paper gives seven stereo pairs but not their spacing; the kit spaces them one
#: step of the official baseline's 10 fps sampling apart (docs/format.md
#: "Reference numbers": 10 fps of the 60 fps videos), as docs/data.md and docs/clean_split.md say.
WINDOW_STRIDE_FRAMES: Final = 6
#: Formats of the frame store (show3d_kit/data/frame_codec.py): plain uint8 arrays,
#: lossless PNG rows, visually lossless JPEG rows.
STORE_FORMATS: Final[tuple[str, ...]] = ("npy", "png", "jpeg")
#: Candidate depths along each calibrated ray (eq:epipolar).
EPIPOLAR_CANDIDATES_K: Final = 32
#: Image-plane offsets of the shared support: centre, left, right, up, down (eq:support).
SUPPORT_OFFSETS: Final[tuple[tuple[float, float], ...]] = (
    (0.0, 0.0),
    (-1.0, 0.0),
    (1.0, 0.0),
    (0.0, -1.0),
    (0.0, 1.0),
)
#: Log-spaced depth multipliers in [exp(-0.25), exp(0.25)] (eq:support).
SUPPORT_DEPTH_MULTIPLIERS: Final = 9
SUPPORT_LOG_DEPTH_HALF_RANGE: Final = 0.25
#: 21 x 5 x 9 candidates per hand (eq:support).
SUPPORT_CANDIDATES: Final = NUM_JOINTS * len(SUPPORT_OFFSETS) * SUPPORT_DEPTH_MULTIPLIERS
#: Offset radius clamp, in normalised image coordinates (eq:support).
SUPPORT_RADIUS_MIN: Final = 0.04
SUPPORT_RADIUS_MAX: Final = 0.08
#: Dimension of the pair feature z_k (eq:pair-feature, eq:surface-score).
PAIR_FEATURE_DIM: Final = 48
#: Width of the soft target over candidates (eq:soft-target), millimetres.
SOFT_TARGET_SIGMA_MM: Final = 35.0
#: Weights of L_surf (eq:surface-loss).
SURF_LOSS_KL_WEIGHT: Final = 0.02
SURF_LOSS_ADE_WEIGHT: Final = 0.05
SURF_LOSS_ADE_SCALE_MM: Final = 100.0
SURF_LOSS_GATE_WEIGHT: Final = 0.05
#: Optimizer steps at the start during which only L_surf trains (the paper: none).
SELECTOR_WARMUP_STEPS: Final = 0
#: epsilon of the best convex coefficient (eq:gate-target).
GATE_TARGET_EPS: Final = 1e-6
#: Millimetres per metre: candidates live in metres, fields in millimetres.
MM_PER_M: Final = 1000.0

# --- training settings of the paper (Experiments, "Protocol") --------------
PAPER_EPOCHS: Final = 8
PAPER_INPUT_SIZE_PX: Final = 512
PAPER_GLOBAL_BATCH: Final = 16
PAPER_LR_BACKBONE: Final = 1e-5
PAPER_LR_HEAD: Final = 1e-4
PAPER_REMOVED_ANNOTATIONS: Final = 535
PAPER_TRAIN_TARGETS: Final = 72_307
PAPER_EVAL_TARGETS: Final = 12_201

# --- the official ResNet-50 baseline (docs/format.md "Reference numbers")
OFFICIAL_BASELINE_INPUT_PX: Final = 224
OFFICIAL_BASELINE_MLP: Final[tuple[int, int]] = (512, 512)
OFFICIAL_BASELINE_DROPOUT: Final = 0.5
IMAGENET_MEAN: Final[tuple[float, float, float]] = (0.485, 0.456, 0.406)
IMAGENET_STD: Final[tuple[float, float, float]] = (0.229, 0.224, 0.225)

#: The five rows of the paper's Table 1, in order.
ABLATION_VARIANTS: Final[tuple[str, ...]] = (
    "official_resnet50",
    "dino_direct",
    "temporal7",
    "twoview_endpoints",
    "full_jssr",
)
ABLATION_ROW_NAMES: Final[dict[str, str]] = {
    "official_resnet50": "Official ResNet-50",
    "dino_direct": "DINO-Direct",
    "temporal7": "+ Temporal7",
    "twoview_endpoints": "+ Two-view Endpoints",
    "full_jssr": "+ Full JSSR",
}
