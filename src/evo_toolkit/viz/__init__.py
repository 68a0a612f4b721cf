"""Visualisation: the Middlebury flow colour wheel, event and voxel images, trajectory and statistics plots.

Plots build :class:`matplotlib.figure.Figure` objects with the Agg canvas (no pyplot, no
``matplotlib.use`` at import), so they work headless; ``path=`` saves PNGs atomically.
"""

from __future__ import annotations

from evo_toolkit.viz.events import events_to_image, voxel_to_image
from evo_toolkit.viz.flow import flow_to_color, make_colorwheel
from evo_toolkit.viz.samples import plot_sample_preview
from evo_toolkit.viz.trajectory import (
    plot_events_per_pixel_rate,
    plot_flow_magnitude_histogram,
    plot_trajectories,
    save_figure,
)

__all__ = [
    "events_to_image",
    "flow_to_color",
    "make_colorwheel",
    "plot_events_per_pixel_rate",
    "plot_flow_magnitude_histogram",
    "plot_sample_preview",
    "plot_trajectories",
    "save_figure",
    "voxel_to_image",
]
