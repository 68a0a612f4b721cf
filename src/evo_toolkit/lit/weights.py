"""Strict loading of sub-module weights from Lightning checkpoints (stage chaining, evaluation)."""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn

from evo_toolkit.utils.errors import CheckpointError

__all__ = ["load_flow_weights", "load_submodule_weights"]


def load_submodule_weights(module: nn.Module, path: str | os.PathLike, prefix: str) -> nn.Module:
    """Load the ``prefix``-ed weights of a Lightning checkpoint into ``module``, strictly.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the checkpoint has no ``prefix`` keys or they do not match ``module`` exactly.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"checkpoint not found: {p}")
    ckpt = torch.load(p, map_location="cpu", weights_only=True)
    sd = ckpt.get("state_dict", ckpt) if isinstance(ckpt, dict) else None
    if not isinstance(sd, dict):
        raise CheckpointError(f"{p}: neither a Lightning checkpoint nor a state dict")
    sub = {k[len(prefix) :]: v for k, v in sd.items() if k.startswith(prefix)}
    if not sub:
        raise CheckpointError(f"{p}: no keys with prefix {prefix!r} (found e.g. {sorted(sd)[:3]})")
    own = set(module.state_dict())
    missing, unexpected = sorted(own - set(sub)), sorted(set(sub) - own)
    if missing or unexpected:
        raise CheckpointError(
            f"{p}: weights under {prefix!r} do not match {type(module).__name__}: "
            f"missing {missing[:5]}{'...' if len(missing) > 5 else ''}, "
            f"unexpected {unexpected[:5]}{'...' if len(unexpected) > 5 else ''}"
        )
    module.load_state_dict(sub, strict=True)
    return module


def load_flow_weights(flow_net: nn.Module, path: str | os.PathLike) -> nn.Module:
    """Load flow weights strictly into ``flow_net``.

    Accepts a FlowModule checkpoint (``backbone.*``), a PoseModule/TartanEVO checkpoint (``flow_net.*``)
    or an official E-RAFT file (``{"model": state_dict}``).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"flow checkpoint not found: {p}")
    ckpt = torch.load(p, map_location="cpu", weights_only=True)
    if isinstance(ckpt, dict) and "model" in ckpt and "state_dict" not in ckpt:
        sd = {k.removeprefix("module."): v for k, v in ckpt["model"].items()}
        flow_net.load_state_dict(sd, strict=True)
        return flow_net
    sd = ckpt.get("state_dict", ckpt) if isinstance(ckpt, dict) else {}
    prefix = "backbone." if any(k.startswith("backbone.") for k in sd) else "flow_net."
    return load_submodule_weights(flow_net, p, prefix)
