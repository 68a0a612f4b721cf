"""Convex upsampling of a coarse flow field (RAFT) and forward splatting for warm starts (E-RAFT)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError


def convex_upsample(flow: torch.Tensor, mask: torch.Tensor, factor: int = 8) -> torch.Tensor:
    """Upsample flow by a learned convex combination of each coarse pixel's 3x3 neighbourhood.

    Every fine pixel is a softmax-weighted average of the 9 coarse neighbours of its coarse pixel
    (Teed & Deng, RAFT, ECCV 2020, Sec. 3.3). Values are multiplied by ``factor`` so the result is in
    fine-resolution pixels.

    Args:
        flow: (B, 2, H, W) coarse flow in coarse pixels.
        mask: (B, 9 * factor**2, H, W) unnormalised weights, channel ``k * factor**2 + dy * factor + dx``
            for neighbour k (row-major in the 3x3 window) and sub-pixel (dy, dx).
        factor: upsampling factor (8 in RAFT / E-RAFT).

    Returns:
        (B, 2, factor * H, factor * W) flow in fine pixels, dtype of ``flow``.

    Raises:
        ShapeError: if the shapes do not match.
    """
    check_shape(flow, "B 2 H W", "flow")
    b, _, h, w = flow.shape
    if mask.shape != (b, 9 * factor * factor, h, w):
        raise ShapeError(f"mask: expected shape {(b, 9 * factor * factor, h, w)}, got {tuple(mask.shape)}")
    weights = torch.softmax(mask.to(flow.dtype).view(b, 1, 9, factor, factor, h, w), dim=2)
    neighbours = F.unfold(factor * flow, kernel_size=3, padding=1).view(b, 2, 9, 1, 1, h, w)
    up = (weights * neighbours).sum(dim=2)  # (B, 2, f, f, H, W)
    return up.permute(0, 1, 4, 2, 5, 3).reshape(b, 2, factor * h, factor * w)


class ConvexUpsample(nn.Module):
    """Module form of :func:`convex_upsample` (no weights; the mask comes from the update block).

    Args:
        factor: upsampling factor.

    Shape:
        - flow: :math:`(B, 2, H, W)`, mask: :math:`(B, 9 f^2, H, W)`
        - Output: :math:`(B, 2, f H, f W)`
    """

    def __init__(self, factor: int = 8) -> None:
        super().__init__()
        self.factor = int(factor)

    def forward(self, flow: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """See :func:`convex_upsample`."""
        return convex_upsample(flow, mask, self.factor)

    def extra_repr(self) -> str:
        """Show the factor."""
        return f"factor={self.factor}"


def forward_interpolate(flow: torch.Tensor) -> torch.Tensor:
    """Forward-splat a flow field onto the pixels it points to (warm-start initialisation, E-RAFT).

    Each vector at pixel (x, y) is splatted to (x + dx, y + dy) with weights ``(1 - |Δx|)(1 - |Δy|)`` on
    the floor/ceil neighbours, and every target pixel gets the weighted mean of what lands on it; pixels
    that receive nothing get 0. As in E-RAFT's torch version, floor and ceil are taken separately, so a
    target that lands exactly on a pixel is counted for all four (floor, ceil) combinations. (RAFT's
    original uses nearest-neighbour griddata instead.)

    Args:
        flow: (B, 2, H, W) flow in pixels (e.g. the 1/8-resolution output of the previous pair).

    Returns:
        (B, 2, H, W) splatted flow, same dtype and device (differentiable with respect to the values).
    """
    check_shape(flow, "B 2 H W", "flow")
    b, _, h, w = flow.shape
    grid_y, grid_x = torch.meshgrid(
        torch.arange(h, device=flow.device, dtype=flow.dtype),
        torch.arange(w, device=flow.device, dtype=flow.dtype),
        indexing="ij",
    )
    tx = (grid_x + flow[:, 0]).reshape(b, -1)
    ty = (grid_y + flow[:, 1]).reshape(b, -1)
    values = flow.reshape(b, 2, -1)
    acc = flow.new_zeros(b, 2, h * w)
    wsum = flow.new_zeros(b, h * w)
    for cx in (torch.floor(tx), torch.ceil(tx)):
        for cy in (torch.floor(ty), torch.ceil(ty)):
            wgt = (1 - (tx - cx).abs()) * (1 - (ty - cy).abs())
            inside = (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
            wgt = wgt * inside.to(wgt.dtype)
            idx = (cy.clamp(0, h - 1) * w + cx.clamp(0, w - 1)).long()
            wsum = wsum.scatter_add(1, idx, wgt)
            acc = acc.scatter_add(2, idx.unsqueeze(1).expand(b, 2, -1), values * wgt.unsqueeze(1))
    return (acc / (wsum.unsqueeze(1) + 1e-15)).view(b, 2, h, w)
