"""Pose from flow: TartanVO's pose network, its input/output processing, official weights, loss.

Data flow: ``flow (B, 2, H, W) + intrinsics (B, 4)`` -> :func:`prepare_pose_input` (intrinsics layer,
TartanVO's CropCenter(448x640) + DownscaleFlow(4), flow / 20) -> :class:`TartanVOPoseNet` (raw
``(B, 6)``, NED, ``pose_std``-normalised) -> :func:`postprocess_pose` (``* pose_std``, translation scale)
-> :func:`motion_to_matrix` (``T_prev_curr`` in our camera convention). :class:`FlowPoseHead` chains
them. TartanVO's NED motion vectors are converted to our camera frame only in
:mod:`evo_toolkit.pose.postprocessing`.
"""

from __future__ import annotations

from evo_toolkit.pose.head import FlowPoseHead, PoseHeadOutput
from evo_toolkit.pose.losses import UpToScaleLoss, up_to_scale_loss, up_to_scale_loss_terms
from evo_toolkit.pose.postprocessing import (
    POSE_STD,
    denormalize_motion,
    matrix_to_motion,
    motion_to_matrix,
    normalize_motion,
    postprocess_pose,
    scale_translation,
)
from evo_toolkit.pose.preprocessing import (
    FLOW_NORM,
    TARTANVO_CROP_HW,
    TARTANVO_DOWNSCALE,
    CropPlan,
    crop_plan,
    intrinsics_layer,
    intrinsics_layers,
    pose_input_intrinsics,
    prepare_pose_input,
    resize_crop_downscale,
)
from evo_toolkit.pose.tartanvo import TARTANVO_INPUT_HW, TartanVOPoseNet
from evo_toolkit.pose.weights import POSE_NET_PREFIX, extract_pose_state_dict, load_official_tartanvo

__all__ = [
    "FLOW_NORM",
    "POSE_NET_PREFIX",
    "POSE_STD",
    "TARTANVO_CROP_HW",
    "TARTANVO_DOWNSCALE",
    "TARTANVO_INPUT_HW",
    "CropPlan",
    "FlowPoseHead",
    "PoseHeadOutput",
    "TartanVOPoseNet",
    "UpToScaleLoss",
    "crop_plan",
    "denormalize_motion",
    "extract_pose_state_dict",
    "intrinsics_layer",
    "intrinsics_layers",
    "load_official_tartanvo",
    "matrix_to_motion",
    "motion_to_matrix",
    "normalize_motion",
    "pose_input_intrinsics",
    "postprocess_pose",
    "prepare_pose_input",
    "resize_crop_downscale",
    "scale_translation",
    "up_to_scale_loss",
    "up_to_scale_loss_terms",
]
