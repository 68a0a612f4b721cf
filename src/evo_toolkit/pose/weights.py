"""Loading the official TartanVO weights into :class:`~evo_toolkit.pose.TartanVOPoseNet`.

The released TartanVO model (``models/tartanvo_1914.pkl``) is a plain ``torch.save``-d state_dict of the
whole ``VONet``: ``flowNet.*`` (PWC-Net, 128 entries) and ``flowPoseNet.*`` (the pose network, 120
entries), possibly with a DataParallel ``module.`` prefix (``TartanVO.load_model`` retries with
``k[7:]``). We keep only the ``flowPoseNet.`` entries and load them with ``strict=True``; unlike the
official loader (a silent partial ``update``) any missing, unexpected or mis-shaped key raises
:class:`~evo_toolkit.utils.errors.CheckpointError`. A state_dict of a standalone ``VOFlowRes`` (no prefix)
is accepted too, as is a dict that nests the state_dict under ``"state_dict"`` or ``"model"`` (our
extension, for re-saved checkpoints).
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import torch

from evo_toolkit.pose.tartanvo import TartanVOPoseNet
from evo_toolkit.utils.errors import CheckpointError

__all__ = ["POSE_NET_PREFIX", "extract_pose_state_dict", "load_official_tartanvo"]

#: Prefix of the pose network inside the official ``VONet`` state_dict.
POSE_NET_PREFIX = "flowPoseNet."
_DP_PREFIX = "module."
_MAX_LISTED = 8


def _listing(keys: list[str]) -> str:
    head = ", ".join(keys[:_MAX_LISTED])
    more = f" ... (+{len(keys) - _MAX_LISTED} more)" if len(keys) > _MAX_LISTED else ""
    return head + more


def extract_pose_state_dict(
    state_dict: Mapping[str, object], source: str = "checkpoint"
) -> dict[str, torch.Tensor]:
    """Pick the pose-network entries out of an official TartanVO state_dict.

    Strips a ``module.`` prefix from every key if all keys carry it, then keeps the keys under
    ``flowPoseNet.`` with the prefix removed; if there are none, the dict is taken as a standalone
    ``VOFlowRes`` state_dict.

    Args:
        state_dict: mapping from key to tensor.
        source: a name for error messages (e.g. the file path).

    Returns:
        A new ``dict`` with the pose-network keys (``firstconv.0.0.weight`` ...).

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
    bad = [k for k, v in pose.items() if not isinstance(v, torch.Tensor)]
    if bad:
        raise CheckpointError(f"{source}: entries are not tensors: {_listing(sorted(bad))}")
    return pose  # type: ignore[return-value]


def _check_against(model: TartanVOPoseNet, pose: Mapping[str, torch.Tensor], source: str) -> None:
    expected = model.state_dict()
    missing = sorted(set(expected) - set(pose))
    unexpected = sorted(set(pose) - set(expected))
    mismatched = [
        f"{k}: checkpoint {tuple(pose[k].shape)} vs model {tuple(expected[k].shape)}"
        for k in expected
        if k in pose and tuple(pose[k].shape) != tuple(expected[k].shape)
    ]
    if missing or unexpected or mismatched:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing keys: {_listing(missing)}")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected keys: {_listing(unexpected)}")
        if mismatched:
            parts.append(f"{len(mismatched)} shape mismatches: {_listing(mismatched)}")
        raise CheckpointError(
            f"{source}: does not match TartanVOPoseNet (official VOFlowRes, {len(expected)} entries): "
            + "; ".join(parts)
        )


def load_official_tartanvo(
    path: str | os.PathLike[str] | Mapping[str, object], map_location: str | torch.device = "cpu"
) -> TartanVOPoseNet:
    """Build a :class:`TartanVOPoseNet` and load the official TartanVO pose weights strictly.

    Args:
        path: a TartanVO checkpoint file (``tartanvo_1914.pkl``: full ``VONet`` state_dict, optionally
            ``module.``-prefixed), a standalone pose-network state_dict file, or an already loaded
            state_dict mapping.
        map_location: where ``torch.load`` puts the tensors (default CPU; the model is built on CPU and
            the tensors copied into it).

    Returns:
        The pose network in eval mode, on CPU.

    Raises:
        FileNotFoundError: if the file does not exist.
        CheckpointError: if the file cannot be read as a weights-only state_dict or does not match.
    """
    if isinstance(path, Mapping):
        obj: object = path
        source = "state_dict"
    else:
        source = os.fspath(path)
        if not os.path.isfile(source):
            raise FileNotFoundError(f"TartanVO checkpoint not found: {source}")
        try:
            obj = torch.load(source, map_location=map_location, weights_only=True)
        except Exception as exc:  # unpickling errors have many types; report them uniformly
            raise CheckpointError(f"{source}: cannot load as a weights-only state_dict ({exc})") from exc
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
    _check_against(model, pose, source)
    model.load_state_dict(pose, strict=True)
    return model.eval()
