"""Optical flow networks on event representations: E-RAFT (+ ``eraft-small``), EV-FlowNet, losses, weights.

Plus the frame baseline :class:`FrameRAFT` (RAFT on grayscale/RGB frames, built on the E-RAFT code).

Plain torch (no Lightning). Flow tensors are ``(B, 2, H, W)`` forward displacements in pixels over the
input window, channel 0 = x; iterative models return a list of predictions, the last being final.
"""

from __future__ import annotations

from evo_toolkit.flow.eraft import ERAFT, ERAFT_PRESETS, build_eraft, pad_to_multiple
from evo_toolkit.flow.evflownet import EVFlowNet
from evo_toolkit.flow.frames import FrameRAFT, load_official_raft
from evo_toolkit.flow.losses import (
    MultiScaleFlowLoss,
    SequenceLoss,
    downsample_flow_gt,
    multiscale_flow_loss,
    sequence_loss,
)
from evo_toolkit.flow.raft.upsample import convex_upsample, forward_interpolate
from evo_toolkit.flow.weights import (
    load_eraft_state_dict,
    load_official_eraft,
    load_official_evflownet,
    load_state_dict_strict,
    read_module_pickle_state_dict,
    strip_prefix,
)

__all__ = [
    "ERAFT",
    "ERAFT_PRESETS",
    "EVFlowNet",
    "FrameRAFT",
    "MultiScaleFlowLoss",
    "SequenceLoss",
    "build_eraft",
    "convex_upsample",
    "downsample_flow_gt",
    "forward_interpolate",
    "load_eraft_state_dict",
    "load_official_eraft",
    "load_official_evflownet",
    "load_official_raft",
    "load_state_dict_strict",
    "multiscale_flow_loss",
    "pad_to_multiple",
    "read_module_pickle_state_dict",
    "sequence_loss",
    "strip_prefix",
]
