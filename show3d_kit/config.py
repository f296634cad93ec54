"""Config files (TOML in ``pipelines/``) loaded into frozen dataclasses.

Unknown keys are rejected with the file and the key named, and so are values
of the wrong type. Nested dataclasses load from TOML tables. The resolved
config (every field, defaults included) is what goes with every output.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from show3d_kit.errors import KitError

T = TypeVar("T")


def _check_type(value: Any, annotation: Any, where: str, path: Path | None) -> Any:
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if annotation is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        for arg in args:
            if arg is type(None) and value is None:
                return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _check_type(value, arg, where, path)
            except KitError as err:
                errors.append(str(err))
        raise KitError(f"{where}: {value!r} does not match {annotation}", path=path)
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, dict):
            raise KitError(f"{where}: expected a table, got {value!r}", path=path)
        return from_dict(annotation, value, path=path, where=where)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise KitError(f"{where}: expected a list, got {value!r}", path=path)
        inner = args[0] if args else Any
        items = [_check_type(v, inner, f"{where}[{i}]", path) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise KitError(f"{where}: expected a number, got {value!r}", path=path)
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise KitError(f"{where}: expected an integer, got {value!r}", path=path)
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise KitError(f"{where}: expected true or false, got {value!r}", path=path)
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise KitError(f"{where}: expected a string, got {value!r}", path=path)
        return value
    return value


def from_dict(
    cls: type[T], data: dict[str, Any], *, path: Path | None = None, where: str = ""
) -> T:
    """Build dataclass ``cls`` from ``data``, rejecting unknown keys and wrong types."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        prefix = f"[{where}] " if where else ""
        raise KitError(
            f"{prefix}unknown config key {unknown[0]!r}; known keys: {', '.join(sorted(fields))}",
            path=path,
        )
    kwargs = {}
    for name, value in data.items():
        key = f"{where}.{name}" if where else name
        kwargs[name] = _check_type(value, hints[name], key, path)
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise KitError(f"config is incomplete: {err}", path=path) from None
    except ValueError as err:
        raise KitError(str(err), path=path) from None


def load_config(cls: type[T], path: str | Path, overrides: dict[str, Any] | None = None) -> T:
    """Load a TOML file into dataclass ``cls``; ``overrides`` are dotted keys set on top."""
    path = Path(path)
    if not path.is_file():
        raise KitError("config file not found", path=path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise KitError(f"not valid TOML: {err}", path=path) from None
    for dotted, value in (overrides or {}).items():
        node = data
        *parents, leaf = dotted.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return from_dict(cls, data, path=path)


def to_dict(config: Any) -> dict[str, Any]:
    """The resolved config as plain data (for JSON and checkpoints)."""
    return dataclasses.asdict(config)
