"""The synthetic SHOW3D mirror: the kit's embedded default data set.

``generate_mirror(out_dir, config, seed)`` writes the official on-disk layout
(docs/format.md "A mirror on disk") from a rendered scene: a moving
stereo headset, two 21-joint hands and a textured object, with the messy parts
of real annotations and a list of inconsistent annotations planted on purpose
(``synth_truth.json``). See ``docs/synth.md``. It may import data/, geometry/ and the
top-level modules.
"""

from __future__ import annotations

from pathlib import Path

from show3d_kit.config import load_config
from show3d_kit.data.synth.config import SynthConfig
from show3d_kit.data.synth.corrupt import KINDS
from show3d_kit.data.synth.mirror import TRUTH_FILE, generate_mirror

#: The default config file, under the kit's default configs (show3d_kit/resources.py).
DEFAULT_CONFIG = "synth.toml"


def load_synth_config(path: str | Path | None = None) -> SynthConfig:
    """``pipelines/synth.toml`` (or ``path``) as a :class:`SynthConfig`."""
    from show3d_kit.resources import pipeline_file

    return load_config(SynthConfig, pipeline_file(DEFAULT_CONFIG) if path is None else path)


__all__ = [
    "DEFAULT_CONFIG",
    "KINDS",
    "SynthConfig",
    "TRUTH_FILE",
    "generate_mirror",
    "load_synth_config",
]
