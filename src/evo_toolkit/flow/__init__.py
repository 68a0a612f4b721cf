"""Optical flow networks on event representations: E-RAFT (+ ``eraft-small``), EV-FlowNet, losses, weights.

Plain torch (no Lightning). Flow tensors are ``(B, 2, H, W)`` forward displacements in pixels over the
input window, channel 0 = x; iterative models return a list of predictions, the last being final.
"""

from __future__ import annotations

from evo_toolkit.flow.eraft import ERAFT, ERAFT_PRESETS, build_eraft, pad_to_multiple
from evo_toolkit.flow.raft.upsample import convex_upsample, forward_interpolate

__all__ = [
    "ERAFT",
    "ERAFT_PRESETS",
    "build_eraft",
    "convex_upsample",
    "forward_interpolate",
    "pad_to_multiple",
]
