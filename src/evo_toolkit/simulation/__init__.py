"""Dataset engine: scenes and renderer, 6-DoF trajectories, event simulator, dataset writer, statistics.

* :mod:`~evo_toolkit.simulation.esim`: :class:`EventSimulator` / :func:`simulate` (ESIM / vid2e model).
* :mod:`~evo_toolkit.simulation.sequence`: :class:`SequenceSpec` / :class:`SequenceRenderer` (frames,
  depth, flow and poses at any timestamp, from :mod:`scene`, :mod:`textures`, :mod:`render`,
  :mod:`trajectories`, :mod:`lighting`, :mod:`frame_camera`).
* :mod:`~evo_toolkit.simulation.folder`: events from TartanAir-v2 image folders.
* :mod:`~evo_toolkit.simulation.writer`: resumable dataset folders, sharded with ``Trainer.predict``.
* :mod:`~evo_toolkit.simulation.stats`: events/px/s, event rate, flow-magnitude statistics and plots.
"""

from __future__ import annotations

from evo_toolkit.simulation.esim import (
    EventSimulator,
    SimulatorInputError,
    log_intensity,
    sample_contrast_thresholds,
    simulate,
)
from evo_toolkit.simulation.folder import simulate_folder
from evo_toolkit.simulation.frame_camera import FrameCamera
from evo_toolkit.simulation.lighting import LIGHTING_PRESETS, Lighting
from evo_toolkit.simulation.scene import Scene
from evo_toolkit.simulation.sequence import (
    RESOLUTION_PRESETS,
    SequenceRenderer,
    SequenceSpec,
    resolution_preset,
)
from evo_toolkit.simulation.stats import SequenceStats, dataset_stats, sequence_stats
from evo_toolkit.simulation.trajectories import SPEED_PRESETS, random_trajectory
from evo_toolkit.simulation.writer import (
    SimulatorSettings,
    make_sequence_specs,
    simulate_dataset,
    write_sequence,
)

__all__ = [
    "LIGHTING_PRESETS",
    "RESOLUTION_PRESETS",
    "SPEED_PRESETS",
    "EventSimulator",
    "FrameCamera",
    "Lighting",
    "Scene",
    "SequenceRenderer",
    "SequenceSpec",
    "SequenceStats",
    "SimulatorInputError",
    "SimulatorSettings",
    "dataset_stats",
    "log_intensity",
    "make_sequence_specs",
    "random_trajectory",
    "resolution_preset",
    "sample_contrast_thresholds",
    "sequence_stats",
    "simulate",
    "simulate_dataset",
    "simulate_folder",
    "write_sequence",
]
