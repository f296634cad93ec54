"""show3d-kit: the pipeline and local leaderboard kit for the SHOW3D Interaction Field Challenge."""

from __future__ import annotations

DISTRIBUTION = "show3d-kit"


def _read_version() -> str:
    """The installed distribution's version (pyproject.toml's, the one source of it).

    Falls back to the ``pyproject.toml`` beside the package for a source tree that was
    never installed.
    """
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        import tomllib
        from pathlib import Path

        pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
        if pyproject.is_file():
            return str(tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["version"])
        return "0+unknown"


def __getattr__(name: str) -> str:
    # Read on first use (PEP 562), so that importing the kit does not load importlib.metadata.
    if name == "__version__":
        value = _read_version()
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
