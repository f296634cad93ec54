"""show3d-kit: the pipeline and local leaderboard kit for the SHOW3D Interaction Field Challenge."""

from __future__ import annotations

DISTRIBUTION = "show3d-kit"


def _read_version() -> str:
    """The kit's version: ``pyproject.toml``'s (the one source of it).

    Imported from a source checkout, the checkout's ``pyproject.toml`` (an editable
    install's metadata may be older); installed, the distribution's metadata, which the
    build copied from it. Nothing around an installed package is looked at.
    """
    from show3d_kit.resources import checkout_version

    checkout = checkout_version()
    if checkout is not None:
        return checkout
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        return "0+unknown"


def __getattr__(name: str) -> str:
    # Read on first use (PEP 562), so that importing the kit does not load importlib.metadata.
    if name == "__version__":
        value = _read_version()
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
