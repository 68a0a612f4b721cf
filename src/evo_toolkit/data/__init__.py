"""Datasets, datamodules, augmentation, collation and evaluation protocols.

Every dataset yields the same **sample dict** (tensors, no batch dimension), so every module reads
every dataset: ``voxel_t0`` / ``voxel_t1`` ``(bins, H, W)`` (the window before the flow window and the
flow window, E-RAFT's convention), ``flow`` ``(2, H, W)`` px and ``flow_valid`` ``(H, W)`` bool,
``event_mask`` ``(H, W)`` bool, ``dt_us``, ``t0_us``, ``timestamp_us`` (= t1), ``T_prev_curr`` and
``T_world_cam`` ``(4, 4)`` float64 in the camera convention (x right, y down, z forward),
``intrinsics`` ``[fx, fy, cx, cy]``, ``sequence``, ``index``. Keys a dataset cannot provide are absent.
"""

from __future__ import annotations

from evo_toolkit.data.collate import collate_samples
from evo_toolkit.data.datamodules import FolderDataModule, SimulatedDataModule
from evo_toolkit.data.datasets import DSECFlow, MVSECFlow, MVSECOdometry, TartanAirV2, VECtorOdometry
from evo_toolkit.data.protocols import EvalProtocol, get_protocol, list_protocols

__all__ = [
    "DSECFlow",
    "EvalProtocol",
    "FolderDataModule",
    "MVSECFlow",
    "MVSECOdometry",
    "SimulatedDataModule",
    "TartanAirV2",
    "VECtorOdometry",
    "collate_samples",
    "get_protocol",
    "list_protocols",
]
