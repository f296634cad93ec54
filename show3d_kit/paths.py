"""Inputs and outputs of a command never alias: refused before anything is written.

:func:`check_distinct` refuses an output that is the same file as an input
(symbolic and hard links resolved with :func:`os.path.samefile` where both
exist), two outputs that are the same file, and an output folder that is
replaced whole while an input lies inside it. :data:`COMMAND_PATHS` says, for
every command of the CLI, which of its parameters are inputs and which outputs;
:func:`guard_paths` makes a click command run the check on its arguments first.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click

from show3d_kit.errors import KitError
from show3d_kit.ownership import check_replaceable_folder, refuse_foreign_file

#: A label (the option as the user typed it) and a path.
Named = tuple[str, Path]


def same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name the same file (links resolved; the same path if missing)."""
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def lies_in(inner: Path, folder: Path) -> bool:
    """Whether ``inner`` is ``folder`` or lies below it (links resolved)."""
    if same_file(inner, folder):
        return True
    real_inner, real_folder = os.path.realpath(inner), os.path.realpath(folder)
    return real_inner.startswith(real_folder.rstrip(os.sep) + os.sep)


def check_distinct(
    inputs: Iterable[Named], outputs: Iterable[Named], replaced_folders: Iterable[Named] = ()
) -> None:
    """Raise :class:`KitError` if an output aliases an input or another output.

    ``outputs`` are files (or folders written into); ``replaced_folders`` are
    output folders replaced whole, so no input may lie inside them.
    """
    inputs, outputs, folders = list(inputs), list(outputs), list(replaced_folders)
    written = outputs + folders
    for i, (oname, out) in enumerate(written):
        for iname, inp in inputs:
            if same_file(out, inp):
                raise KitError(
                    f"{oname} {out} is the same file as the input {iname} {inp}; "
                    "refusing to overwrite an input (choose another output)"
                )
        for oname2, out2 in written[i + 1 :]:
            if same_file(out, out2):
                raise KitError(
                    f"{oname} and {oname2} are the same file ({out}); give two different paths"
                )
    for fname, folder in folders:
        for iname, inp in inputs:
            if lies_in(inp, folder):
                raise KitError(
                    f"{fname} {folder} would be replaced whole, but the input {iname} {inp} "
                    "lies inside it; choose another output folder"
                )


Derive = Callable[[Mapping[str, Any]], list[tuple[str, Path]]]


@dataclass(frozen=True)
class CommandPaths:
    """Which parameters of one command are read and which are written."""

    inputs: tuple[str, ...]
    #: Output files.
    outputs: tuple[str, ...] = ()
    #: Output folders replaced whole (no input may lie inside).
    replaced_folders: tuple[str, ...] = ()
    #: Output folders written into, file by file.
    folders: tuple[str, ...] = ()
    #: More output files implied by the parameters (e.g. NAME.json beside NAME.zip).
    derived: Derive | None = field(default=None)
    #: More inputs implied by the parameters (e.g. the paths of report's --pred NAME=PATH).
    derived_inputs: Derive | None = field(default=None)


def _in_folder(param: str, label: str, *names: str) -> Derive:
    def derive(params: Mapping[str, Any]) -> list[tuple[str, Path]]:
        folder = params.get(param)
        return [] if folder is None else [(label, Path(folder) / n) for n in names]

    return derive


def _package_report(params: Mapping[str, Any]) -> list[tuple[str, Path]]:
    out = params.get("out")
    return [] if out is None else [("the report of --out", Path(out).with_suffix(".json"))]


def _named_preds(params: Mapping[str, Any]) -> list[tuple[str, Path]]:
    out = []
    for text in params.get("preds") or ():
        name, sep, path = str(text).partition("=")
        if sep and path:
            out.append((f"--pred {name}", Path(path)))
    return out


COMMAND_PATHS: dict[str, CommandPaths] = {
    "baseline": CommandPaths(("train", "manifest"), ("out",)),
    "clean": CommandPaths(
        ("raw", "config_path", "meshes_dir"), ("out_clean", "out_rejected", "summary_path")
    ),
    "clean-score": CommandPaths(("rejected_path", "truth_path", "raw_path"), ("json_path",)),
    "compare": CommandPaths(("pred_a", "pred_b", "labels", "manifest"), ("json_out",)),
    "diagnose": CommandPaths(("checkpoints", "manifest", "store"), ("json_out",), folders=("out",)),
    "ensemble": CommandPaths(("inputs",), ("out",)),
    "evaluate": CommandPaths(("pred", "labels", "manifest"), ("json_out",)),
    "extract": CommandPaths(("manifest", "root"), folders=("store",)),
    "finetune": CommandPaths(
        ("base", "train_manifest", "store", "config_path"),
        folders=("out",),
        derived=_in_folder("out", "--out", "checkpoint.pt", "run.json", "log.jsonl"),
    ),
    "ingest": CommandPaths(("root", "manifest", "meshes_dir"), ("out",)),
    "labels": CommandPaths(("manifest",), ("out",)),
    "features": CommandPaths(("store", "model_config"), (), ("out",)),
    "package": CommandPaths(("predictions", "manifest"), ("out",), derived=_package_report),
    "predict": CommandPaths(("checkpoint", "manifest", "store", "experts"), ("out",)),
    "report": CommandPaths(
        ("results_dir", "eval_manifest", "store"),
        (),
        ("out_dir",),
        derived_inputs=_named_preds,
    ),
    "split": CommandPaths(
        ("clean", "config_path"),
        derived=_in_folder(
            "out_dir", "--out", "train.parquet", "eval.parquet", "split_report.json"
        ),
    ),
    "plan": CommandPaths(("manifest", "config_path"), ("json_out",)),
    "science": CommandPaths(
        ("config_path", "train_manifest", "eval_manifest", "store", "features"), folders=("out",)
    ),
    "subsample": CommandPaths(("manifest",), ("out",)),
    "synth": CommandPaths(("config_path", "meshes_dir"), (), ("out_dir",)),
    "synth-prior": CommandPaths(("mirror_dir", "manifests", "store"), (), ("out_dir",)),
    "train": CommandPaths(
        ("config_path", "model_config", "train_manifest", "store", "init_checkpoint"),
        folders=("out",),
        derived=_in_folder("out", "--out", "checkpoint.pt", "run.json", "log.jsonl"),
    ),
    "train-all": CommandPaths(
        ("train_manifest", "eval_manifest", "store", "config_path"), folders=("out",)
    ),
    "validate": CommandPaths(("submission", "manifest"), ("json_out",)),
}


def _label(cmd: click.Command, name: str) -> str:
    for p in cmd.params:
        if p.name == name:
            if isinstance(p, click.Option):
                return max(p.opts, key=len)
            return p.human_readable_name
    return name


def _named(cmd: click.Command, params: Mapping[str, Any], names: Iterable[str]) -> list[Named]:
    out: list[Named] = []
    for name in names:
        value = params.get(name)
        values = value if isinstance(value, (list, tuple)) else (value,)
        out.extend((_label(cmd, name), Path(v)) for v in values if v is not None)
    return out


def check_command_paths(cmd: click.Command, params: Mapping[str, Any]) -> None:
    """Run :func:`check_distinct` on ``cmd``'s parameters as :data:`COMMAND_PATHS` lists them."""
    spec = COMMAND_PATHS.get(cmd.name or "")
    if spec is None:
        return
    files = _named(cmd, params, spec.outputs) + (spec.derived(params) if spec.derived else [])
    folders = _named(cmd, params, spec.folders)
    replaced = _named(cmd, params, spec.replaced_folders)
    inputs = _named(cmd, params, spec.inputs)
    inputs += spec.derived_inputs(params) if spec.derived_inputs else []
    check_distinct(inputs, files + folders, replaced)
    # what atomic.py would refuse at the end, refused before the work
    for _, path in files:
        refuse_foreign_file(path)
    for _, path in folders:
        if path.exists() and not path.is_dir():
            raise KitError("is a file, expected a folder", path=path)
    for _, path in replaced:
        check_replaceable_folder(path, cmd.name or "")


def guard_paths(cmd: click.Command) -> click.Command:
    """Make ``cmd`` check its inputs and outputs (:func:`check_command_paths`) before it runs."""
    callback = cmd.callback
    if callback is None or cmd.name not in COMMAND_PATHS:
        return cmd

    @functools.wraps(callback)
    def checked(*args: Any, **kwargs: Any) -> Any:
        check_command_paths(cmd, kwargs)
        return callback(*args, **kwargs)

    cmd.callback = checked
    return cmd
