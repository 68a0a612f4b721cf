"""Dense event representations: voxel grids (E-RAFT), per-polarity histograms (EV-FlowNet), time surfaces.

Each representation comes as a function for one window, a ``*_batch`` function for ``B`` windows
(an :class:`~evo_toolkit.events.Events` stream with ``(B + 1,)`` int64 CSR ``offsets``, or a list of
windows) and an ``nn.Module`` that accepts both. All run on the events' device and return float32
``(C, H, W)`` / ``(B, C, H, W)``.
"""

from __future__ import annotations

from evo_toolkit.representations.histogram import (
    EventHistogram,
    events_to_histogram,
    events_to_histogram_batch,
)
from evo_toolkit.representations.time_surface import (
    TimeSurface,
    events_to_time_surface,
    events_to_time_surface_batch,
)
from evo_toolkit.representations.voxel import (
    VoxelGrid,
    VoxelMode,
    events_to_voxel_grid,
    events_to_voxel_grid_batch,
    normalize_voxel_grid,
)

__all__ = [
    "EventHistogram",
    "TimeSurface",
    "VoxelGrid",
    "VoxelMode",
    "events_to_histogram",
    "events_to_histogram_batch",
    "events_to_time_surface",
    "events_to_time_surface_batch",
    "events_to_voxel_grid",
    "events_to_voxel_grid_batch",
    "normalize_voxel_grid",
]
