"""Optical-flow metrics (functional): AEE, N-px accuracy / outliers, angular error, MVSEC outliers.

Every function takes ``pred`` and ``gt`` flows ``(B, 2, H, W)`` in pixels (channel 0 = x), an optional
validity mask ``valid`` ``(B, H, W)`` (the ground truth's; all pixels when ``None``) and an optional
``event_mask`` ``(B, H, W)`` (pixels with at least one event in the window). The evaluated pixel set is
``valid & event_mask``. Which set a benchmark uses is part of its protocol:

- DSEC (E-RAFT et al.): all GT-valid pixels, no event mask.
- MVSEC (EV-FlowNet / ``event_flow``): pixels with events *and* non-zero GT flow; see
  :func:`mvsec_valid_mask`.

Values are pooled over all evaluated pixels of the batch (sum / count), never a mean of per-sample
means, except ``end_point_error(..., reduction="samples")``, MVSEC's per-sample AEE. An empty pixel set
gives NaN. Definitions: ``docs/metrics.md`` §8.
"""

from __future__ import annotations

from typing import Literal

import torch

from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError

__all__ = [
    "angular_error",
    "angular_error_map",
    "end_point_error",
    "endpoint_error_map",
    "flow_pixel_mask",
    "mvsec_outlier_percentage",
    "mvsec_valid_mask",
    "n_pixel_accuracy",
    "outlier_percentage",
]


def _norm_dim1(x: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over dim 1 of ``(B, C, H, W)``.

    ``torch.linalg.vector_norm(x, dim=1)`` is ~40x slower than an elementwise formula on CPU for
    strided reductions, but its gradient is 0 (not NaN) at 0; use it only when a gradient is needed.
    """
    if x.requires_grad:
        return torch.linalg.vector_norm(x, dim=1)
    if x.shape[1] == 2:
        return torch.hypot(x[:, 0], x[:, 1])
    return (x * x).sum(dim=1).sqrt()


def endpoint_error_map(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Per-pixel end-point error ``|f_pred - f_gt|_2``, ``(B, H, W)`` in pixels.

    Raises:
        ShapeError: unless both are ``(B, 2, H, W)`` of one shape.
    """
    check_shape(pred, "B 2 H W", "pred")
    check_shape(gt, "B 2 H W", "gt")
    if pred.shape != gt.shape:
        raise ShapeError(
            f"pred and gt must have the same shape, got {tuple(pred.shape)} and {tuple(gt.shape)}"
        )
    return _norm_dim1(pred - gt.to(pred.dtype))


def flow_pixel_mask(
    gt: torch.Tensor, valid: torch.Tensor | None = None, event_mask: torch.Tensor | None = None
) -> torch.Tensor:
    """The evaluated pixel set ``valid & event_mask`` as a ``(B, H, W)`` bool tensor on ``gt``'s device.

    Masks may be bool or numeric (non-zero = kept).

    Raises:
        ShapeError: if a mask is not ``(B, H, W)`` matching ``gt`` ``(B, 2, H, W)``.
    """
    B, _, H, W = gt.shape
    mask: torch.Tensor | None = None
    for name, m in (("valid", valid), ("event_mask", event_mask)):
        if m is None:
            continue
        check_shape(m, "B H W", name)
        if tuple(m.shape) != (B, H, W):
            raise ShapeError(
                f"{name}: expected shape {(B, H, W)} to match gt {tuple(gt.shape)}, got {tuple(m.shape)}"
            )
        mb = m.to(gt.device) if m.dtype == torch.bool else m.to(gt.device) != 0
        mask = mb if mask is None else mask & mb
    return torch.ones(B, H, W, dtype=torch.bool, device=gt.device) if mask is None else mask


def mvsec_valid_mask(
    gt: torch.Tensor, valid: torch.Tensor | None = None, event_mask: torch.Tensor | None = None
) -> torch.Tensor:
    """MVSEC's evaluated pixels: ``valid & event_mask & (gt != (0, 0))``, ``(B, H, W)`` bool.

    EV-FlowNet / ``event_flow`` treat zero ground-truth flow as missing and evaluate only where events
    occurred in the input window; pass that window's ``event_mask``.
    """
    return flow_pixel_mask(gt, valid, event_mask) & (gt != 0).any(dim=1)


def _pixels(pred, gt, valid, event_mask):
    epe = endpoint_error_map(pred, gt)
    return epe, flow_pixel_mask(gt, valid, event_mask)


def end_point_error(
    pred: torch.Tensor,
    gt: torch.Tensor,
    valid: torch.Tensor | None = None,
    event_mask: torch.Tensor | None = None,
    reduction: Literal["pixels", "samples"] = "pixels",
) -> torch.Tensor:
    """Average end-point error (AEE), pixels.

    ``reduction="pixels"``: mean EPE over all evaluated pixels of the batch (DSEC). ``"samples"``: the
    mean over samples of each sample's mean EPE (MVSEC / ``event_flow``); samples without evaluated
    pixels are skipped. Differentiable in ``pred``.

    Args:
        pred: ``(B, 2, H, W)`` predicted flow, px.
        gt: ``(B, 2, H, W)`` ground-truth flow, px (same window).
        valid: ``(B, H, W)`` GT validity; ``None`` = all pixels.
        event_mask: ``(B, H, W)`` pixels with events; ``None`` = not restricted.
        reduction: ``"pixels"`` or ``"samples"``.

    Returns:
        Scalar tensor (pred's dtype); NaN when no pixel is evaluated.

    Example:
        >>> pred = torch.zeros(1, 2, 2, 2); gt = torch.zeros(1, 2, 2, 2); gt[0, 0] = 3.0; gt[0, 1] = 4.0
        >>> float(end_point_error(pred, gt))
        5.0
    """
    epe, mask = _pixels(pred, gt, valid, event_mask)
    m = mask.to(epe.dtype)
    if reduction == "pixels":
        return (epe * m).sum() / m.sum()
    if reduction == "samples":
        n = m.flatten(1).sum(dim=1)
        per = (epe * m).flatten(1).sum(dim=1) / n.clamp_min(1)
        has = n > 0
        return (per * has).sum() / has.sum()
    raise ValueError(f"reduction must be 'pixels' or 'samples', got {reduction!r}")


def n_pixel_accuracy(
    pred: torch.Tensor,
    gt: torch.Tensor,
    valid: torch.Tensor | None = None,
    n: float = 1.0,
    event_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Fraction of evaluated pixels with EPE strictly below ``n`` px (higher is better).

    The seed's "1px/3px/5px" accuracies. Note ``n_pixel_accuracy = 1 - outlier_percentage / 100``
    except for pixels with EPE exactly ``n``.

    Returns:
        Scalar tensor in ``[0, 1]``; NaN when no pixel is evaluated.
    """
    epe, mask = _pixels(pred, gt, valid, event_mask)
    return ((epe < n) & mask).sum().to(epe.dtype) / mask.sum().to(epe.dtype)


def outlier_percentage(
    pred: torch.Tensor,
    gt: torch.Tensor,
    valid: torch.Tensor | None = None,
    threshold: float = 3.0,
    event_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """DSEC's nPE: percentage of evaluated pixels with EPE strictly above ``threshold`` px (lower is better).

    Returns:
        Scalar tensor in ``[0, 100]``; NaN when no pixel is evaluated.
    """
    epe, mask = _pixels(pred, gt, valid, event_mask)
    return 100.0 * ((epe > threshold) & mask).sum().to(epe.dtype) / mask.sum().to(epe.dtype)


def mvsec_outlier_percentage(
    pred: torch.Tensor,
    gt: torch.Tensor,
    valid: torch.Tensor | None = None,
    event_mask: torch.Tensor | None = None,
    exclude_zero_gt: bool = True,
) -> torch.Tensor:
    """MVSEC / KITTI-Fl outliers: percent of evaluated pixels with EPE > 3 px AND EPE > 5% of ``|gt|``.

    Uses the ground-truth magnitude (KITTI's Fl definition). ``event_flow`` uses the predicted
    magnitude and divides a batch-wide sum by a per-sample count; we do neither. With
    ``exclude_zero_gt`` the pixel set is :func:`mvsec_valid_mask` (zero GT flow is treated as missing),
    otherwise ``valid & event_mask``.

    Returns:
        Scalar tensor in ``[0, 100]``; NaN when no pixel is evaluated.
    """
    epe = endpoint_error_map(pred, gt)
    if exclude_zero_gt:
        mask = mvsec_valid_mask(gt, valid, event_mask)
    else:
        mask = flow_pixel_mask(gt, valid, event_mask)
    mag = _norm_dim1(gt.to(epe.dtype))
    out = (epe > 3.0) & (epe > 0.05 * mag) & mask
    return 100.0 * out.sum().to(epe.dtype) / mask.sum().to(epe.dtype)


def angular_error_map(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Per-pixel angle between ``(u, v, 1)`` and ``(u_gt, v_gt, 1)`` in degrees, ``(B, H, W)``.

    Computed as ``atan2(|a x b|, a . b)``, which equals the Middlebury
    ``arccos((1 + u u_gt + v v_gt) / sqrt((1 + u^2 + v^2)(1 + u_gt^2 + v_gt^2)))`` but stays accurate
    (and differentiable) for small angles.
    """
    endpoint_error_map(pred, gt)  # shape checks
    g = gt.to(pred.dtype)
    u, v, ug, vg = pred[:, 0], pred[:, 1], g[:, 0], g[:, 1]
    # a = (u, v, 1), b = (ug, vg, 1): a x b = (v - vg, ug - u, u vg - v ug)
    cross = torch.stack((v - vg, ug - u, u * vg - v * ug), dim=1)
    dot = 1.0 + u * ug + v * vg
    return torch.rad2deg(torch.atan2(_norm_dim1(cross), dot))


def angular_error(
    pred: torch.Tensor,
    gt: torch.Tensor,
    valid: torch.Tensor | None = None,
    event_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Mean angular error (AE) in degrees over the evaluated pixels (Middlebury / DSEC definition).

    Returns:
        Scalar tensor; NaN when no pixel is evaluated.
    """
    ae = angular_error_map(pred, gt)
    mask = flow_pixel_mask(gt, valid, event_mask).to(ae.dtype)
    return (ae * mask).sum() / mask.sum()
