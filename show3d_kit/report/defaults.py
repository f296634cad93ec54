"""The report's command-line defaults, in a module light enough for ``show3d-kit --help``."""

from __future__ import annotations

#: The ``--frames`` default: overlay frames per variant.
DEFAULT_FRAMES = 4
#: The ``--seed`` default: seed of the overlay frame choice.
DEFAULT_SEED = 0
