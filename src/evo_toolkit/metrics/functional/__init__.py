"""Functional twins of the metric classes: plain functions over tensors (flow) and poses (trajectories)."""

from __future__ import annotations

from evo_toolkit.metrics.functional.flow import (
    angular_error,
    angular_error_map,
    end_point_error,
    endpoint_error_map,
    flow_pixel_mask,
    mvsec_outlier_percentage,
    mvsec_valid_mask,
    n_pixel_accuracy,
    outlier_percentage,
)
from evo_toolkit.metrics.functional.trajectory import (
    absolute_trajectory_error,
    absolute_translation_errors,
    error_statistics,
    mean_position_error,
    normalized_ape,
    relative_pose_error,
    relative_pose_errors,
    rpe_pairs,
)

__all__ = [
    "absolute_trajectory_error",
    "absolute_translation_errors",
    "angular_error",
    "angular_error_map",
    "end_point_error",
    "endpoint_error_map",
    "error_statistics",
    "flow_pixel_mask",
    "mean_position_error",
    "mvsec_outlier_percentage",
    "mvsec_valid_mask",
    "n_pixel_accuracy",
    "normalized_ape",
    "outlier_percentage",
    "relative_pose_error",
    "relative_pose_errors",
    "rpe_pairs",
]
