"""Preview of a dataset sample: frame, voxel grids, ground-truth flow (one PNG per sample)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from evo_toolkit.viz.events import voxel_to_image
from evo_toolkit.viz.flow import flow_to_color
from evo_toolkit.viz.trajectory import save_figure

__all__ = ["plot_sample_preview"]


def plot_sample_preview(sample: Mapping[str, Any], path: str | os.PathLike | None = None) -> Figure:
    """Panels of one sample dict: ``image_t1`` (if present), ``voxel_t0``, ``voxel_t1``, ``flow`` (GT).

    Voxel grids are shown with :func:`~evo_toolkit.viz.voxel_to_image` (bins summed, red = positive),
    ground-truth flow with the Middlebury colour wheel (invalid pixels black).

    Args:
        sample: a sample dict (:mod:`evo_toolkit.data`); needs ``voxel_t1``, the rest is optional.
        path: save a PNG there when given.

    Returns:
        The figure.

    Raises:
        KeyError: if the sample has no ``voxel_t1``.
    """
    if "voxel_t1" not in sample:
        raise KeyError("plot_sample_preview: the sample has no 'voxel_t1'")
    panels: list[tuple[str, Any, str | None]] = []
    if "image_t1" in sample:
        panels.append(("frame at t1", torch.as_tensor(sample["image_t1"])[0].cpu().numpy(), "gray"))
    for key, title in (("voxel_t0", "voxel grid, previous window"), ("voxel_t1", "voxel grid, flow window")):
        if key in sample:
            panels.append((title, voxel_to_image(torch.as_tensor(sample[key]).float()).cpu().numpy(), None))
    if "flow" in sample:
        flow = torch.as_tensor(sample["flow"]).float()
        valid = torch.as_tensor(sample["flow_valid"]).bool() if "flow_valid" in sample else None
        mag = torch.linalg.vector_norm(flow, dim=0)
        mag = mag[valid] if valid is not None else mag
        panels.append(
            (
                f"GT flow (max {float(mag.max()) if mag.numel() else 0.0:.1f} px)",
                flow_to_color(flow, valid=valid).cpu().numpy(),
                None,
            )
        )
    fig = Figure(figsize=(3.2 * len(panels), 3.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (title, img, cmap) in zip(axes, panels, strict=True):
        ax.imshow(img, cmap=cmap, vmin=0 if cmap else None, vmax=1 if cmap else None)
        ax.set_title(title, fontsize=9)
        ax.set_axis_off()
    name = f"{sample.get('sequence', '')} #{sample.get('index', '')}".strip()
    if name:
        fig.suptitle(name, fontsize=10)
    if path is not None:
        save_figure(fig, Path(path))
    return fig
