"""TartanEVO: event voxel grids -> optical flow (E-RAFT) -> relative pose (TartanVO head) -> trajectory.

Three modules:

* :mod:`~evo_toolkit.odometry.model`: the networks, :class:`TartanEVO` (a flow network ``flow_net``
  + a :class:`~evo_toolkit.pose.FlowPoseHead`) and the frame baseline :class:`FrameTartanVO`.
* :mod:`~evo_toolkit.odometry.run`: :func:`run_odometry`, a sequence of samples -> an
  :class:`OdometryResult` (estimated and reference :class:`~evo_toolkit.trajectory.Trajectory`).
* :mod:`~evo_toolkit.odometry.checkpoints`: every checkpoint file the toolkit reads or writes (ours,
  Lightning's, the authors' E-RAFT / TartanVO / RAFT / EV-FlowNet files), one strict loader.
"""

from __future__ import annotations

from evo_toolkit.odometry.checkpoints import (
    CHECKPOINT_FORMAT,
    FRAME_CHECKPOINT_FORMAT,
    POSE_HEAD_CHOICES,
    PoseHeadChoice,
    checkpoint_kind,
    checkpoint_pose_heads,
    default_checkpoint,
    load_flow_network,
    load_flow_weights,
    load_frame_tartanvo,
    load_pose_head,
    load_state_dict_strict,
    load_tartanevo,
    load_tartanevo_for,
    read_checkpoint,
    save_frame_tartanvo,
    save_tartanevo,
)
from evo_toolkit.odometry.model import FrameTartanVO, OdometryOutput, TartanEVO, resolve_num_bins
from evo_toolkit.odometry.run import (
    FLOW_SOURCES,
    OdometryResult,
    run_frame_odometry,
    run_odometry,
    sample_reference_trajectory,
)

__all__ = [
    "CHECKPOINT_FORMAT",
    "FLOW_SOURCES",
    "FRAME_CHECKPOINT_FORMAT",
    "POSE_HEAD_CHOICES",
    "FrameTartanVO",
    "OdometryOutput",
    "OdometryResult",
    "PoseHeadChoice",
    "TartanEVO",
    "checkpoint_kind",
    "checkpoint_pose_heads",
    "default_checkpoint",
    "load_flow_network",
    "load_flow_weights",
    "load_frame_tartanvo",
    "load_pose_head",
    "load_state_dict_strict",
    "load_tartanevo",
    "load_tartanevo_for",
    "read_checkpoint",
    "resolve_num_bins",
    "run_frame_odometry",
    "run_odometry",
    "sample_reference_trajectory",
    "save_frame_tartanvo",
    "save_tartanevo",
]
