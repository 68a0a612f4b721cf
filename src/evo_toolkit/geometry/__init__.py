"""Geometry: frame conventions (NED <-> camera), pinhole cameras, SE(3) helpers, flow from depth + pose."""

from __future__ import annotations

from evo_toolkit.geometry.flow import flow_from_depth_pose
from evo_toolkit.geometry.frames import NED_FROM_CAM, cam_to_ned, ned_to_cam
from evo_toolkit.geometry.pinhole import (
    PinholeCamera,
    backproject_depth,
    intrinsics_to_matrix,
    pixel_grid,
    project_points,
)
from evo_toolkit.geometry.se3 import (
    interpolate_pose,
    matrix_to_quaternion_wxyz,
    pose_from_rotation_translation,
    pose_from_translation_quaternion,
    pose_from_translation_rotvec,
    pose_inverse,
    pose_to_translation_quaternion,
    pose_to_translation_rotvec,
    quaternion_wxyz_to_matrix,
    relative_pose,
    rotation_angle,
    se3_exp,
    se3_log,
    so3_exp,
    so3_log,
    transform_points,
)
from evo_toolkit.geometry.warp import BackwardWarp, backward_warp, flow_target_in_image

__all__ = [
    "NED_FROM_CAM",
    "BackwardWarp",
    "PinholeCamera",
    "backproject_depth",
    "backward_warp",
    "cam_to_ned",
    "flow_from_depth_pose",
    "flow_target_in_image",
    "interpolate_pose",
    "intrinsics_to_matrix",
    "matrix_to_quaternion_wxyz",
    "ned_to_cam",
    "pixel_grid",
    "pose_from_rotation_translation",
    "pose_from_translation_quaternion",
    "pose_from_translation_rotvec",
    "pose_inverse",
    "pose_to_translation_quaternion",
    "pose_to_translation_rotvec",
    "project_points",
    "quaternion_wxyz_to_matrix",
    "relative_pose",
    "rotation_angle",
    "se3_exp",
    "se3_log",
    "so3_exp",
    "so3_log",
    "transform_points",
]
