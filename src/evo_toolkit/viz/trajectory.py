"""Trajectory and dataset-statistics plots with matplotlib, without any GUI backend.

Figures are built from :class:`matplotlib.figure.Figure` directly and rendered with the Agg canvas,
so nothing here calls ``matplotlib.use`` or ``pyplot`` (safe in workers, tests and headless
servers). ``path`` arguments save a PNG atomically (temporary file + rename).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from evo_toolkit.utils.errors import ShapeError
from evo_toolkit.utils.io import save_figure_atomic

__all__ = [
    "plot_events_per_pixel_rate",
    "plot_flow_magnitude_histogram",
    "plot_trajectories",
    "save_figure",
]

ArrayLike = np.ndarray | torch.Tensor
Plane = Literal["xz", "xy", "yz", "zx", "yx", "zy"]
_AXIS = {"x": 0, "y": 1, "z": 2}


def _np(a: ArrayLike | Sequence, name: str) -> np.ndarray:
    if isinstance(a, torch.Tensor):
        return a.detach().cpu().to(torch.float64).numpy()
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{name}: cannot convert {type(a).__name__} to a float array ({e})") from e


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 120) -> Path:
    """Render ``fig`` with the Agg canvas and write it as PNG to ``path`` atomically.

    Args:
        fig: the figure.
        path: destination (parent folders are created).
        dpi: resolution.

    Returns:
        The destination path.
    """
    if fig.canvas is None or not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    return save_figure_atomic(fig, path, format="png", dpi=dpi)


def _positions(a: ArrayLike, name: str) -> np.ndarray:
    arr = _np(a, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ShapeError(f"{name}: expected shape (N, 3), got {arr.shape}")
    return arr


def plot_trajectories(
    estimate_positions: ArrayLike | Sequence[ArrayLike],
    reference_positions: ArrayLike | None = None,
    labels: Sequence[str] | None = None,
    timestamps_s: ArrayLike | None = None,
    plane: Plane = "xz",
    title: str | None = None,
    path: str | os.PathLike | None = None,
) -> Figure:
    """Plot estimated trajectories (and a reference) as a top view plus per-axis curves.

    Left: the trajectories projected on ``plane`` (default ``"xz"``: the ground plane of our camera
    convention, x right, z forward, y down), equal axis scales, start marked with a circle. Right:
    x, y and z against time (or sample index).

    Args:
        estimate_positions: ``(N, 3)`` positions in metres, or a list of such arrays (several
            estimates, e.g. methods), tensors or numpy.
        reference_positions: optional ``(M, 3)`` ground-truth positions (drawn dashed, black).
        labels: one label per estimate, then optionally one for the reference (default
            ``"estimate"``, ``"estimate 1"`` ... and ``"reference"``).
        timestamps_s: optional ``(N,)`` times in seconds for the right-hand plots (all arrays must
            then have N rows); default the sample index.
        plane: two of ``x, y, z``: horizontal then vertical plot axis of the top view.
        title: figure title.
        path: save a PNG there (atomically) when given.

    Returns:
        The :class:`matplotlib.figure.Figure` (no pyplot state is touched).

    Raises:
        ShapeError: positions not ``(N, 3)``, or timestamps that do not match.
        ValueError: unknown ``plane`` or too few labels.
    """
    if plane not in ("xz", "xy", "yz", "zx", "yx", "zy"):
        raise ValueError(f"plane must be two distinct axes of 'xyz' such as 'xz', got {plane!r}")
    single = isinstance(estimate_positions, (np.ndarray, torch.Tensor)) and np.ndim(estimate_positions) == 2
    estimates = [estimate_positions] if single else list(estimate_positions)  # type: ignore[arg-type]
    est = [_positions(e, f"estimate_positions[{i}]") for i, e in enumerate(estimates)]
    ref = None if reference_positions is None else _positions(reference_positions, "reference_positions")
    names = list(labels) if labels is not None else (
        ["estimate"] if len(est) == 1 else [f"estimate {i + 1}" for i in range(len(est))])
    if len(names) < len(est):
        raise ValueError(f"labels: need one per estimate ({len(est)}), got {len(names)}")
    ref_name = names[len(est)] if len(names) > len(est) else "reference"
    times = None
    if timestamps_s is not None:
        times = _np(timestamps_s, "timestamps_s").reshape(-1)
        for i, e in enumerate(est + ([ref] if ref is not None else [])):
            if e.shape[0] != times.shape[0]:
                raise ShapeError(f"timestamps_s: {times.shape[0]} times but trajectory {i} has "
                                 f"{e.shape[0]} rows")
    fig = Figure(figsize=(12, 6), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, 2, width_ratios=(1.2, 1.0))
    top = fig.add_subplot(grid[:, 0])
    h, v = _AXIS[plane[0]], _AXIS[plane[1]]
    series = [(e, n, {}) for e, n in zip(est, names)]
    if ref is not None:
        series.append((ref, ref_name, {"color": "black", "linestyle": "--"}))
    for arr, name, style in series:
        (line,) = top.plot(arr[:, h], arr[:, v], label=name, **style)
        if len(arr):
            top.plot(arr[0, h], arr[0, v], "o", color=line.get_color())
    top.set_xlabel(f"{plane[0]} [m]")
    top.set_ylabel(f"{plane[1]} [m]")
    top.set_aspect("equal", adjustable="datalim")
    top.grid(True, alpha=0.3)
    top.legend(loc="best")
    top.set_title(f"top view ({plane[0]}-{plane[1]} plane)")
    axes = [fig.add_subplot(grid[i, 1]) for i in range(3)]
    for i, (ax, axis_name) in enumerate(zip(axes, "xyz")):
        for arr, name, style in series:
            xs = times if times is not None else np.arange(len(arr))
            ax.plot(xs, arr[:, i], label=name, **style)
        ax.set_ylabel(f"{axis_name} [m]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]" if times is not None else "sample")
    if title:
        fig.suptitle(title)
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_flow_magnitude_histogram(
    flow: ArrayLike,
    valid: ArrayLike | None = None,
    kind: Literal["flow", "magnitude"] = "flow",
    bins: int = 100,
    log_scale: bool = True,
    title: str | None = None,
    path: str | os.PathLike | None = None,
) -> Figure:
    """Histogram of optical-flow magnitudes ``||(u, v)||`` in pixels (dataset statistics).

    Args:
        flow: ``(2, H, W)`` or ``(B, 2, H, W)`` flow in pixels (``kind="flow"``), or magnitudes in
            pixels of any shape (``kind="magnitude"``).
        valid: optional bool mask ``(H, W)`` / ``(B, H, W)`` (or the magnitudes' shape); only valid
            pixels are counted.
        kind: what ``flow`` holds.
        bins: number of histogram bins.
        log_scale: logarithmic count axis.
        title: axes title (default states the pixel count and the mean/median).
        path: save a PNG there (atomically) when given.

    Returns:
        The figure.

    Raises:
        ShapeError: ``flow`` is not ``(2, H, W)`` / ``(B, 2, H, W)`` for ``kind="flow"``, or ``valid``
            does not match.
        ValueError: ``bins < 1`` or an unknown ``kind``.
    """
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    if kind not in ("flow", "magnitude"):
        raise ValueError(f"kind must be 'flow' or 'magnitude', got {kind!r}")
    arr = _np(flow, "flow")
    if kind == "flow":
        if arr.ndim not in (3, 4) or arr.shape[-3] != 2:
            raise ShapeError(f"flow: expected shape (2, H, W) or (B, 2, H, W), got {arr.shape}")
        mag = np.sqrt(np.sum(arr**2, axis=-3))
    else:
        mag = arr
    if valid is not None:
        m = _np(valid, "valid").astype(bool)
        if m.shape != mag.shape:
            raise ShapeError(f"valid: expected shape {mag.shape}, got {m.shape}")
        mag = mag[m]
    mag = mag[np.isfinite(mag)].reshape(-1)
    fig = Figure(figsize=(6, 4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.hist(mag, bins=bins, log=log_scale, color="tab:blue")
    ax.set_xlabel("flow magnitude [px]")
    ax.set_ylabel("pixels")
    if title is None:
        stats = f", mean {mag.mean():.2f} px, median {np.median(mag):.2f} px" if mag.size else ""
        title = f"{mag.size} pixels{stats}"
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_events_per_pixel_rate(
    image: ArrayLike,
    unit: str = "events/px/s",
    title: str | None = None,
    log_scale: bool = False,
    path: str | os.PathLike | None = None,
) -> Figure:
    """Show a per-pixel event-rate image (e.g. events per pixel per second) with a colour bar.

    Args:
        image: ``(H, W)`` rates.
        unit: label of the colour bar.
        title: axes title (default: mean and max rate).
        log_scale: logarithmic colour scale (zeros are shown at the lowest colour).
        path: save a PNG there (atomically) when given.

    Returns:
        The figure.

    Raises:
        ShapeError: ``image`` is not 2-D.
    """
    img = _np(image, "image")
    if img.ndim != 2:
        raise ShapeError(f"image: expected shape (H, W), got {img.shape}")
    fig = Figure(figsize=(7, 5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    norm = None
    if log_scale:
        from matplotlib.colors import LogNorm

        pos = img[img > 0]
        if pos.size:
            norm = LogNorm(vmin=float(pos.min()), vmax=float(pos.max()))
            img = np.where(img > 0, img, float(pos.min()))
    im = ax.imshow(img, cmap="viridis", norm=norm, interpolation="nearest")
    fig.colorbar(im, ax=ax, label=unit)
    ax.set_xlabel("x [px]")
    ax.set_ylabel("y [px]")
    ax.set_title(title if title is not None else f"mean {img.mean():.3g}, max {img.max():.3g} {unit}")
    if path is not None:
        save_figure(fig, path)
    return fig
