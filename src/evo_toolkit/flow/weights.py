"""Official E-RAFT and EV-FlowNet checkpoints: entry points into :mod:`evo_toolkit.odometry.checkpoints`.

Every checkpoint file is read, recognised and strictly loaded there (one reader, one key report);
these names stay importable from :mod:`evo_toolkit.flow` and call it. The import is deferred to the
call because ``odometry`` builds on ``flow``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

if TYPE_CHECKING:
    from evo_toolkit.flow.eraft import ERAFT
    from evo_toolkit.flow.evflownet import EVFlowNet

__all__ = [
    "extract_state_dict",
    "load_eraft_state_dict",
    "load_official_eraft",
    "load_official_evflownet",
    "load_state_dict_strict",
    "read_module_pickle_state_dict",
    "strip_prefix",
]


def strip_prefix(state_dict: Mapping[str, torch.Tensor], prefix: str = "module.") -> dict[str, torch.Tensor]:
    """:func:`evo_toolkit.odometry.checkpoints.strip_prefix`."""
    from evo_toolkit.odometry import checkpoints

    return checkpoints.strip_prefix(state_dict, prefix)


def extract_state_dict(obj: Any, keys: tuple[str, ...] = ("model", "state_dict"), source: str = "") -> dict:
    """:func:`evo_toolkit.odometry.checkpoints.extract_state_dict`."""
    from evo_toolkit.odometry import checkpoints

    return checkpoints.extract_state_dict(obj, keys, source)


def load_state_dict_strict(
    model: nn.Module, state_dict: Mapping[str, Any], source: str = "state_dict"
) -> nn.Module:
    """:func:`evo_toolkit.odometry.checkpoints.load_state_dict_strict` (the one strict loader)."""
    from evo_toolkit.odometry import checkpoints

    return checkpoints.load_state_dict_strict(model, state_dict, source)


def load_eraft_state_dict(model: ERAFT, state_dict: Mapping[str, Any], source: str = "state_dict") -> ERAFT:
    """Strictly load an official-format E-RAFT state_dict (``module.`` prefix stripped) into ``model``."""
    from evo_toolkit.odometry import checkpoints

    checkpoints.load_state_dict_strict(model, checkpoints.strip_prefix(state_dict), source)
    return model


def load_official_eraft(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu", **kwargs: Any
) -> ERAFT:
    """:func:`evo_toolkit.odometry.checkpoints.load_official_eraft` (authors' ``dsec.tar`` etc., strict)."""
    from evo_toolkit.odometry import checkpoints

    return checkpoints.load_official_eraft(path, map_location, **kwargs)


def read_module_pickle_state_dict(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu"
) -> dict[str, torch.Tensor]:
    """:func:`evo_toolkit.odometry.checkpoints.read_module_pickle_state_dict`."""
    from evo_toolkit.odometry import checkpoints

    return checkpoints.read_module_pickle_state_dict(path, map_location)


def load_official_evflownet(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu", **kwargs: Any
) -> EVFlowNet:
    """:func:`evo_toolkit.odometry.checkpoints.load_official_evflownet` (``event_flow`` weights, strict)."""
    from evo_toolkit.odometry import checkpoints

    return checkpoints.load_official_evflownet(path, map_location, **kwargs)
