"""Official TartanVO weights: entry points into :mod:`evo_toolkit.odometry.checkpoints`.

Every checkpoint file is read, recognised and strictly loaded there (one reader, one key report);
these names stay importable from :mod:`evo_toolkit.pose` and call it. The import is deferred to the
call because ``odometry`` builds on ``pose``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from evo_toolkit.pose.tartanvo import TartanVOPoseNet

__all__ = ["POSE_NET_PREFIX", "extract_pose_state_dict", "load_official_tartanvo"]

#: Prefix of the pose network inside the official ``VONet`` state_dict.
POSE_NET_PREFIX = "flowPoseNet."


def extract_pose_state_dict(
    state_dict: Mapping[str, object], source: str = "checkpoint"
) -> dict[str, torch.Tensor]:
    """:func:`evo_toolkit.odometry.checkpoints.extract_pose_state_dict`."""
    from evo_toolkit.odometry import checkpoints

    return checkpoints.extract_pose_state_dict(state_dict, source)


def load_official_tartanvo(
    path: str | os.PathLike[str] | Mapping[str, object], map_location: str | torch.device = "cpu"
) -> TartanVOPoseNet:
    """:func:`evo_toolkit.odometry.checkpoints.load_official_tartanvo` (``tartanvo_1914.pkl``, strict)."""
    from evo_toolkit.odometry import checkpoints

    return checkpoints.load_official_tartanvo(path, map_location)
