"""Config files (TOML in ``pipelines/``) loaded into frozen dataclasses.

Unknown keys are rejected with the file and the key named, and so are values
of the wrong type, non-finite numbers (TOML's ``nan`` and ``inf``) and numbers
outside the range a field declares in its metadata (:func:`in_range`), e.g.::

    lr_head: float = field(default=1e-4, metadata=in_range(gt=0.0))

Nested dataclasses load from TOML tables. The resolved config (every field,
defaults included) is what goes with every output.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from show3d_kit.errors import KitError

T = TypeVar("T")

#: The field-metadata key of a number's allowed range.
RANGE_KEY = "range"


@dataclasses.dataclass(frozen=True)
class Range:
    """Bounds of a config number (each optional): ``gt``/``ge`` below, ``lt``/``le`` above."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def __str__(self) -> str:
        low = (
            f"> {self.gt:g}"
            if self.gt is not None
            else f">= {self.ge:g}"
            if self.ge is not None
            else ""
        )
        high = (
            f"< {self.lt:g}"
            if self.lt is not None
            else f"<= {self.le:g}"
            if self.le is not None
            else ""
        )
        if low and high:
            left = "(" if self.gt is not None else "["
            right = ")" if self.lt is not None else "]"
            lo = self.gt if self.gt is not None else self.ge
            hi = self.lt if self.lt is not None else self.le
            return f"in {left}{lo:g}, {hi:g}{right}"
        return low or high or "any number"

    def holds(self, value: float) -> bool:
        return not (
            (self.gt is not None and not value > self.gt)
            or (self.ge is not None and not value >= self.ge)
            or (self.lt is not None and not value < self.lt)
            or (self.le is not None and not value <= self.le)
        )


def in_range(
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> dict[str, Range]:
    """Field metadata declaring a number's allowed range (checked by the loader).

    On a tuple or list field the range applies to each element.
    """
    return {RANGE_KEY: Range(gt=gt, ge=ge, lt=lt, le=le)}


def _check_range(value: Any, rng: Range, where: str, path: Path | None) -> None:
    values = value if isinstance(value, (tuple, list)) else (value,)
    for v in values:
        if isinstance(v, (int, float)) and not isinstance(v, bool) and not rng.holds(v):
            raise KitError(f"{where} = {v!r} is out of range: expected {rng}", path=path)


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
        try:
            number = float(value)
        except OverflowError:
            raise KitError(f"{where}: {value} is too large for a number", path=path) from None
        if not math.isfinite(number):
            raise KitError(f"{where}: expected a finite number, got {value!r}", path=path)
        return number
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
        rng = fields[name].metadata.get(RANGE_KEY)
        if rng is not None and kwargs[name] is not None:
            _check_range(kwargs[name], rng, key, path)
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise KitError(f"config is incomplete: {err}", path=path) from None
    except ValueError as err:
        raise KitError(str(err), path=path) from None


def load_config(cls: type[T], path: str | Path, overrides: dict[str, Any] | None = None) -> T:
    """Load a TOML file into dataclass ``cls``; ``overrides`` are dotted keys set on top."""
    path = Path(path)
    if path.is_dir():
        raise KitError("is a folder, expected a config file (.toml)", path=path)
    if not path.is_file():
        raise KitError("config file not found", path=path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as err:
        raise KitError(
            f"not UTF-8 text (byte {err.start}); a config is a TOML file", path=path
        ) from None
    except OSError as err:
        raise KitError(f"cannot read the config ({err.strerror})", path=path) from None
    except tomllib.TOMLDecodeError as err:
        raise KitError(f"not valid TOML: {err}", path=path) from None
    for dotted, value in (overrides or {}).items():
        set_dotted(data, dotted, value, path)
    return from_dict(cls, data, path=path)


def set_dotted(data: dict[str, Any], dotted: str, value: Any, path: Path | None = None) -> None:
    """Set ``data["a"]["b"] = value`` for ``dotted`` = ``"a.b"`` (an override such as ``--set``)."""
    node = data
    *parents, leaf = dotted.split(".")
    if not leaf or not all(parents):
        raise KitError(f"override {dotted!r}: empty key part", path=path)
    for i, p in enumerate(parents):
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            table = ".".join(parents[: i + 1])
            raise KitError(
                f"override {dotted}={value!r}: {table} is a value, not a table of keys", path=path
            )
    node[leaf] = value


def to_dict(config: Any) -> dict[str, Any]:
    """The resolved config as plain data (for JSON and checkpoints)."""
    return dataclasses.asdict(config)
