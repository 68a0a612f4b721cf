"""Loading official E-RAFT and EV-FlowNet checkpoints with a strict, readable key report.

Every file is read with ``map_location`` (CPU by default) and ``weights_only=True`` (tensors and plain
containers only). A ``module.`` prefix left by ``DataParallel`` is stripped. Any missing key, unexpected
key or shape mismatch raises :class:`~evo_toolkit.utils.errors.CheckpointError` listing them; nothing is
loaded with ``strict=False``.

Formats (``spec/models.md``):

* E-RAFT (``dsec.tar``, ``mvsec_20.tar``, ``mvsec_45.tar``): a dict with key ``"model"`` holding the plain
  state_dict. The number of voxel bins is read from ``fnet.conv1.weight`` (15 or 5).
* EV-FlowNet (``event_flow``): MLflow stores the *whole pickled module* (``.../model/data/model.pth``),
  which ``weights_only=True`` refuses and which needs the reference's classes to unpickle normally. We
  read such files with a restricted unpickler that imports nothing: tensor-rebuild functions are the only
  callables it resolves, every other class becomes an inert placeholder, and the parameters are collected
  from the placeholders' ``_parameters`` / ``_buffers``. A plain state_dict file (optionally under
  ``"state_dict"`` or ``"model"``) is accepted too.
"""

from __future__ import annotations

import builtins
import collections
import copyreg
import os
import pickle
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from evo_toolkit.flow.eraft import ERAFT
from evo_toolkit.flow.evflownet import EVFlowNet
from evo_toolkit.utils.errors import CheckpointError

__all__ = [
    "extract_state_dict",
    "load_eraft_state_dict",
    "load_official_eraft",
    "load_official_evflownet",
    "load_state_dict_strict",
    "read_module_pickle_state_dict",
    "strip_prefix",
]

_MAX_LISTED = 20


def strip_prefix(state_dict: Mapping[str, torch.Tensor], prefix: str = "module.") -> dict[str, torch.Tensor]:
    """Return a copy of ``state_dict`` with ``prefix`` removed from every key that has it."""
    n = len(prefix)
    return {(k[n:] if k.startswith(prefix) else k): v for k, v in state_dict.items()}


def _fmt(keys: list[str]) -> str:
    shown = ", ".join(keys[:_MAX_LISTED])
    more = f" ... (+{len(keys) - _MAX_LISTED} more)" if len(keys) > _MAX_LISTED else ""
    return f"[{shown}{more}]"


def load_state_dict_strict(
    model: nn.Module, state_dict: Mapping[str, Any], source: str = "state_dict"
) -> nn.Module:
    """Load ``state_dict`` into ``model`` strictly, after a key and shape report.

    Args:
        model: target module (modified in place and returned).
        state_dict: mapping of key -> tensor.
        source: name used in error messages (e.g. the file path).

    Returns:
        ``model``.

    Raises:
        CheckpointError: listing missing keys, unexpected keys and shape mismatches.
    """
    expected = model.state_dict()
    bad_values = [k for k, v in state_dict.items() if not isinstance(v, torch.Tensor)]
    missing = sorted(set(expected) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(expected))
    shapes = sorted(
        f"{k}: checkpoint {tuple(v.shape)} vs model {tuple(expected[k].shape)}"
        for k, v in state_dict.items()
        if k in expected and isinstance(v, torch.Tensor) and v.shape != expected[k].shape
    )
    if missing or unexpected or shapes or bad_values:
        parts = [f"{source} does not match {type(model).__name__}:"]
        if missing:
            parts.append(f"{len(missing)} missing keys {_fmt(missing)}")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected keys {_fmt(unexpected)}")
        if shapes:
            parts.append(f"{len(shapes)} shape mismatches {_fmt(shapes)}")
        if bad_values:
            parts.append(f"{len(bad_values)} non-tensor values {_fmt(sorted(bad_values))}")
        raise CheckpointError("; ".join(parts))
    model.load_state_dict(dict(state_dict), strict=True)
    return model


def load_eraft_state_dict(model: ERAFT, state_dict: Mapping[str, Any], source: str = "state_dict") -> ERAFT:
    """Strictly load an official-format E-RAFT state_dict (``module.`` prefix stripped) into ``model``.

    Args:
        model: an :class:`ERAFT` whose configuration matches the checkpoint.
        state_dict: key -> tensor mapping.
        source: name used in error messages.

    Returns:
        ``model``.

    Raises:
        CheckpointError: on any key or shape mismatch.
    """
    load_state_dict_strict(model, strip_prefix(state_dict), source)
    return model


def _read_file(path: str | os.PathLike[str], map_location: str | torch.device) -> Any:
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"checkpoint file not found: {path}")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        raise CheckpointError(
            f"{path}: not loadable with weights_only=True (it pickles objects other than tensors "
            f"and containers): {str(err).splitlines()[0]}"
        ) from err
    except (RuntimeError, EOFError, OSError) as err:
        raise CheckpointError(f"{path}: not a readable torch checkpoint: {err}") from err


def extract_state_dict(obj: Any, keys: tuple[str, ...] = ("model", "state_dict"), source: str = "") -> dict:
    """Return the state_dict inside a loaded checkpoint.

    That is ``obj[k]`` for the first ``k`` of ``keys`` present, or ``obj`` itself if it maps strings to
    tensors.

    Raises:
        CheckpointError: if no state_dict is found.
    """
    if isinstance(obj, Mapping):
        for k in keys:
            if k in obj and isinstance(obj[k], Mapping):
                return dict(obj[k])
        if obj and all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in obj.items()):
            return dict(obj)
        found = sorted(str(k) for k in obj)[:_MAX_LISTED]
        raise CheckpointError(
            f"{source}: no state_dict under {list(keys)} and not a state_dict itself; keys {found}"
        )
    raise CheckpointError(f"{source}: expected a dict checkpoint, got {type(obj).__name__}")


def load_official_eraft(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu", **kwargs: Any
) -> ERAFT:
    """Build an official E-RAFT and load an authors' checkpoint (``{"model": state_dict}``) strictly.

    Args:
        path: checkpoint file (e.g. ``dsec.tar``).
        map_location: where tensors are loaded (CPU by default).
        **kwargs: further :class:`ERAFT` arguments (e.g. ``iters``, ``mixed_precision``); width
            arguments must match the file. ``in_channels`` defaults to the file's.

    Returns:
        The model in eval mode (BatchNorm uses the running statistics, as the authors' tests do).

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the file is not an E-RAFT checkpoint or its keys/shapes do not match.
    """
    source = os.fspath(path)
    sd = strip_prefix(extract_state_dict(_read_file(path, map_location), ("model",), source))
    conv1 = sd.get("fnet.conv1.weight")
    if not isinstance(conv1, torch.Tensor) or conv1.ndim != 4:
        raise CheckpointError(f"{source}: no 4-D 'fnet.conv1.weight'; not an E-RAFT checkpoint")
    kwargs.setdefault("in_channels", int(conv1.shape[1]))
    model = ERAFT(**kwargs)
    load_eraft_state_dict(model, sd, source)
    return model.eval()


class _Placeholder:
    """Inert stand-in for any class the restricted unpickler does not resolve."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._args = args

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) == 2:  # (dict, slots)
            state = {**(state[0] or {}), **(state[1] or {})}
        if isinstance(state, dict):
            self.__dict__.update(state)


def _placeholder_class(module: str, name: str) -> type:
    return type(name, (_Placeholder,), {"__module__": f"_placeholder.{module}"})


def _allowed_global(module: str, name: str) -> Any | None:
    # torch.save uses pickle protocol 2, which writes Python-2 module names.
    module = {"__builtin__": "builtins", "copy_reg": "copyreg"}.get(module, module)
    if module == "collections" and name == "OrderedDict":
        return collections.OrderedDict
    if module == "copyreg" and name == "_reconstructor":
        return copyreg._reconstructor
    if module == "builtins" and name in ("object", "set", "frozenset", "tuple", "list", "dict"):
        return getattr(builtins, name)
    if module == "torch._utils" and name.startswith("_rebuild_"):
        return getattr(torch._utils, name, None)
    if module == "torch._tensor" and name == "_rebuild_from_type_v2":
        return torch._tensor._rebuild_from_type_v2
    if module == "torch" and name in ("Size", "Tensor"):
        return getattr(torch, name)
    if module == "torch.nn.parameter" and name == "Parameter":
        return nn.Parameter
    if module == "torch" and isinstance(getattr(torch, name, None), torch.dtype):
        return getattr(torch, name)
    return None


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        found = _allowed_global(module, name)
        return found if found is not None else _placeholder_class(module, name)


class _RestrictedPickleModule:
    """Minimal pickle-module interface, passed as ``pickle_module`` when reading a whole pickled module."""

    Unpickler = _RestrictedUnpickler
    UnpicklingError = pickle.UnpicklingError

    @staticmethod
    def load(file: Any, **kwargs: Any) -> Any:
        return _RestrictedUnpickler(file, **kwargs).load()


def _collect_module_tensors(obj: Any, prefix: str, out: dict[str, torch.Tensor], seen: set[int]) -> None:
    if id(obj) in seen:
        return
    seen.add(id(obj))
    state = getattr(obj, "__dict__", {})
    non_persistent = state.get("_non_persistent_buffers_set", set()) or set()
    for kind in ("_parameters", "_buffers"):
        for name, value in (state.get(kind) or {}).items():
            if isinstance(value, torch.Tensor) and not (kind == "_buffers" and name in non_persistent):
                out[prefix + name] = value.detach()
    for name, child in (state.get("_modules") or {}).items():
        if child is not None:
            _collect_module_tensors(child, f"{prefix}{name}.", out, seen)


def read_module_pickle_state_dict(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu"
) -> dict[str, torch.Tensor]:
    """Extract the state_dict of a whole pickled ``nn.Module`` without importing its classes.

    Uses a restricted unpickler: only tensor-rebuild helpers and plain containers are resolved; any
    other class becomes an inert placeholder, so no code from the file's classes runs. Keys are the
    module's own ``state_dict()`` names (persistent buffers included).

    Args:
        path: file written by ``torch.save(module)``.
        map_location: where tensors are loaded.

    Returns:
        Key -> tensor mapping.

    Raises:
        CheckpointError: if the file holds no module-like object with parameters.
    """
    source = os.fspath(path)
    if not os.path.isfile(source):
        raise FileNotFoundError(f"checkpoint file not found: {source}")
    try:
        obj = torch.load(
            source, map_location=map_location, weights_only=False, pickle_module=_RestrictedPickleModule
        )
    except (pickle.UnpicklingError, RuntimeError, EOFError, AttributeError, TypeError) as err:
        raise CheckpointError(f"{source}: could not read a pickled module: {err}") from err
    out: dict[str, torch.Tensor] = {}
    _collect_module_tensors(obj, "", out, set())
    if not out:
        raise CheckpointError(f"{source}: no module parameters found in the pickled object")
    return out


def load_official_evflownet(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu", **kwargs: Any
) -> EVFlowNet:
    """Build an EV-FlowNet and strictly load ``event_flow`` weights into it.

    Accepts the MLflow ``model.pth`` (whole pickled module, read without importing its classes, see the
    module docstring) or a state_dict file (plain, or under ``"state_dict"`` / ``"model"``; ``module.``
    stripped). ``in_channels``, ``base_channels`` and ``kernel_size`` default to the file's.

    Args:
        path: checkpoint file.
        map_location: where tensors are loaded.
        **kwargs: further :class:`EVFlowNet` arguments (``flow_scaling``, ``upsample_outputs``).

    Returns:
        The model in eval mode.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: on a format or key/shape mismatch.
    """
    source = os.fspath(path)
    try:
        sd = extract_state_dict(_read_file(path, map_location), ("state_dict", "model"), source)
    except CheckpointError as first:
        try:
            sd = read_module_pickle_state_dict(path, map_location)
        except CheckpointError as second:
            raise CheckpointError(f"{first}; as a pickled module: {second}") from second
    sd = strip_prefix(sd)
    w0 = sd.get("multires_unet.encoders.0.conv2d.weight")
    if not isinstance(w0, torch.Tensor) or w0.ndim != 4:
        raise CheckpointError(f"{source}: no 4-D 'multires_unet.encoders.0.conv2d.weight'; not an EV-FlowNet")
    kwargs.setdefault("in_channels", int(w0.shape[1]))
    kwargs.setdefault("base_channels", int(w0.shape[0]) // 2)
    kwargs.setdefault("kernel_size", int(w0.shape[-1]))
    model = EVFlowNet(**kwargs)
    load_state_dict_strict(model, sd, source)
    return model.eval()
