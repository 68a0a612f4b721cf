"""Event and voxel-grid images: red for positive, blue for negative polarity."""

from __future__ import annotations

import math
from typing import Literal

import torch

from evo_toolkit.events import Events
from evo_toolkit.representations import events_to_histogram
from evo_toolkit.utils.checks import check_shape

__all__ = ["events_to_image", "voxel_to_image"]

_RED = (255, 0, 0)
_BLUE = (0, 0, 255)


def _background(h: int, w: int, background: str, device: torch.device) -> torch.Tensor:
    if background not in ("white", "black"):
        raise ValueError(f"background must be 'white' or 'black', got {background!r}")
    value = 255 if background == "white" else 0
    return torch.full((h, w, 3), value, dtype=torch.uint8, device=device)


def events_to_image(events: Events, background: Literal["white", "black"] = "white") -> torch.Tensor:
    """Draw a window of events in red (positive) and blue (negative) on a plain background.

    A pixel is red where positive events outnumber negative ones, blue where negative ones do, and
    keeps the background colour otherwise (no events, or a tie).

    Float (rectified) coordinates are truncated to pixels; those outside the sensor are dropped
    (as in :func:`evo_toolkit.representations.events_to_histogram`).

    Args:
        events: the events to draw.
        background: ``"white"`` or ``"black"``.

    Returns:
        ``(H, W, 3)`` uint8 RGB on the events' device.

    Raises:
        ValueError: unknown ``background``.

    Example:
        >>> ev = Events.from_numpy(x=[0, 1], y=[0, 0], t=[0, 1], p=[1, -1], height=1, width=3)
        >>> events_to_image(ev)[0].tolist()
        [[255, 0, 0], [0, 0, 255], [255, 255, 255]]
    """
    img = _background(events.height, events.width, background, events.device)
    hist = events_to_histogram(events)
    net = hist[0] - hist[1]
    red = torch.tensor(_RED, dtype=torch.uint8, device=img.device)
    blue = torch.tensor(_BLUE, dtype=torch.uint8, device=img.device)
    img = torch.where((net > 0)[..., None], red, img)
    return torch.where((net < 0)[..., None], blue, img)


def voxel_to_image(voxel: torch.Tensor, percentile: float = 99.0) -> torch.Tensor:
    """Show a voxel grid (or any signed ``(C, H, W)`` stack) as one diverging red/white/blue image.

    The bins are summed, then scaled by the ``percentile`` (nearest rank) of the absolute non-zero
    values (robust to a few hot pixels) and clipped to ``[-1, 1]``: white = 0, red = positive,
    blue = negative.

    Args:
        voxel: ``(C, H, W)`` or ``(H, W)`` floating tensor.
        percentile: percentile (0-100] of ``|value|`` mapped to full colour.

    Returns:
        ``(H, W, 3)`` uint8 RGB on the voxel's device (all white for an all-zero grid).

    Raises:
        ShapeError: not ``(C, H, W)`` / ``(H, W)``.
        ValueError: ``percentile`` outside ``(0, 100]``.

    Example:
        >>> v = torch.zeros(2, 1, 3); v[0, 0, 0] = 1.0; v[1, 0, 2] = -2.0
        >>> voxel_to_image(v, percentile=100.0)[0].tolist()
        [[255, 127, 127], [255, 255, 255], [0, 0, 255]]
    """
    if voxel.dim() == 2:
        voxel = voxel[None]
    check_shape(voxel, "C H W", "voxel")
    if not 0 < percentile <= 100:
        raise ValueError(f"percentile must lie in (0, 100], got {percentile!r}")
    img = voxel.to(torch.float32).sum(dim=0)
    mag = img.abs()
    nz = mag[mag > 0]
    if nz.numel():
        k = max(1, math.ceil(percentile / 100.0 * nz.numel()))  # nearest-rank percentile
        scale = nz.kthvalue(k).values
    else:
        scale = torch.ones((), dtype=img.dtype, device=img.device)
    s = (img / scale).clamp(-1, 1)
    pos, neg = s.clamp(min=0), (-s).clamp(min=0)
    # white -> red for positive values, white -> blue for negative ones
    r = 1 - neg
    g = 1 - pos - neg
    b = 1 - pos
    rgb = torch.stack((r, g, b), dim=-1)
    return torch.floor(rgb * 255).clamp_(0, 255).to(torch.uint8)
