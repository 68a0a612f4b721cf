"""RAFT building blocks shared by E-RAFT and its presets: encoders, correlation, update block, upsampling."""

from __future__ import annotations

from evo_toolkit.flow.raft.corr import (
    CorrBlock,
    all_pairs_correlation,
    bilinear_sampler,
    build_corr_pyramid,
    coords_grid,
    corr_lookup,
)
from evo_toolkit.flow.raft.encoders import BasicEncoder, ResidualBlock
from evo_toolkit.flow.raft.update import FlowHead, MotionEncoder, SepConvGRU, UpdateBlock
from evo_toolkit.flow.raft.upsample import ConvexUpsample, convex_upsample, forward_interpolate

__all__ = [
    "BasicEncoder",
    "ConvexUpsample",
    "CorrBlock",
    "FlowHead",
    "MotionEncoder",
    "ResidualBlock",
    "SepConvGRU",
    "UpdateBlock",
    "all_pairs_correlation",
    "bilinear_sampler",
    "build_corr_pyramid",
    "convex_upsample",
    "coords_grid",
    "corr_lookup",
    "forward_interpolate",
]
