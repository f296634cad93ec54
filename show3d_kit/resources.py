"""Where the kit finds its own files: the default configs and, in a checkout, the repository.

The default configs exist once, in the repository's ``pipelines/`` (the folder the Make
chain and users edit). ``show3d_kit/pipelines`` is a symbolic link to it, so the package
reads them as its own resource (``importlib.resources``) however it is run: from the
checkout (``PYTHONPATH`` or an editable install) or from a wheel, which carries the files
themselves (``pyproject.toml``, ``[tool.setuptools.package-data]``).

:func:`source_checkout` tells a source checkout from an installed package: only the
former has a git commit (:func:`show3d_kit.provenance.git_commit`) and a
``pyproject.toml`` whose version is the kit's.

Light on purpose (no third-party import): ``show3d-kit --help`` loads it.
"""

from __future__ import annotations

import tomllib
from functools import cache
from importlib.resources import files
from pathlib import Path

from show3d_kit import DISTRIBUTION
from show3d_kit.errors import KitError

PACKAGE = "show3d_kit"
#: The configs' folder, inside the package (a link to the repository's ``pipelines/``).
PIPELINES = "pipelines"


def package_dir() -> Path:
    """The folder of the imported ``show3d_kit`` package."""
    root = files(PACKAGE)
    if not isinstance(root, Path):
        raise KitError(f"the kit is imported from {root} (an archive?): install it as files")
    return root


def pipelines_dir() -> Path:
    """The default configs' folder (``pipelines/`` of the checkout, or the wheel's copy)."""
    folder = package_dir() / PIPELINES
    if not folder.is_dir():
        raise KitError(
            f"{folder}: the kit's default configs are missing (a broken install or checkout: "
            f"reinstall {DISTRIBUTION})"
        )
    return folder.resolve()


def pipeline_file(relative: str | Path) -> Path:
    """The default config ``pipelines/<relative>``, e.g. ``variants/dino_direct.smoke.toml``.

    The path need not exist (callers report a missing file with its name)."""
    return pipelines_dir() / relative


def resolve_config_path(path: str | Path) -> Path:
    """A config path as a user or a config file names it: as given when it is absolute or
    exists from the working folder; ``pipelines/<rest>`` otherwise means the kit's own
    ``pipeline_file(rest)``, so that configs naming ``pipelines/...`` work outside the checkout."""
    p = Path(path)
    if p.is_absolute() or p.exists() or not p.parts or p.parts[0] != PIPELINES:
        return p
    return pipeline_file(Path(*p.parts[1:]))


@cache
def source_checkout() -> Path | None:
    """The repository root when the kit is imported from a source checkout, else None.

    A checkout is the package folder's parent holding a ``pyproject.toml`` that names
    ``show3d-kit``; an installed package's parent (``site-packages``) holds none, and
    nothing further up (a repository enclosing a venv, say) is looked at."""
    root = package_dir().resolve().parent
    pyproject = root / "pyproject.toml"
    try:
        name = tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["name"]
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, KeyError, TypeError):
        return None
    return root if name == DISTRIBUTION else None


def checkout_version() -> str | None:
    """``project.version`` of the checkout's ``pyproject.toml``; None for an installed kit."""
    root = source_checkout()
    if root is None:
        return None
    data = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))
    return str(data["project"]["version"])
