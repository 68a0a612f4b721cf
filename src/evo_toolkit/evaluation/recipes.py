"""Evaluation recipes: read, check, override, and the datasets they name (set up by their protocol)."""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from torch.utils.data import Dataset

from evo_toolkit.data.protocols import get_protocol
from evo_toolkit.odometry import FLOW_SOURCES, POSE_HEAD_CHOICES

__all__ = [
    "METHOD_KINDS",
    "RENAMED_DATASET_ARGS",
    "apply_overrides",
    "build_datasets",
    "check_against_protocol",
    "load_recipe",
    "protocol_dataset_args",
]

#: Method kinds of an evaluation recipe.
METHOD_KINDS = ("flow", "odometry", "frames")


def apply_overrides(recipe: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Return a copy of ``recipe`` with ``key.sub=value`` overrides applied (values parsed as YAML).

    A numeric part indexes a list, so ``methods.0.checkpoint=/ckpt/x.pt`` sets the first method's
    checkpoint (``methods=[...]`` still replaces the whole list).

    Raises:
        ValueError: for an override without ``=``, or a list index that is out of range or follows
            a value that is not a list.
    """
    out = copy.deepcopy(recipe)
    for item in overrides:
        if "=" not in item:
            raise ValueError(
                f"override {item!r}: expected KEY=VALUE (e.g. dataset.init_args.root=/data/mvsec)"
            )
        key, text = item.split("=", 1)
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ValueError(f"override {item!r}: the value is not valid YAML ({e})") from e
        parts = key.strip().split(".")
        node: Any = out
        for depth, p in enumerate(parts):
            last = depth == len(parts) - 1
            if isinstance(node, list):
                if not p.lstrip("-").isdigit() or not -len(node) <= int(p) < len(node):
                    raise ValueError(
                        f"override {item!r}: {'.'.join(parts[:depth]) or 'recipe'} is a list of "
                        f"{len(node)}; {p!r} is not an index into it"
                    )
                if last:
                    node[int(p)] = value
                    break
                if not isinstance(node[int(p)], (dict, list)):
                    node[int(p)] = {}
                node = node[int(p)]
                continue
            if last:
                node[p] = value
                break
            if not isinstance(node.get(p), (dict, list)):
                node[p] = {}
            node = node[p]
    return out


def load_recipe(path: str | os.PathLike, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Read an evaluation recipe and check its fields.

    Raises:
        FileNotFoundError: missing file.
        ValueError: a missing or malformed field (named in the message).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"evaluation recipe not found: {p}")
    try:
        recipe = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError, RecursionError) as e:
        raise ValueError(f"{p}: not valid YAML ({e})") from e
    if not isinstance(recipe, dict):
        raise ValueError(f"{p}: expected a mapping at the top level")
    recipe = apply_overrides(recipe, overrides)
    for key in ("protocol", "dataset", "methods", "output_dir"):
        if key not in recipe:
            raise ValueError(f"{p}: missing field {key!r}")
    try:
        get_protocol(recipe["protocol"])  # raises with the registered names
    except ValueError as e:
        raise ValueError(f"{p}: field 'protocol': {e}") from e
    ds = recipe["dataset"]
    if not isinstance(ds, dict) or not isinstance(ds.get("class_path"), str):
        raise ValueError(f"{p}: field 'dataset' needs class_path (a 'module.Class' string; and init_args)")
    methods = recipe["methods"]
    if not isinstance(methods, list) or not methods:
        raise ValueError(f"{p}: field 'methods' must be a non-empty list")
    for i, m in enumerate(methods):
        if not isinstance(m, dict) or m.get("kind") not in METHOD_KINDS or "name" not in m:
            raise ValueError(f"{p}: methods[{i}] needs a name and a kind in {METHOD_KINDS}, got {m!r}")
        if m.get("flow_source", "network") not in FLOW_SOURCES:
            raise ValueError(
                f"{p}: methods[{i}].flow_source must be one of {FLOW_SOURCES}, got {m['flow_source']!r}"
            )
        if m.get("pose_head", "auto") not in POSE_HEAD_CHOICES:
            raise ValueError(
                f"{p}: methods[{i}].pose_head must be one of {POSE_HEAD_CHOICES}, got {m['pose_head']!r}"
            )
        if m["kind"] != "odometry" and ("flow_source" in m or "pose_head" in m):
            raise ValueError(f"{p}: methods[{i}]: flow_source / pose_head apply to kind 'odometry' only")
        if "backbone" in m:
            raise ValueError(f"{p}: methods[{i}].backbone is now 'flow_net' (the flow network's class_path)")
    check_against_protocol(recipe, str(p))
    return recipe


#: Old names of the dataset arguments a protocol sets, and their names now.
RENAMED_DATASET_ARGS = {"dt": "dt_frames", "delta_t_us": "window_us"}
#: Arguments some dataset classes do not have; a protocol value equal to the entry is then implied.
_IMPLIED = {"dt_frames": 1}


def _dataset_class(class_path: str) -> type:
    import importlib

    module, _, name = class_path.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError) as e:
        raise ValueError(f"dataset.class_path {class_path!r} does not name a class ({e})") from e


def protocol_dataset_args(recipe: dict[str, Any], sequence: str | None) -> dict[str, Any]:
    """The dataset arguments the recipe's protocol sets for ``sequence``, kept to those the class takes.

    Raises:
        ValueError: the class cannot take a window the protocol needs (e.g. ``dt_frames=2`` for a
            dataset whose windows are always one frame).
    """
    import inspect

    protocol = get_protocol(recipe["protocol"])
    cls = _dataset_class(recipe["dataset"]["class_path"])
    params = inspect.signature(cls.__init__).parameters
    out = {}
    for key, value in protocol.dataset_args(sequence).items():
        if key in params:
            out[key] = value
        elif _IMPLIED.get(key) != value:
            raise ValueError(
                f"protocol {protocol.name} sets {key}={value!r}, which {cls.__name__} does not take"
            )
    return out


def check_against_protocol(recipe: dict[str, Any], where: str) -> None:
    """Refuse dataset arguments the protocol sets (old names named with their new ones).

    Raises:
        ValueError: ``dataset.init_args`` holds an old name, or a value the protocol sets otherwise.
    """
    init = dict(recipe["dataset"].get("init_args") or {})
    for old, new in RENAMED_DATASET_ARGS.items():
        if old in init:
            raise ValueError(
                f"{where}: dataset.init_args.{old} is now {new!r}, and protocol {recipe['protocol']} "
                f"sets it: drop {old} from the recipe"
            )
    for seq in recipe.get("sequences") or [None]:
        try:
            args = protocol_dataset_args(recipe, seq)
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from e
        for key, value in args.items():
            given = init.get(key, value)
            if given != value and not (isinstance(value, tuple) and list(value) == given):
                raise ValueError(
                    f"{where}: dataset.init_args.{key}={given!r} disagrees with protocol "
                    f"{recipe['protocol']}, which sets {key}={value!r}: drop it from the recipe "
                    "(or choose another protocol)"
                )


def build_datasets(recipe: dict[str, Any]) -> list[Dataset]:
    """The recipe's datasets: one per entry of ``sequences`` (or one), with the protocol's arguments set.

    The protocol's window (``dt_frames`` / ``window_us``) and frame range go into every dataset's init
    arguments (:func:`protocol_dataset_args`), so a recipe only names the data and the protocol.
    """
    from lightning.pytorch.cli import instantiate_class

    ds = recipe["dataset"]
    init = dict(ds.get("init_args") or {})
    seqs = recipe.get("sequences")
    if not seqs:
        args = {**init, **protocol_dataset_args(recipe, None)}
        return [instantiate_class((), {"class_path": ds["class_path"], "init_args": args})]
    arg = recipe.get("sequence_arg", "sequences")
    out = []
    for s in seqs:
        value = [s] if arg == "sequences" else s
        args = {**init, **protocol_dataset_args(recipe, s), arg: value}
        out.append(instantiate_class((), {"class_path": ds["class_path"], "init_args": args}))
    return out
