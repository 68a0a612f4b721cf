"""Optical-flow colour coding: the Middlebury colour wheel (Baker et al., ICCV 2007) with RAFT's semantics.

RAFT's ``core/utils/flow_viz.py`` (Tom Runia's port of Scharstein's C++ / Sun's Matlab code) is the
reference: a 55-colour wheel (segments RY=15, YG=6, GC=4, CB=11, BM=13, MR=6), hue from
``atan2(-v, -u)``, saturation from the radius normalised by the largest radius of the image
(``+ 1e-5``), radii > 1 darkened by 0.75 and ``floor(255 * colour)``. Flow to the right is red, down
(image y) yellow, left cyan, up blue/violet; zero flow is white.

Where we differ from RAFT's ``flow_to_color`` (documented choices):

* ``max_flow_px`` *normalises* by a fixed radius (so colours compare across images); RAFT's
  ``clip_flow`` clips both components to ``[0, clip]`` instead, which discards negative flow.
* The hue index of RAFT is ``floor((a + 1) / 2 * 54 + 1)`` and it indexes out of range for
  ``a = 1`` exactly (``v = -0.0``, ``u > 0``); we map that angle to ``a = -1``, the same direction.
* Arithmetic runs in the input's floating dtype (float32 normally; RAFT mixes float32 and float64),
  so a channel can differ by one grey level at a rounding boundary.
"""

from __future__ import annotations

import math
from typing import Literal

import torch

from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError

__all__ = ["flow_to_color", "make_colorwheel"]

_SEGMENTS = (("RY", 15), ("YG", 6), ("GC", 4), ("CB", 11), ("BM", 13), ("MR", 6))


def make_colorwheel(
    device: torch.device | str | None = None, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """The Middlebury colour wheel (RAFT's ``make_colorwheel``).

    Each segment ramps one RGB channel up or down while another stays at 255:
    red -> yellow (RY, 15 colours), yellow -> green (YG, 6), green -> cyan (GC, 4),
    cyan -> blue (CB, 11), blue -> magenta (BM, 13), magenta -> red (MR, 6). Ramps are
    ``floor(255 * i / n)`` for ``i = 0 .. n - 1``.

    Args:
        device: device of the result (default CPU).
        dtype: floating dtype of the result.

    Returns:
        ``(55, 3)`` RGB values in ``[0, 255]``.

    Example:
        >>> wheel = make_colorwheel()
        >>> wheel.shape, wheel[0].tolist(), wheel[15].tolist()
        (torch.Size([55, 3]), [255.0, 0.0, 0.0], [255.0, 255.0, 0.0])
    """
    rows = []
    for name, n in _SEGMENTS:
        ramp = [math.floor(255 * i / n) for i in range(n)]
        for r in ramp:
            rows.append({
                "RY": (255, r, 0), "YG": (255 - r, 255, 0), "GC": (0, 255, r),
                "CB": (0, 255 - r, 255), "BM": (r, 0, 255), "MR": (255, 0, 255 - r),
            }[name])
    return torch.tensor(rows, dtype=dtype, device=device)


def _colorize(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Colours ``(..., 3)`` in ``[0, 1]`` of normalised flow ``u, v`` (radius 1 = full saturation)."""
    wheel = make_colorwheel(device=u.device, dtype=u.dtype) / 255.0
    ncols = wheel.shape[0]
    rad = torch.sqrt(u * u + v * v)
    a = torch.atan2(-v, -u) / math.pi
    fk = (a + 1) / 2 * (ncols - 1) + 1
    fk = torch.where(fk >= ncols, fk - (ncols - 1), fk)  # a == 1 is the direction a == -1
    k0 = torch.floor(fk).to(torch.int64)
    k1 = k0 + 1
    k1 = torch.where(k1 == ncols, torch.ones_like(k1), k1)
    f = (fk - k0.to(fk.dtype))[..., None]
    col = (1 - f) * wheel[k0] + f * wheel[k1]
    rad = rad[..., None]
    inside = rad <= 1
    return torch.where(inside, 1 - rad * (1 - col), col * 0.75)


def flow_to_color(
    flow: torch.Tensor,
    max_flow_px: float | None = None,
    valid: torch.Tensor | None = None,
    output: Literal["uint8", "float"] = "uint8",
) -> torch.Tensor:
    """Colour-code optical flow with the Middlebury wheel.

    Args:
        flow: ``(2, H, W)`` or ``(B, 2, H, W)`` flow in pixels (channel 0 = x, 1 = y).
        max_flow_px: radius shown at full saturation; larger flow is darkened (x 0.75). Default:
            the largest radius of each image (RAFT), so every image uses the full wheel.
        valid: optional ``(H, W)`` / ``(B, H, W)`` bool mask; invalid pixels are black and do not
            count towards the maximum radius.
        output: ``"uint8"`` (``floor(255 * colour)``, as RAFT) or ``"float"`` (colour in ``[0, 1]``,
            same dtype as ``flow``).

    Returns:
        ``(H, W, 3)`` for one flow field (image layout, ready to save) or ``(B, 3, H, W)`` for a
        batch (tensor layout), RGB, on the flow's device.

    Raises:
        ShapeError: ``flow`` not ``(2, H, W)`` / ``(B, 2, H, W)`` or a mismatching ``valid``.
        ValueError: ``max_flow_px <= 0`` or an unknown ``output``.

    Example:
        >>> flow = torch.zeros(2, 1, 3); flow[0, 0, 1] = 1.0  # middle pixel moves right
        >>> flow_to_color(flow)[0].tolist()
        [[255, 255, 255], [255, 17, 0], [255, 255, 255]]
    """
    single = flow.dim() == 3
    check_shape(flow, "2 H W" if single else "B 2 H W", "flow")
    if max_flow_px is not None and not max_flow_px > 0:
        raise ValueError(f"max_flow_px must be > 0, got {max_flow_px!r}")
    if output not in ("uint8", "float"):
        raise ValueError(f"output must be 'uint8' or 'float', got {output!r}")
    f = flow[None] if single else flow
    if not f.is_floating_point():
        f = f.to(torch.float32)
    mask = None
    if valid is not None:
        mask = valid[None] if single else valid
        expected = (f.shape[0], *f.shape[2:])
        if mask.shape != expected:
            want = expected[1:] if single else expected
            raise ShapeError(f"valid: expected shape {tuple(want)}, got {tuple(valid.shape)}")
        mask = mask.to(torch.bool)
        f = torch.where(mask[:, None], f, torch.zeros((), dtype=f.dtype, device=f.device))
    u, v = f[:, 0], f[:, 1]
    if max_flow_px is None:
        rad_max = torch.sqrt(u * u + v * v).flatten(1).amax(dim=1)
        scale = (rad_max + 1e-5)[:, None, None]
    else:
        scale = torch.full((f.shape[0], 1, 1), float(max_flow_px), dtype=f.dtype, device=f.device)
    col = _colorize(u / scale, v / scale)  # (B, H, W, 3)
    if mask is not None:
        col = torch.where(mask[..., None], col, torch.zeros((), dtype=col.dtype, device=col.device))
    if output == "uint8":
        col = torch.floor(255 * col).clamp_(0, 255).to(torch.uint8)
    return col[0] if single else col.permute(0, 3, 1, 2).contiguous()
