"""TartanVO input preparation: intrinsics layer, CropCenter + DownscaleFlow, flow normalisation.

The authors' test pipeline (Wang et al., CoRL 2020; ``docs/models.md`` §4) is, per image pair of size
``H x W``:

1. ``make_intrinsics_layer(W, H, fx, fy, cx, cy)``: an ``H x W x 2`` map of
   ``((u - cx + 0.5) / fx, (v - cy + 0.5) / fy)`` at the **original** size;
2. ``CropCenter((448, 640))``: if ``H < 448`` or ``W < 640`` every array is first resized (bilinear,
   cv2 ``INTER_LINEAR``) by ``s = max(448 / H, 640 / W)`` to ``round(H s) x round(W s)``; then every
   array is cropped at ``y1 = (h - 448) // 2``, ``x1 = (w - 640) // 2``;
3. PWC-Net estimates the flow on the cropped 448x640 images, at 1/4 resolution, in units of
   full-resolution pixels / 20;
4. ``DownscaleFlow(4)``: flow and intrinsics layer are resized by 0.25 (bilinear), the flow *values*
   are not rescaled.

The pose network therefore sees ``[flow_x / 20, flow_y / 20, layer_x, layer_y]`` at 112x160, with the
flow in pixels of the 448x640 crop. :func:`prepare_pose_input` reproduces this for a dense flow that
is given at the input resolution ``H x W`` (E-RAFT's full-resolution output), with the same geometric
operations applied to the flow and the intrinsics layer:

* **Faithful**: the intrinsics layer (built at ``H x W`` and carried through resize/crop/downscale,
  as TartanVO does), the resize rule, the centre crop offsets, the bilinear 0.25 downscale
  (``F.interpolate(bilinear, align_corners=False, antialias=False)`` equals cv2 ``INTER_LINEAR``
  here), the /20 scaling and the unscaled flow values under the 0.25 downscale.
* **Our extension**: TartanVO never resizes a flow field (PWC-Net runs on the resized images). When
  the input is smaller than 448x640 we resize the flow with the images and multiply its values by
  the resize factors ``(w / W, h / H)`` so that it stays in pixels of the resized image; and our flow
  is downscaled from full resolution instead of being estimated at 1/4 resolution.

The intrinsics layer is linear in the pixel coordinates, so the carried layer equals the analytic
layer of the effective intrinsics :func:`pose_input_intrinsics` (exactly in the interior).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
import torch.nn.functional as F

from evo_toolkit.pose.tartanvo import TARTANVO_INPUT_HW
from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError

__all__ = [
    "FLOW_NORM",
    "TARTANVO_CROP_HW",
    "TARTANVO_DOWNSCALE",
    "CropPlan",
    "crop_plan",
    "intrinsics_layer",
    "intrinsics_layers",
    "pose_input_intrinsics",
    "prepare_pose_input",
    "resize_crop_downscale",
]

#: Centre-crop size (height, width) of TartanVO's ``CropCenter``.
TARTANVO_CROP_HW: tuple[int, int] = (448, 640)
#: Factor of TartanVO's ``DownscaleFlow``.
TARTANVO_DOWNSCALE: int = 4
#: TartanVO's ``flow_norm``: the pose network sees flow (px of the 448x640 crop) divided by this.
FLOW_NORM: float = 20.0


class CropPlan(NamedTuple):
    """TartanVO's ``CropCenter`` decision for one input size.

    Attributes:
        resized_hw: size ``(h, w)`` after the optional up-scaling (the input size when none is needed).
        offset_yx: top-left corner ``(y1, x1)`` of the crop inside the resized image.
    """

    resized_hw: tuple[int, int]
    offset_yx: tuple[int, int]


def crop_plan(height: int, width: int, crop_hw: Sequence[int] = TARTANVO_CROP_HW) -> CropPlan:
    """Compute TartanVO's ``CropCenter`` resize and crop for an ``height x width`` input.

    If the input is smaller than the crop in either dimension it is scaled by
    ``s = max(th / H, tw / W)`` to ``(round(H s), round(W s))`` (Python ``round``, as the official code);
    the crop starts at ``((h - th) // 2, (w - tw) // 2)``.

    Args:
        height: input height in pixels.
        width: input width in pixels.
        crop_hw: crop size ``(th, tw)``; TartanVO uses (448, 640).

    Returns:
        A :class:`CropPlan` ``((h, w), (y1, x1))``.

    Raises:
        ValueError: if a size is not positive.

    Example:
        >>> crop_plan(480, 640)
        CropPlan(resized_hw=(480, 640), offset_yx=(16, 0))
        >>> crop_plan(260, 346)
        CropPlan(resized_hw=(481, 640), offset_yx=(16, 0))
    """
    th, tw = int(crop_hw[0]), int(crop_hw[1])
    if height <= 0 or width <= 0 or th <= 0 or tw <= 0:
        raise ValueError(f"crop_plan: sizes must be positive, got input {height}x{width}, crop {th}x{tw}")
    scale_h = th / height if th > height else 1.0
    scale_w = tw / width if tw > width else 1.0
    h, w = height, width
    if scale_h > 1.0 or scale_w > 1.0:
        scale = max(scale_h, scale_w)
        h, w = int(round(height * scale)), int(round(width * scale))
    return CropPlan((h, w), ((h - th) // 2, (w - tw) // 2))


def intrinsics_layer(
    height: int,
    width: int,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    *,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """TartanVO's intrinsics layer ``make_intrinsics_layer`` as a ``(2, H, W)`` tensor.

    Channel 0 holds ``(u - cx + 0.5) / fx`` and channel 1 ``(v - cy + 0.5) / fy`` for the pixel column
    ``u`` and row ``v`` (the ``+0.5`` is TartanVO's).

    Args:
        height: layer height ``H`` in pixels.
        width: layer width ``W`` in pixels.
        fx: focal length along x in pixels.
        fy: focal length along y in pixels.
        cx: principal point x in pixels.
        cy: principal point y in pixels.
        dtype: output dtype.
        device: output device.

    Returns:
        ``(2, H, W)`` layer (dimensionless: normalised image coordinates).

    Raises:
        ValueError: if the size is not positive or a focal length is not positive.

    Example:
        >>> intrinsics_layer(2, 3, 1.0, 2.0, 1.0, 0.5)[:, 0, 0].tolist()
        [-0.5, 0.0]
    """
    if height <= 0 or width <= 0:
        raise ValueError(f"intrinsics_layer: size must be positive, got {height}x{width}")
    if not (fx > 0 and fy > 0):
        raise ValueError(f"intrinsics_layer: focal lengths must be positive, got fx={fx}, fy={fy}")
    intr = torch.tensor([[fx, fy, cx, cy]], dtype=dtype, device=device)
    return intrinsics_layers(intr, height, width)[0]


def intrinsics_layers(intrinsics: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Batched :func:`intrinsics_layer` for per-sample intrinsics.

    Args:
        intrinsics: ``(B, 4)`` ``[fx, fy, cx, cy]`` in pixels at the ``height x width`` resolution.
        height: layer height ``H``.
        width: layer width ``W``.

    Returns:
        ``(B, 2, H, W)`` layers with the dtype and device of ``intrinsics``.

    Raises:
        ShapeError: if ``intrinsics`` is not ``(B, 4)``.
    """
    check_shape(intrinsics, "B 4", "intrinsics")
    if height <= 0 or width <= 0:
        raise ValueError(f"intrinsics_layers: size must be positive, got {height}x{width}")
    fx, fy, cx, cy = (intrinsics[:, i, None, None] for i in range(4))
    u = torch.arange(width, device=intrinsics.device, dtype=intrinsics.dtype).view(1, 1, width)
    v = torch.arange(height, device=intrinsics.device, dtype=intrinsics.dtype).view(1, height, 1)
    lx = ((u - cx + 0.5) / fx).expand(-1, height, -1)
    ly = ((v - cy + 0.5) / fy).expand(-1, -1, width)
    return torch.stack((lx, ly), dim=1)


def resize_crop_downscale(
    x: torch.Tensor,
    *,
    flow_channels: int = 0,
    crop_hw: Sequence[int] = TARTANVO_CROP_HW,
    downscale: int = TARTANVO_DOWNSCALE,
) -> torch.Tensor:
    """Apply TartanVO's ``CropCenter`` then ``DownscaleFlow`` to a ``(B, C, H, W)`` tensor.

    The first ``flow_channels`` channels (0 or 2) are treated as a flow field ``(dx, dy)`` in pixels:
    when the crop step has to up-scale the input, their values are multiplied by the resize factors
    ``(w / W, h / H)`` (our extension, see the module docstring). The 1/``downscale`` step never
    rescales values (faithful to ``DownscaleFlow``).

    Args:
        x: ``(B, C, H, W)`` float tensor.
        flow_channels: number of leading flow channels, 0 or 2.
        crop_hw: crop size; TartanVO uses (448, 640).
        downscale: integer downscale factor; TartanVO uses 4. Must divide the crop size.

    Returns:
        ``(B, C, crop_h / downscale, crop_w / downscale)`` tensor.

    Raises:
        ShapeError: if ``x`` is not 4-D.
        ValueError: for a bad ``flow_channels`` or ``downscale``.
    """
    check_shape(x, "B C H W", "x")
    if flow_channels not in (0, 2) or flow_channels > x.shape[1]:
        raise ValueError(f"flow_channels must be 0 or 2 (<= channels {x.shape[1]}), got {flow_channels}")
    th, tw = int(crop_hw[0]), int(crop_hw[1])
    if downscale < 1 or th % downscale or tw % downscale:
        raise ValueError(f"downscale {downscale} must be >= 1 and divide the crop size {th}x{tw}")
    height, width = x.shape[-2:]
    plan = crop_plan(height, width, (th, tw))
    (h, w), (y1, x1) = plan
    if (h, w) != (height, width):
        x = F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False, antialias=False)
        if flow_channels:
            factors = torch.tensor([w / width, h / height], dtype=x.dtype, device=x.device).view(1, 2, 1, 1)
            x = torch.cat((x[:, :2] * factors, x[:, 2:]), dim=1)
    x = x[:, :, y1 : y1 + th, x1 : x1 + tw]
    if downscale != 1:
        x = F.interpolate(
            x, size=(th // downscale, tw // downscale), mode="bilinear", align_corners=False, antialias=False
        )
    return x


def pose_input_intrinsics(
    intrinsics: torch.Tensor,
    height: int,
    width: int,
    *,
    crop_hw: Sequence[int] = TARTANVO_CROP_HW,
    downscale: int = TARTANVO_DOWNSCALE,
) -> torch.Tensor:
    """Effective intrinsics of the pose-network input (112x160) for an ``height x width`` source.

    With TartanVO's ``+0.5`` convention, resizing by ``s`` maps ``(f, c)`` to ``(s f, s c)``, cropping
    subtracts the offsets from ``c``, and the 1/4 downscale divides both by 4. The carried intrinsics
    layer of :func:`prepare_pose_input` equals ``intrinsics_layers(result, 112, 160)``.

    Args:
        intrinsics: ``(B, 4)`` ``[fx, fy, cx, cy]`` in pixels at ``height x width``.
        height: source height.
        width: source width.
        crop_hw: crop size.
        downscale: downscale factor.

    Returns:
        ``(B, 4)`` intrinsics at ``crop_hw / downscale`` (dtype/device of ``intrinsics``).
    """
    check_shape(intrinsics, "B 4", "intrinsics")
    (h, w), (y1, x1) = crop_plan(height, width, crop_hw)
    sx, sy = w / width, h / height
    fx, fy, cx, cy = intrinsics.unbind(dim=1)
    out = torch.stack((fx * sx, fy * sy, cx * sx - x1, cy * sy - y1), dim=1)
    return out / downscale


def prepare_pose_input(
    flow: torch.Tensor,
    intrinsics: torch.Tensor,
    *,
    flow_norm: float = FLOW_NORM,
) -> torch.Tensor:
    """Build TartanVO's pose-network input from a dense flow and the camera intrinsics.

    Builds the intrinsics layer at the flow's resolution, stacks it with the flow, applies
    :func:`resize_crop_downscale` (TartanVO's CropCenter((448, 640)) + DownscaleFlow(4)) and divides the
    flow channels by ``flow_norm``. See the module docstring for what is faithful and what is ours.

    Args:
        flow: ``(B, 2, H, W)`` forward flow in pixels at the input resolution (channel 0 = x).
        intrinsics: ``(B, 4)`` ``[fx, fy, cx, cy]`` in pixels at the same ``H x W`` resolution.
        flow_norm: divisor of the flow (TartanVO: 20).

    Returns:
        ``(B, 4, 112, 160)`` ``[flow_x / 20, flow_y / 20, layer_x, layer_y]`` with the flow's dtype.

    Raises:
        ShapeError: if ``flow`` is not ``(B, 2, H, W)``, ``intrinsics`` not ``(B, 4)`` or the batch
            sizes differ.
        ValueError: if ``flow_norm`` is not positive.

    Example:
        >>> flow = torch.zeros(1, 2, 480, 640)
        >>> K = torch.tensor([[320.0, 320.0, 320.0, 240.0]])
        >>> prepare_pose_input(flow, K).shape
        torch.Size([1, 4, 112, 160])
    """
    check_shape(flow, "B 2 H W", "flow")
    check_shape(intrinsics, "B 4", "intrinsics")
    if intrinsics.shape[0] != flow.shape[0]:
        raise ShapeError(f"intrinsics: batch size {intrinsics.shape[0]} != flow batch size {flow.shape[0]}")
    if not flow_norm > 0:
        raise ValueError(f"flow_norm must be positive, got {flow_norm}")
    height, width = flow.shape[-2:]
    layer = intrinsics_layers(intrinsics.to(dtype=flow.dtype, device=flow.device), height, width)
    x = resize_crop_downscale(torch.cat((flow, layer), dim=1), flow_channels=2)
    expected = TARTANVO_INPUT_HW
    if tuple(x.shape[-2:]) != expected:  # cannot happen with the official constants; guards edits
        raise ShapeError(f"prepared input has size {tuple(x.shape[-2:])}, expected {expected}")
    return torch.cat((x[:, :2] / flow_norm, x[:, 2:]), dim=1)
