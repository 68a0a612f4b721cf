"""Backward warping of images by optical flow (``grid_sample``, RAFT's ``bilinear_sampler`` semantics).

``backward_warp(image1, flow01)[p] = image1[p + flow01[p]]``: with the *forward* flow from frame 0 to
frame 1 (defined at frame-0 pixels), warping frame 1 gives a reconstruction of frame 0. Coordinates
follow the integer-pixel-centre convention of :mod:`evo_toolkit.geometry.pinhole`, which is
``align_corners=True`` in ``grid_sample`` (pixel ``0`` maps to ``-1`` and ``W - 1`` to ``+1``), as in
RAFT's ``core/utils/utils.py::bilinear_sampler``.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from evo_toolkit.utils.checks import check_shape

__all__ = ["BackwardWarp", "backward_warp", "flow_target_in_image"]

_MODES = ("bilinear", "nearest")
_PADDINGS = ("zeros", "border", "reflection")



def _flow_targets(flow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Target pixel coordinates ``p + flow(p)``: ``(x, y)``, each ``(B, H, W)`` (flow's dtype and device)."""
    _, _, h, w = flow.shape
    ys = torch.arange(h, device=flow.device, dtype=flow.dtype)
    xs = torch.arange(w, device=flow.device, dtype=flow.dtype)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    return gx + flow[:, 0], gy + flow[:, 1]

def backward_warp(
    image: torch.Tensor,
    flow: torch.Tensor,
    mode: Literal["bilinear", "nearest"] = "bilinear",
    padding_mode: Literal["zeros", "border", "reflection"] = "zeros",
) -> torch.Tensor:
    """Sample ``image`` at ``p + flow(p)`` for every pixel ``p``.

    Args:
        image: ``(B, C, H, W)`` image to sample from (frame 1).
        flow: ``(B, 2, H, W)`` flow in pixels, channel 0 = x, 1 = y (forward flow 0 -> 1 at frame-0 pixels).
        mode: ``"bilinear"`` or ``"nearest"`` interpolation.
        padding_mode: value outside the image: ``"zeros"``, ``"border"`` or ``"reflection"``.

    Returns:
        ``(B, C, H, W)`` warped image (a reconstruction of frame 0), same dtype as ``image``.

    Raises:
        ShapeError: on wrong shapes; ValueError on unknown options.

    Example:
        >>> img = torch.arange(12.0).reshape(1, 1, 3, 4)
        >>> flow = torch.zeros(1, 2, 3, 4); flow[:, 0] = 1.0  # everything comes from one pixel right
        >>> backward_warp(img, flow)[0, 0, 0].tolist()
        [1.0, 2.0, 3.0, 0.0]
    """
    check_shape(image, "B C H W", "image")
    check_shape(flow, "B 2 H W", "flow")
    if image.shape[0] != flow.shape[0] or image.shape[-2:] != flow.shape[-2:]:
        raise ValueError(
            f"backward_warp: image {tuple(image.shape)} and flow {tuple(flow.shape)} must share B, H, W"
        )
    if mode not in _MODES:
        raise ValueError(f"backward_warp: mode must be one of {_MODES}, got {mode!r}")
    if padding_mode not in _PADDINGS:
        raise ValueError(f"backward_warp: padding_mode must be one of {_PADDINGS}, got {padding_mode!r}")
    _, _, h, w = image.shape
    x, y = _flow_targets(flow)
    # align_corners=True: pixel 0 -> -1, pixel W-1 -> +1 (a 1-pixel axis maps everything to 0).
    xn = 2.0 * x / max(w - 1, 1) - 1.0
    yn = 2.0 * y / max(h - 1, 1) - 1.0
    grid = torch.stack((xn, yn), dim=-1).to(image.dtype)
    return F.grid_sample(image, grid, mode=mode, padding_mode=padding_mode, align_corners=True)


def flow_target_in_image(flow: torch.Tensor) -> torch.Tensor:
    """``(B, H, W)`` bool: where ``p + flow(p)`` lies inside ``[0, W-1] x [0, H-1]``.

    Args:
        flow: ``(B, 2, H, W)`` flow in pixels.

    Returns:
        ``(B, H, W)`` boolean mask.
    """
    check_shape(flow, "B 2 H W", "flow")
    _, _, h, w = flow.shape
    x, y = _flow_targets(flow)
    return (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)


class BackwardWarp(nn.Module):
    """Module form of :func:`backward_warp`.

    Args:
        mode: ``"bilinear"`` or ``"nearest"``.
        padding_mode: ``"zeros"``, ``"border"`` or ``"reflection"``.

    Shape:
        - image: ``(B, C, H, W)``
        - flow: ``(B, 2, H, W)``
        - output: ``(B, C, H, W)``
    """

    def __init__(
        self,
        mode: Literal["bilinear", "nearest"] = "bilinear",
        padding_mode: Literal["zeros", "border", "reflection"] = "zeros",
    ) -> None:
        super().__init__()
        if mode not in _MODES:
            raise ValueError(f"BackwardWarp: mode must be one of {_MODES}, got {mode!r}")
        if padding_mode not in _PADDINGS:
            raise ValueError(f"BackwardWarp: padding_mode must be one of {_PADDINGS}, got {padding_mode!r}")
        self.mode = mode
        self.padding_mode = padding_mode

    def forward(self, image: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
        """Warp ``image`` by ``flow`` (see :func:`backward_warp`)."""
        return backward_warp(image, flow, mode=self.mode, padding_mode=self.padding_mode)  # type: ignore[arg-type]

    def extra_repr(self) -> str:
        """Options shown in ``repr``."""
        return f"mode={self.mode!r}, padding_mode={self.padding_mode!r}"
