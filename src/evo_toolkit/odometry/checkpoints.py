"""Every checkpoint file the toolkit reads or writes, in one place.

One reader (:func:`read_checkpoint`: ``torch.load`` on the CPU with ``weights_only=True``, one error
wording), one recogniser (:func:`checkpoint_kind`), one strict loader with one key report
(:func:`load_state_dict_strict`: missing keys, unexpected keys and shape mismatches listed, nothing
ever loaded with ``strict=False``) and one writer (:func:`save_checkpoint`, atomic). The formats:

* ``"tartanevo"``: our self-describing TartanEVO file (:func:`save_tartanevo`; the shipped
  ``assets/tartanevo_small.pt`` is one): ``{"format": "evo_toolkit-tartanevo", "flow_net": sd,
  "pose_head": sd, "flow_iters": int, "metadata": {...}}`` (+ ``"stage1_pose_head"``).
* ``"frame-tartanvo"``: the frame baseline (:func:`save_frame_tartanvo`), the same plus
  ``"flow_config"`` (the :class:`~evo_toolkit.flow.FrameRAFT` arguments).
* ``"lightning"``: a Lightning checkpoint (``{"state_dict": ...}``) of a FlowModule (``flow_net.*``;
  files written before the rename hold ``backbone.*``, which is still read) or a PoseModule
  (``pose_head.*``, stage 2 also ``flow_net.*``).
* ``"official"``: the authors' files, a state_dict at the top or under ``"model"`` / ``"state_dict"``
  (E-RAFT ``dsec.tar``: ``{"model": sd}``; TartanVO ``tartanvo_1914.pkl``; RAFT ``raft-*.pth``;
  EV-FlowNet's MLflow ``model.pth`` is a whole pickled module, read by
  :func:`read_module_pickle_state_dict` without importing its classes). A DataParallel ``module.``
  prefix is stripped.

The flow network is called ``flow_net`` everywhere (TartanEVO, FlowModule, PoseModule); E-RAFT and
pose-net presets are recognised from the weight shapes, so no config file travels with the weights.
"""

from __future__ import annotations

import builtins
import collections
import copyreg
import os
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import torch
from torch import nn

from evo_toolkit.pose.weights import POSE_NET_PREFIX
from evo_toolkit.utils.errors import CheckpointError

if TYPE_CHECKING:
    from evo_toolkit.flow import ERAFT, EVFlowNet, FrameRAFT
    from evo_toolkit.odometry.model import FrameTartanVO, TartanEVO
    from evo_toolkit.pose import FlowPoseHead, TartanVOPoseNet

__all__ = [
    "CHECKPOINT_FORMAT",
    "FRAME_CHECKPOINT_FORMAT",
    "LEGACY_FLOW_PREFIX",
    "POSE_HEAD_CHOICES",
    "POSE_NET_PREFIX",
    "checkpoint_kind",
    "checkpoint_pose_heads",
    "default_checkpoint",
    "eraft_from_state_dict",
    "extract_pose_state_dict",
    "extract_state_dict",
    "flow_state_dict",
    "load_flow_network",
    "load_flow_weights",
    "load_frame_tartanvo",
    "load_official_eraft",
    "load_official_evflownet",
    "load_official_raft",
    "load_official_tartanvo",
    "load_pose_head",
    "load_state_dict_strict",
    "load_submodule_weights",
    "load_tartanevo",
    "load_tartanevo_for",
    "load_tartanevo_weights",
    "pose_head_from_state_dict",
    "read_checkpoint",
    "read_module_pickle_state_dict",
    "save_checkpoint",
    "save_frame_tartanvo",
    "save_tartanevo",
    "strip_prefix",
    "submodule_state_dict",
    "upgrade_flow_module_state",
]

CHECKPOINT_FORMAT = "evo_toolkit-tartanevo"
FRAME_CHECKPOINT_FORMAT = "evo_toolkit-frame-tartanvo"
DEFAULT_CHECKPOINT_NAME = "tartanevo_small.pt"
#: The FlowModule's flow network was called ``backbone`` before it became ``flow_net``; old files hold it.
LEGACY_FLOW_PREFIX = "backbone."
#: Which pose head :func:`load_tartanevo` puts into the model.
PoseHeadChoice = Literal["stage2", "stage1"]
#: The ``pose_head`` values of :func:`load_tartanevo_for` (``"auto"``: chosen for the flow source;
#: ``"geometric"``: :class:`~evo_toolkit.pose.geometric.GeometricPoseHead`, no learned pose weights).
POSE_HEAD_CHOICES = ("auto", "stage2", "stage1", "geometric")
CheckpointKind = Literal["tartanevo", "frame-tartanvo", "lightning", "official"]

_MAX_LISTED = 12
_DP_PREFIX = "module."
#: Where the Lightning modules keep their networks (FlowModule, PoseModule, OdometryModule).
_FLOW_PREFIXES = ("flow_net.", LEGACY_FLOW_PREFIX, "model.flow_net.")
_MODULE_PREFIXES = (*_FLOW_PREFIXES, "pose_head.", "model.pose_head.")


# ------------------------------------------------------------------------------- read / write
def read_checkpoint(path: str | os.PathLike[str], map_location: str | torch.device = "cpu") -> Any:
    """Read a torch file with ``weights_only=True`` (tensors and plain containers only).

    Args:
        path: the file.
        map_location: where tensors are put (CPU by default).

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if it cannot be read (corrupt, truncated, another format, or pickled objects
            other than tensors and containers).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"checkpoint not found: {p}")
    try:
        return torch.load(p, map_location=map_location, weights_only=True)
    except Exception as e:  # unpickling errors have many types; one wording for all
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        hint = (
            " (it pickles objects other than tensors and containers)"
            if isinstance(e, pickle.UnpicklingError)
            else ""
        )
        raise CheckpointError(
            f"{p}: cannot be read as a torch checkpoint{hint} ({type(e).__name__}: {first})"
        ) from e


def save_checkpoint(obj: Any, path: str | os.PathLike[str]) -> Path:
    """``torch.save(obj)`` atomically (:func:`evo_toolkit.utils.io.torch_save_atomic`), parents created."""
    from evo_toolkit.utils.io import torch_save_atomic

    return torch_save_atomic(obj, path)


def checkpoint_kind(blob: Any) -> CheckpointKind:
    """Recognise a read checkpoint (see the module docstring for the kinds).

    Raises:
        CheckpointError: if ``blob`` is none of them (not a mapping, or a mapping without weights).
    """
    if isinstance(blob, Mapping):
        fmt = blob.get("format")
        if fmt == CHECKPOINT_FORMAT:
            return "tartanevo"
        if fmt == FRAME_CHECKPOINT_FORMAT:
            return "frame-tartanvo"
        sd = blob.get("state_dict")
        if isinstance(sd, Mapping) and (
            "pytorch-lightning_version" in blob or any(str(k).startswith(_MODULE_PREFIXES) for k in sd)
        ):
            return "lightning"
        if isinstance(blob.get("state_dict"), Mapping) or isinstance(blob.get("model"), Mapping):
            return "official"
        if blob and all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in blob.items()):
            return "official"
        found = sorted(str(k) for k in blob)[:_MAX_LISTED]
        raise CheckpointError(f"no weights: not a TartanEVO, Lightning or state_dict file (keys {found})")
    raise CheckpointError(f"expected a dict checkpoint, got {type(blob).__name__}")


def strip_prefix(state_dict: Mapping[str, torch.Tensor], prefix: str = _DP_PREFIX) -> dict[str, torch.Tensor]:
    """Return a copy of ``state_dict`` with ``prefix`` removed from every key that has it."""
    n = len(prefix)
    return {(k[n:] if k.startswith(prefix) else k): v for k, v in state_dict.items()}


def extract_state_dict(obj: Any, keys: tuple[str, ...] = ("model", "state_dict"), source: str = "") -> dict:
    """The state_dict in a read checkpoint: ``obj[k]`` for the first ``k`` of ``keys`` present, or ``obj``.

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


def submodule_state_dict(state_dict: Mapping[str, Any], prefix: str, source: str) -> dict[str, Any]:
    """The entries of ``state_dict`` under ``prefix`` (e.g. ``"pose_head."``), with the prefix removed.

    Raises:
        CheckpointError: if there are none (the message names the prefixes the file has).
    """
    sub = {k[len(prefix) :]: v for k, v in state_dict.items() if k.startswith(prefix)}
    if not sub:
        prefixes = sorted({k.split(".", 1)[0] + "." for k in state_dict})[:_MAX_LISTED]
        raise CheckpointError(f"{source}: no {prefix}* weights (the file holds {prefixes})")
    return sub


# -------------------------------------------------------------------------- the strict loader
def _listing(items: list[str]) -> str:
    head = ", ".join(items[:_MAX_LISTED])
    return head + (f" ... (+{len(items) - _MAX_LISTED} more)" if len(items) > _MAX_LISTED else "")


def load_state_dict_strict(
    model: nn.Module, state_dict: Mapping[str, Any], source: str = "state_dict"
) -> nn.Module:
    """Load ``state_dict`` into ``model`` with ``strict=True``, after a key and shape report.

    Args:
        model: target module (modified in place and returned).
        state_dict: key -> tensor mapping.
        source: what the weights are, for the message (e.g. the file path and the part of it).

    Returns:
        ``model``.

    Raises:
        CheckpointError: ``"<source> does not match <Model> (<n> entries): <k> missing keys: ...;
            <k> unexpected keys: ...; <k> shape mismatches: key: checkpoint (..) vs model (..)"``.
    """
    expected = model.state_dict()
    bad_values = sorted(k for k, v in state_dict.items() if not isinstance(v, torch.Tensor))
    missing = sorted(set(expected) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(expected))
    shapes = sorted(
        f"{k}: checkpoint {tuple(v.shape)} vs model {tuple(expected[k].shape)}"
        for k, v in state_dict.items()
        if k in expected and isinstance(v, torch.Tensor) and v.shape != expected[k].shape
    )
    if missing or unexpected or shapes or bad_values:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing keys: {_listing(missing)}")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected keys: {_listing(unexpected)}")
        if shapes:
            parts.append(f"{len(shapes)} shape mismatches: {_listing(shapes)}")
        if bad_values:
            parts.append(f"{len(bad_values)} entries are not tensors: {_listing(bad_values)}")
        raise CheckpointError(
            f"{source} does not match {type(model).__name__} ({len(expected)} entries): " + "; ".join(parts)
        )
    model.load_state_dict(dict(state_dict), strict=True)
    return model


def _matching_or_closest(candidates: list[nn.Module], sd: Mapping[str, Any]) -> nn.Module:
    """The candidate whose state_dict ``sd`` matches, else the one with the fewest differing entries."""

    def distance(net: nn.Module) -> int:
        own = net.state_dict()
        shapes = sum(
            1 for k in own if k in sd and (not isinstance(sd[k], torch.Tensor) or own[k].shape != sd[k].shape)
        )
        return len(set(own) ^ set(sd)) + shapes

    return min(candidates, key=distance)


def _matches(model: nn.Module, sd: Mapping[str, torch.Tensor]) -> bool:
    own = model.state_dict()
    return set(own) == set(sd) and all(
        isinstance(sd[k], torch.Tensor) and own[k].shape == sd[k].shape for k in own
    )


def eraft_from_state_dict(sd: Mapping[str, torch.Tensor], source: str = "flow weights") -> ERAFT:
    """The :class:`~evo_toolkit.flow.ERAFT` preset whose shapes match ``sd``, loaded strictly.

    Raises:
        CheckpointError: no ``fnet.conv1.weight``, or no preset matches (the key report against the
            closest preset, the one with the fewest differing keys).
    """
    from evo_toolkit.flow import ERAFT, ERAFT_PRESETS

    first = sd.get("fnet.conv1.weight")
    if not isinstance(first, torch.Tensor) or first.ndim != 4:
        raise CheckpointError(f"{source}: no 4-D 'fnet.conv1.weight'; not an E-RAFT flow network")
    candidates = [ERAFT(in_channels=int(first.shape[1]), preset=p) for p in ERAFT_PRESETS]
    net = _matching_or_closest(candidates, sd)
    where = source if _matches(net, sd) else f"{source} (closest E-RAFT preset {net.preset!r})"
    return load_state_dict_strict(net, sd, where)  # type: ignore[return-value]


def pose_head_from_state_dict(
    sd: Mapping[str, torch.Tensor], source: str = "pose-head weights"
) -> FlowPoseHead:
    """The :class:`~evo_toolkit.pose.FlowPoseHead` whose pose-net preset matches ``sd``, loaded strictly.

    Raises:
        CheckpointError: no preset matches (the key report against the closest one).
    """
    from evo_toolkit.pose import FlowPoseHead
    from evo_toolkit.pose.tartanvo import POSE_NET_PRESETS, TartanVOPoseNet

    candidates = [FlowPoseHead(TartanVOPoseNet(p)) for p in POSE_NET_PRESETS]
    return load_state_dict_strict(_matching_or_closest(candidates, sd), sd, source)  # type: ignore[return-value]


# ------------------------------------------------------------------------- Lightning / any flow
def load_submodule_weights(module: nn.Module, path: str | os.PathLike[str], prefix: str) -> nn.Module:
    """Load the ``prefix``-ed weights of a Lightning checkpoint (or a plain state_dict file) into ``module``.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: unreadable file, no ``prefix`` keys, or keys/shapes that do not match.
    """
    blob = read_checkpoint(path)
    sd = extract_state_dict(blob, ("state_dict",), str(path))
    return load_state_dict_strict(module, submodule_state_dict(sd, prefix, str(path)), f"{path} [{prefix}*]")


def flow_state_dict(blob: Any, source: str) -> dict[str, torch.Tensor]:
    """The flow network's weights in any checkpoint kind (TartanEVO or frame file, Lightning, official).

    Lightning checkpoints give their ``flow_net.*`` entries (a FlowModule written before the rename:
    ``backbone.*``); official files their state_dict with ``module.`` stripped.

    Raises:
        CheckpointError: if the file holds no flow network (e.g. a stage-1 PoseModule checkpoint).
    """
    kind = checkpoint_kind(blob)
    if kind in ("tartanevo", "frame-tartanvo"):
        sd = blob.get("flow_net")
        if not isinstance(sd, Mapping):
            raise CheckpointError(f"{source}: field 'flow_net' missing or not a mapping")
        return {
            k: v.float() if isinstance(v, torch.Tensor) and v.is_floating_point() else v
            for k, v in sd.items()
        }
    if kind == "lightning":
        sd = blob["state_dict"]
        prefix = next((p for p in _FLOW_PREFIXES if any(k.startswith(p) for k in sd)), "flow_net.")
        try:
            return submodule_state_dict(sd, prefix, source)
        except CheckpointError as e:
            raise CheckpointError(
                f"{e}; a flow network comes from a FlowModule or stage-2 PoseModule checkpoint"
            ) from e
    return strip_prefix(extract_state_dict(blob, ("model", "state_dict"), source))


def upgrade_flow_module_state(checkpoint: dict[str, Any]) -> dict[str, Any]:
    """Rename, in place, a FlowModule checkpoint's ``backbone.*`` weights (the old name) to ``flow_net.*``.

    Called by ``FlowModule.on_load_checkpoint``, so ``--ckpt_path`` and ``load_from_checkpoint`` take
    files written before the rename. Returns ``checkpoint``.
    """
    sd = checkpoint.get("state_dict", {})
    if any(k.startswith(LEGACY_FLOW_PREFIX) for k in sd):
        n = len(LEGACY_FLOW_PREFIX)
        checkpoint["state_dict"] = {
            ("flow_net." + k[n:] if k.startswith(LEGACY_FLOW_PREFIX) else k): v for k, v in sd.items()
        }
    return checkpoint


def load_flow_weights(flow_net: nn.Module, path: str | os.PathLike[str]) -> nn.Module:
    """Load flow weights strictly into ``flow_net`` from any file :func:`flow_state_dict` reads.

    Raises:
        FileNotFoundError: missing file.
        CheckpointError: unreadable, no flow network in it, or weights that do not match ``flow_net``.
    """
    sd = flow_state_dict(read_checkpoint(path), str(path))
    return load_state_dict_strict(flow_net, sd, f"{path} [flow_net]")


def load_flow_network(
    path: str | os.PathLike[str] | None = None, flow_net: Mapping[str, Any] | nn.Module | None = None
) -> nn.Module:
    """A flow network with weights from a checkpoint, in eval mode.

    Args:
        path: any file :func:`flow_state_dict` reads; ``None``: the shipped TartanEVO checkpoint.
        flow_net: the network to load into (a module, or ``class_path``/``init_args`` of one); ``None``:
            the E-RAFT preset recognised from the weight shapes.

    Raises:
        FileNotFoundError, CheckpointError: as :func:`load_flow_weights`.
    """
    p = Path(path) if path is not None else default_checkpoint()
    if flow_net is not None:
        if isinstance(flow_net, Mapping):
            from lightning.pytorch.cli import instantiate_class

            flow_net = instantiate_class((), dict(flow_net))
        return load_flow_weights(flow_net, p).eval()
    return eraft_from_state_dict(flow_state_dict(read_checkpoint(p), str(p)), f"{p} [flow_net]").eval()


# ------------------------------------------------------------------------------ official files
def load_official_eraft(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu", **kwargs: Any
) -> ERAFT:
    """Build an official E-RAFT and load an authors' checkpoint (``{"model": state_dict}``) strictly.

    Args:
        path: checkpoint file (e.g. ``dsec.tar``).
        map_location: where tensors are loaded (CPU by default).
        **kwargs: further :class:`~evo_toolkit.flow.ERAFT` arguments (e.g. ``iters``,
            ``mixed_precision``); width arguments must match the file. ``in_channels`` defaults to the
            file's (15 or 5 bins, read from ``fnet.conv1.weight``).

    Returns:
        The model in eval mode (BatchNorm uses the running statistics, as the authors' tests do).

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the file is not an E-RAFT checkpoint or its keys/shapes do not match.
    """
    from evo_toolkit.flow.eraft import ERAFT

    source = os.fspath(path)
    sd = strip_prefix(extract_state_dict(read_checkpoint(path, map_location), ("model",), source))
    conv1 = sd.get("fnet.conv1.weight")
    if not isinstance(conv1, torch.Tensor) or conv1.ndim != 4:
        raise CheckpointError(f"{source}: no 4-D 'fnet.conv1.weight'; not an E-RAFT checkpoint")
    kwargs.setdefault("in_channels", int(conv1.shape[1]))
    model = ERAFT(**kwargs)
    load_state_dict_strict(model, sd, source)
    return model.eval()


def load_official_raft(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu", **kwargs: Any
) -> FrameRAFT:
    """RAFT as a 3-channel :class:`~evo_toolkit.flow.FrameRAFT` with an authors' file, loaded strictly.

    The files (``raft-things.pth``, ``raft-sintel.pth``, ``raft-kitti.pth``, ``raft-chairs.pth``) are
    plain state_dicts saved from ``nn.DataParallel`` (``module.`` prefix, stripped here).

    Args:
        path: checkpoint file.
        map_location: where tensors are loaded (CPU by default).
        **kwargs: further :class:`~evo_toolkit.flow.FrameRAFT` arguments (``iters``,
            ``mixed_precision``, ...); widths must match the file, and ``in_channels`` must stay 3.

    Returns:
        The model in eval mode.

    Raises:
        FileNotFoundError: missing file.
        CheckpointError: unreadable file, or keys/shapes that do not match (listed), e.g. RAFT-small.
    """
    from evo_toolkit.flow.frames import FrameRAFT

    source = os.fspath(path)
    sd = strip_prefix(
        extract_state_dict(read_checkpoint(path, map_location), ("state_dict", "model"), source)
    )
    conv1 = sd.get("fnet.conv1.weight")
    if not isinstance(conv1, torch.Tensor) or conv1.ndim != 4 or conv1.shape[1] != 3:
        raise CheckpointError(f"{source}: no 3-channel 'fnet.conv1.weight'; not a RAFT checkpoint")
    kwargs.setdefault("in_channels", 3)
    model = FrameRAFT(**kwargs)
    load_state_dict_strict(model, sd, source)
    return model.eval()


def extract_pose_state_dict(
    state_dict: Mapping[str, object], source: str = "checkpoint"
) -> dict[str, torch.Tensor]:
    """Pick the pose-network entries out of an official TartanVO state_dict.

    Strips a ``module.`` prefix from every key if all keys carry it, then keeps the keys under
    ``flowPoseNet.`` with the prefix removed; if there are none, the dict is taken as a standalone
    ``VOFlowRes`` state_dict.

    Raises:
        CheckpointError: if the mapping is empty or holds non-tensor values under the pose keys.
    """
    if not isinstance(state_dict, Mapping) or len(state_dict) == 0:
        raise CheckpointError(f"{source}: expected a non-empty state_dict (mapping of tensors)")
    items = {str(k): v for k, v in state_dict.items()}
    if all(k.startswith(_DP_PREFIX) for k in items):
        items = {k[len(_DP_PREFIX) :]: v for k, v in items.items()}
    pose = {k[len(POSE_NET_PREFIX) :]: v for k, v in items.items() if k.startswith(POSE_NET_PREFIX)}
    if not pose:
        pose = items
    bad = sorted(k for k, v in pose.items() if not isinstance(v, torch.Tensor))
    if bad:
        raise CheckpointError(f"{source}: entries are not tensors: {_listing(bad)}")
    return pose  # type: ignore[return-value]


def load_official_tartanvo(
    path: str | os.PathLike[str] | Mapping[str, object], map_location: str | torch.device = "cpu"
) -> TartanVOPoseNet:
    """A :class:`~evo_toolkit.pose.TartanVOPoseNet` with the official TartanVO pose weights, loaded strictly.

    The released model (``tartanvo_1914.pkl``) is a state_dict of the whole ``VONet``: ``flowNet.*``
    (PWC-Net) and ``flowPoseNet.*`` (the pose network), possibly ``module.``-prefixed. Only the
    ``flowPoseNet.`` entries are kept and loaded with ``strict=True`` (the official loader's silent
    partial ``update`` would hide a mismatch).

    Args:
        path: a TartanVO checkpoint file, a standalone pose-network state_dict file (optionally under
            ``"state_dict"`` / ``"model"``), or an already read state_dict mapping.
        map_location: where the tensors are read to (the model is built on the CPU).

    Returns:
        The pose network in eval mode, on the CPU.

    Raises:
        FileNotFoundError: if the file does not exist.
        CheckpointError: if the file cannot be read as a weights-only state_dict or does not match.
    """
    from evo_toolkit.pose.tartanvo import TartanVOPoseNet

    if isinstance(path, Mapping):
        obj: object = path
        source = "state_dict"
    else:
        source = os.fspath(path)
        obj = read_checkpoint(path, map_location)
    if isinstance(obj, Mapping):
        for key in ("state_dict", "model"):
            inner = obj.get(key)
            if isinstance(inner, Mapping):
                obj = inner
                break
    if not isinstance(obj, Mapping):
        raise CheckpointError(f"{source}: expected a state_dict mapping, got {type(obj).__name__}")
    pose = extract_pose_state_dict(obj, source)
    model = TartanVOPoseNet()
    load_state_dict_strict(model, pose, f"{source} (official VOFlowRes)")
    return model.eval()


# EV-FlowNet's MLflow files pickle the whole module: a restricted unpickler that imports nothing.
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

    Only tensor-rebuild helpers and plain containers are resolved; any other class becomes an inert
    placeholder, so no code from the file's classes runs. Keys are the module's own ``state_dict()``
    names (persistent buffers included). The only ``torch.load`` with ``weights_only=False``, and it
    cannot run the file's code.

    Raises:
        FileNotFoundError: missing file.
        CheckpointError: if the file holds no module-like object with parameters.
    """
    source = os.fspath(path)
    if not os.path.isfile(source):
        raise FileNotFoundError(f"checkpoint not found: {source}")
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

    Accepts the MLflow ``model.pth`` (whole pickled module, see :func:`read_module_pickle_state_dict`)
    or a state_dict file (plain, or under ``"state_dict"`` / ``"model"``; ``module.`` stripped).
    ``in_channels``, ``base_channels`` and ``kernel_size`` default to the file's.

    Args:
        path: checkpoint file.
        map_location: where tensors are loaded.
        **kwargs: further :class:`~evo_toolkit.flow.EVFlowNet` arguments (``flow_scaling``,
            ``upsample_outputs``).

    Returns:
        The model in eval mode.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: on a format or key/shape mismatch.
    """
    from evo_toolkit.flow.evflownet import EVFlowNet

    source = os.fspath(path)
    try:
        sd = extract_state_dict(read_checkpoint(path, map_location), ("state_dict", "model"), source)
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


# ------------------------------------------------------------------------------------ TartanEVO
def default_checkpoint() -> Path:
    """Path of the small TartanEVO checkpoint shipped in the package (``evo_toolkit/assets/``).

    Raises:
        FileNotFoundError: if the package was installed without it.
    """
    path = Path(__file__).resolve().parent.parent / "assets" / DEFAULT_CHECKPOINT_NAME
    if not path.is_file():
        raise FileNotFoundError(
            f"the shipped checkpoint is missing: {path} (reinstall the package, or pass --checkpoint)"
        )
    return path


def _pack(sd: Mapping[str, torch.Tensor], half: bool = False) -> dict[str, torch.Tensor]:
    out = {}
    for k, v in sd.items():
        v = v.detach().cpu()
        out[k] = v.half() if half and v.is_floating_point() else v
    return out


def _unpack(sd: Mapping[str, Any]) -> dict[str, Any]:
    return {
        k: v.float() if isinstance(v, torch.Tensor) and v.is_floating_point() else v for k, v in sd.items()
    }


def save_tartanevo(
    model: TartanEVO,
    path: str | os.PathLike[str],
    metadata: Mapping[str, Any] | None = None,
    half: bool = False,
    stage1_head: FlowPoseHead | None = None,
) -> Path:
    """Save a TartanEVO network as one self-describing file (atomic write).

    The file is ``{"format": "evo_toolkit-tartanevo", "flow_net": state_dict, "pose_head": state_dict,
    "flow_iters": int, "metadata": {...}}`` (plus ``"stage1_pose_head"`` when given);
    :func:`load_tartanevo` rebuilds the E-RAFT and pose-net presets from the weight shapes, so no
    config file is needed.

    Args:
        model: the network.
        path: destination file.
        metadata: JSON-like information stored beside the weights (training recipe, data, metrics).
        half: store floating-point tensors as float16 (half the size; :func:`load_tartanevo` converts
            them back to float32, so a reloaded model differs from the original by float16 rounding).
        stage1_head: the stage-1 pose head (trained on ground-truth flow), stored beside the model's
            stage-2 head for ground-truth-flow evaluation (``load_tartanevo(..., pose_head="stage1")``).
    """
    blob: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "flow_net": _pack(model.flow_net.state_dict(), half),
        "pose_head": _pack(model.pose_head.state_dict(), half),
        "flow_iters": int(model.flow_iters),
        "metadata": dict(metadata or {}),
    }
    if stage1_head is not None:
        blob["stage1_pose_head"] = _pack(stage1_head.state_dict(), half)
    return save_checkpoint(blob, path)


def _pose_heads_in(blob: Any) -> list[PoseHeadChoice]:
    """The pose heads a read checkpoint holds (a Lightning stage-2 checkpoint: only ``"stage2"``)."""
    is_file = isinstance(blob, Mapping) and blob.get("format") == CHECKPOINT_FORMAT
    return ["stage2", "stage1"] if is_file and "stage1_pose_head" in blob else ["stage2"]


def _build_tartanevo(
    blob: Any, path: Path, flow_iters: int | None, pose_head: PoseHeadChoice
) -> tuple[TartanEVO, dict[str, Any]]:
    """:func:`load_tartanevo` on a file already read by :func:`read_checkpoint`."""
    from evo_toolkit.odometry.model import TartanEVO

    heads = _pose_heads_in(blob)
    try:
        kind = checkpoint_kind(blob)
    except CheckpointError as e:
        raise CheckpointError(f"{path}: {e}") from e
    if kind == "tartanevo":
        if pose_head not in heads:
            raise CheckpointError(
                f"{path}: holds no stage-1 pose head (export one with "
                "`evo-toolkit export STAGE2.ckpt --stage1 STAGE1.ckpt`)"
            )
        head_key = "pose_head" if pose_head == "stage2" else "stage1_pose_head"
        flow_sd, pose_sd = _unpack(blob["flow_net"]), _unpack(blob[head_key])
        iters = int(blob.get("flow_iters", 12))
        meta = {**dict(blob.get("metadata", {})), "pose_heads": list(heads)}
    elif kind == "lightning":
        sd = blob["state_dict"]
        flow_sd = {k[len("flow_net.") :]: v for k, v in sd.items() if k.startswith("flow_net.")}
        pose_sd = {k[len("pose_head.") :]: v for k, v in sd.items() if k.startswith("pose_head.")}
        if not flow_sd or not pose_sd:
            raise CheckpointError(
                f"{path}: a Lightning checkpoint without both flow_net.* and pose_head.* weights "
                "(a stage-2 PoseModule checkpoint is needed; a stage-1 one has no flow network)"
            )
        if pose_head != "stage2":
            raise CheckpointError(f"{path}: a stage-2 Lightning checkpoint holds no stage-1 pose head")
        iters = int(blob.get("hyper_parameters", {}).get("flow_iters", 12))
        meta = {"epoch": blob.get("epoch"), "global_step": blob.get("global_step"), "pose_heads": list(heads)}
    else:
        hint = " (a frame-baseline file: use load_frame_tartanvo)" if kind == "frame-tartanvo" else ""
        raise CheckpointError(f"{path}: not an {CHECKPOINT_FORMAT} file nor a Lightning checkpoint{hint}")
    flow_net = eraft_from_state_dict(flow_sd, f"{path} [flow_net]")
    head = pose_head_from_state_dict(
        pose_sd, f"{path} [{'pose_head' if pose_head == 'stage2' else 'stage1_pose_head'}]"
    )
    model = TartanEVO(flow_net, head, flow_iters=flow_iters if flow_iters is not None else iters)
    return model.eval(), meta


def load_tartanevo(
    path: str | os.PathLike[str], flow_iters: int | None = None, pose_head: PoseHeadChoice = "stage2"
) -> tuple[TartanEVO, dict[str, Any]]:
    """Load TartanEVO from a :func:`save_tartanevo` file or a stage-2 PoseModule Lightning checkpoint.

    Both weight sets load with ``strict=True``; the E-RAFT preset is recognised from the shapes.

    Args:
        path: the file.
        flow_iters: E-RAFT iterations (default: the file's).
        pose_head: ``"stage2"`` (the head fine-tuned on the flow network's output: TartanEVO) or
            ``"stage1"`` (the head trained on ground-truth flow, for ``run_odometry(...,
            flow_source="ground_truth")``; only in files exported with one).

    Returns:
        ``(model, metadata)`` — the model on the CPU in eval mode, and the file's metadata (for a
        Lightning checkpoint: its epoch and global step) with ``"pose_heads"``: the heads the file holds.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the file holds neither format, weights do not match, or the requested
            pose head is not in the file.
        ValueError: on an unknown ``pose_head``.
    """
    if pose_head not in ("stage2", "stage1"):
        raise ValueError(f"load_tartanevo: pose_head must be 'stage2' or 'stage1', got {pose_head!r}")
    p = Path(path)
    return _build_tartanevo(read_checkpoint(p), p, flow_iters, pose_head)


def load_tartanevo_weights(
    model: TartanEVO, path: str | os.PathLike[str], pose_head: PoseHeadChoice = "stage2"
) -> TartanEVO:
    """Load a TartanEVO file's or a stage-2 Lightning checkpoint's weights strictly into ``model``.

    Unlike :func:`load_tartanevo`, the network is given (its presets must match the file).

    Raises:
        FileNotFoundError: missing file.
        CheckpointError: no TartanEVO weights in the file (named), or weights that do not match.
    """
    p = Path(path)
    blob = read_checkpoint(p)
    kind = checkpoint_kind(blob)
    if kind == "tartanevo":
        if pose_head not in _pose_heads_in(blob):
            raise CheckpointError(f"{p}: holds no stage-1 pose head")
        head_key = "pose_head" if pose_head == "stage2" else "stage1_pose_head"
        flow_sd, pose_sd = _unpack(blob["flow_net"]), _unpack(blob[head_key])
    elif kind == "lightning":
        if pose_head != "stage2":
            raise CheckpointError(f"{p}: a stage-2 Lightning checkpoint holds no stage-1 pose head")
        sd = blob["state_dict"]
        prefix = "model." if any(k.startswith("model.flow_net.") for k in sd) else ""
        flow_sd = submodule_state_dict(sd, f"{prefix}flow_net.", str(p))
        pose_sd = submodule_state_dict(sd, f"{prefix}pose_head.", str(p))
    else:
        raise CheckpointError(f"{p}: not an {CHECKPOINT_FORMAT} file nor a stage-2 Lightning checkpoint")
    load_state_dict_strict(model.flow_net, flow_sd, f"{p} [flow_net]")
    load_state_dict_strict(model.pose_head, pose_sd, f"{p} [{pose_head} pose_head]")
    return model


def load_tartanevo_for(
    path: str | os.PathLike[str],
    flow_source: Literal["network", "ground_truth"] = "network",
    pose_head: Literal["auto", "stage2", "stage1", "geometric"] = "auto",
    flow_iters: int | None = None,
) -> tuple[TartanEVO, dict[str, Any], str]:
    """:func:`load_tartanevo` with the pose head that suits ``flow_source``.

    ``pose_head="auto"`` takes the stage-1 head (trained on ground-truth flow) for
    ``flow_source="ground_truth"`` when the file has one, and the stage-2 head otherwise;
    ``"geometric"`` keeps the file's flow network and puts
    :class:`~evo_toolkit.pose.geometric.GeometricPoseHead` (two-view geometry on the flow) in place of
    the learned head, which it keeps only for the translation length when no scale is given.

    Returns:
        ``(model, metadata, head)`` with ``head`` the pose head put into the model.

    Raises:
        ValueError: on an unknown ``flow_source`` or ``pose_head``.
        FileNotFoundError, CheckpointError: as :func:`load_tartanevo` (also for ``"stage1"`` on a
            file without one).
    """
    from evo_toolkit.odometry.run import FLOW_SOURCES

    if flow_source not in FLOW_SOURCES:
        raise ValueError(f"flow_source must be one of {FLOW_SOURCES}, got {flow_source!r}")
    if pose_head not in POSE_HEAD_CHOICES:
        raise ValueError(f"pose_head must be one of {POSE_HEAD_CHOICES}, got {pose_head!r}")
    p = Path(path)
    blob = read_checkpoint(p)
    if pose_head == "geometric":
        from evo_toolkit.pose.geometric import GeometricPoseHead

        model, meta = _build_tartanevo(blob, p, flow_iters, "stage2")
        # the learned head stays for the translation length when no ground-truth scale is given
        model.pose_head = GeometricPoseHead(magnitude_head=model.pose_head)
        return model, meta, "geometric"
    head: PoseHeadChoice
    if pose_head == "auto":
        head = "stage1" if flow_source == "ground_truth" and "stage1" in _pose_heads_in(blob) else "stage2"
    else:
        head = pose_head
    model, meta = _build_tartanevo(blob, p, flow_iters, head)
    return model, meta, head


def checkpoint_pose_heads(path: str | os.PathLike[str]) -> list[PoseHeadChoice]:
    """The pose heads a TartanEVO file or stage-2 checkpoint holds (``["stage2"]`` or with ``"stage1"``).

    Raises:
        FileNotFoundError, CheckpointError: as :func:`load_tartanevo` for a missing or unreadable file.
    """
    return _pose_heads_in(read_checkpoint(path))


def load_pose_head(path: str | os.PathLike[str]) -> FlowPoseHead:
    """The pose head of a PoseModule Lightning checkpoint (stage 1 or 2), preset recognised from shapes.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the file is unreadable, has no ``pose_head.*`` weights, or they match no preset.
    """
    blob = read_checkpoint(path)
    sd = blob.get("state_dict") if isinstance(blob, Mapping) else None
    pose_sd = {k[len("pose_head.") :]: v for k, v in (sd or {}).items() if k.startswith("pose_head.")}
    if not pose_sd:
        raise CheckpointError(f"{path}: not a PoseModule Lightning checkpoint (no pose_head.* weights)")
    return pose_head_from_state_dict(pose_sd, f"{path} [pose_head]").eval()


# ----------------------------------------------------------------------------- frame baseline
def _frame_raft_config(net: FrameRAFT) -> dict[str, Any]:
    """The :class:`~evo_toolkit.flow.FrameRAFT` constructor arguments that rebuild ``net`` exactly."""
    sd = net.state_dict()

    def out(key: str) -> int:
        return int(sd[key].shape[0])

    return {
        "in_channels": int(sd["fnet.conv1.weight"].shape[1]),
        "iters": int(net.iters),
        "preset": str(net.preset),
        "feature_dim": int(net.feature_dim),
        "context_dim": int(net.context_dim),
        "hidden_dim": int(net.hidden_dim),
        "corr_levels": int(net.corr_levels),
        "corr_radius": int(net.corr_radius),
        "encoder_dims": [
            out("fnet.conv1.weight"),
            out("fnet.layer2.0.conv1.weight"),
            out("fnet.layer3.0.conv1.weight"),
        ],
        "motion_dims": [
            out("update_block.encoder.convc1.weight"),
            out("update_block.encoder.convc2.weight"),
            out("update_block.encoder.convf1.weight"),
            out("update_block.encoder.convf2.weight"),
            out("update_block.encoder.conv.weight") + 2,
        ],
        "head_dim": out("update_block.flow_head.conv1.weight"),
        "warm_start": bool(net.warm_start),
        "corr_impl": str(net.corr_impl),
        "context_from": str(net.context_from),
    }


def save_frame_tartanvo(
    model: FrameTartanVO, path: str | os.PathLike[str], metadata: Mapping[str, Any] | None = None
) -> Path:
    """Save the frame baseline as one self-describing file (atomic write), like :func:`save_tartanevo`.

    The file is ``{"format": "evo_toolkit-frame-tartanvo", "flow_net": state_dict, "flow_config":
    FrameRAFT arguments, "pose_head": state_dict, "flow_iters": int, "metadata": {...}}``; plain tensors
    and containers only, so :func:`load_frame_tartanvo` reads it with ``weights_only=True``.

    Raises:
        TypeError: if ``model`` is not a :class:`~evo_toolkit.odometry.FrameTartanVO`.
    """
    from evo_toolkit.odometry.model import FrameTartanVO

    if not isinstance(model, FrameTartanVO):
        raise TypeError(f"save_frame_tartanvo: expected a FrameTartanVO, got {type(model).__name__}")
    blob = {
        "format": FRAME_CHECKPOINT_FORMAT,
        "flow_net": _pack(model.flow_net.state_dict()),
        "flow_config": _frame_raft_config(model.flow_net),  # type: ignore[arg-type]
        "pose_head": _pack(model.pose_head.state_dict()),
        "flow_iters": int(model.flow_iters),
        "metadata": dict(metadata or {}),
    }
    return save_checkpoint(blob, path)


def load_frame_tartanvo(
    path: str | os.PathLike[str], flow_iters: int | None = None
) -> tuple[FrameTartanVO, dict[str, Any]]:
    """Load the frame baseline saved by :func:`save_frame_tartanvo` (both weight sets with ``strict=True``).

    Args:
        path: the file.
        flow_iters: override the saved RAFT iteration count.

    Returns:
        ``(model, metadata)``: the model on the CPU in eval mode and the file's metadata.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the file is not a frame-baseline file (e.g. a TartanEVO one) or the weights
            do not match.
    """
    from evo_toolkit.flow.frames import FrameRAFT
    from evo_toolkit.odometry.model import FrameTartanVO

    p = Path(path)
    blob = read_checkpoint(p)
    if not isinstance(blob, Mapping) or blob.get("format") != FRAME_CHECKPOINT_FORMAT:
        found = blob.get("format") if isinstance(blob, Mapping) else type(blob).__name__
        hint = " (a TartanEVO file: use load_tartanevo)" if found == CHECKPOINT_FORMAT else ""
        raise CheckpointError(f"{p}: not an {FRAME_CHECKPOINT_FORMAT} file (found {found!r}){hint}")
    for key in ("flow_net", "flow_config", "pose_head"):
        if not isinstance(blob.get(key), Mapping):
            raise CheckpointError(f"{p}: field {key!r} missing or not a mapping")
    try:
        flow_net = FrameRAFT(**blob["flow_config"])
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{p}: flow_config does not build a FrameRAFT ({e})") from e
    load_state_dict_strict(flow_net, blob["flow_net"], f"{p} [flow_net]")
    head = pose_head_from_state_dict(blob["pose_head"], f"{p} [pose_head]")
    iters = flow_iters if flow_iters is not None else int(blob.get("flow_iters", 12))
    model = FrameTartanVO(flow_net, head, flow_iters=iters)
    return model.eval(), dict(blob.get("metadata", {}))
