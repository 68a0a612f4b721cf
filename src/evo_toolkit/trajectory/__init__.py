"""Trajectories: container, integration, timestamp association, Umeyama alignment and TUM/KITTI/EuRoC I/O.

:class:`Trajectory` holds int64 µs timestamps and float64 ``T_world_cam`` poses; alignment
(SE(3)/Sim(3)/scale/origin) always returns new objects.
"""

from __future__ import annotations

from evo_toolkit.trajectory.align import (
    AlignmentError,
    AlignmentMode,
    SimilarityTransform,
    align_poses,
    align_trajectory,
    umeyama_alignment,
)
from evo_toolkit.trajectory.associate import AssociationError, associate, matching_time_indices
from evo_toolkit.trajectory.baselines import constant_velocity_trajectory, zero_motion_trajectory
from evo_toolkit.trajectory.integrate import integrate, relative_motions
from evo_toolkit.trajectory.io import (
    TrajectoryFile,
    TrajectoryFileWarning,
    detect_trajectory_format,
    read_euroc,
    read_kitti,
    read_kitti_poses,
    read_kitti_times,
    read_trajectory,
    read_tum,
    write_kitti,
    write_tum,
)
from evo_toolkit.trajectory.trajectory import Trajectory

__all__ = [
    "AlignmentError",
    "AlignmentMode",
    "AssociationError",
    "SimilarityTransform",
    "Trajectory",
    "TrajectoryFile",
    "TrajectoryFileWarning",
    "align_poses",
    "align_trajectory",
    "associate",
    "constant_velocity_trajectory",
    "detect_trajectory_format",
    "integrate",
    "matching_time_indices",
    "read_euroc",
    "read_kitti",
    "read_kitti_poses",
    "read_kitti_times",
    "read_trajectory",
    "read_tum",
    "relative_motions",
    "umeyama_alignment",
    "write_kitti",
    "write_tum",
    "zero_motion_trajectory",
]
