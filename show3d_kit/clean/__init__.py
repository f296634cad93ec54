"""Cleaning and splitting, the stage between ingest and training: drop geometrically
inconsistent annotations (``show3d-kit clean``), score the rejected set against a
synthetic mirror's truth (``clean-score``) and cut training and evaluation sets with
no overlap (``split``, ``split-check``). It may import data/, geometry/ and the
top-level modules; nothing of torch."""

from show3d_kit.clean.clean import clean_manifest, format_summary
from show3d_kit.clean.config import CleanConfig, load_clean_config
from show3d_kit.clean.score import format_score, score_rejected

__all__ = [
    "CleanConfig",
    "clean_manifest",
    "format_score",
    "format_summary",
    "load_clean_config",
    "score_rejected",
]
