"""Supervised flow losses: RAFT's sequence loss and a multi-scale loss for EV-FlowNet.

``sequence_loss`` is the loss of Teed & Deng (RAFT, ECCV 2020, Eq. 7), which E-RAFT's authors report
using for training (their repository has no training code). ``MultiScaleFlowLoss`` is our supervised
choice for EV-FlowNet: the ``event_flow`` code base trains EV-FlowNet only self-supervised (contrast
maximisation / event warping), so there is no reference supervised loss to reproduce.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError

__all__ = [
    "MultiScaleFlowLoss",
    "SequenceLoss",
    "downsample_flow_gt",
    "multiscale_flow_loss",
    "sequence_loss",
]

Reduction = Literal["raft", "valid"]


def _check_gt(flow_gt: torch.Tensor, valid: torch.Tensor) -> None:
    check_shape(flow_gt, "B 2 H W", "flow_gt")
    b, _, h, w = flow_gt.shape
    if tuple(valid.shape) != (b, h, w):
        raise ShapeError(f"valid: expected shape {(b, h, w)} (B, H, W of flow_gt), got {tuple(valid.shape)}")


def _valid_mask(flow_gt: torch.Tensor, valid: torch.Tensor, max_flow_px: float | None) -> torch.Tensor:
    """Bool (B, H, W): valid (bool, or float >= 0.5 as RAFT) and |gt| < max_flow_px."""
    mask = valid if valid.dtype == torch.bool else valid >= 0.5
    if max_flow_px is not None:
        mask = mask & (torch.linalg.vector_norm(flow_gt, dim=1) < max_flow_px)
    return mask


def sequence_loss(
    predictions: Sequence[torch.Tensor],
    flow_gt: torch.Tensor,
    valid: torch.Tensor,
    gamma: float = 0.8,
    max_flow_px: float | None = 400.0,
    reduction: Reduction = "raft",
) -> torch.Tensor:
    r"""Exponentially weighted L1 loss over the iterations of an iterative flow network (RAFT).

    :math:`L = \sum_{i=1}^{N} \gamma^{N-i}\, \mathrm{mean}(m \cdot |f_i - f_{gt}|)`, where the mask m keeps
    pixels that are valid and whose GT magnitude is below ``max_flow_px``.

    With ``reduction="raft"`` (default) the mean runs over **all** B·2·H·W elements, masked ones counting
    as zero, exactly as RAFT's ``(valid[:, None] * i_loss).mean()``: the loss therefore shrinks with the
    fraction of valid pixels. ``reduction="valid"`` divides by the number of valid elements (2 per valid
    pixel) instead, a per-valid-pixel mean (0 when no pixel is valid).

    Args:
        predictions: N flows (B, 2, H, W) in pixels, oldest first (the last gets weight 1).
        flow_gt: (B, 2, H, W) ground-truth flow in pixels.
        valid: (B, H, W) bool, or float where >= 0.5 means valid.
        gamma: per-iteration decay (0.8 in RAFT / E-RAFT).
        max_flow_px: GT magnitudes at or above this are ignored (RAFT: 400); ``None`` keeps all.
        reduction: ``"raft"`` or ``"valid"``, see above.

    Returns:
        Scalar loss tensor (dtype of the predictions).

    Raises:
        ShapeError: if shapes disagree. ValueError: on an empty list or bad options.

    Example:
        >>> gt = torch.zeros(1, 2, 4, 4); ok = torch.ones(1, 4, 4, dtype=torch.bool)
        >>> float(sequence_loss([gt + 1.0, gt + 0.5], gt, ok, gamma=0.5))
        1.0
    """
    if len(predictions) == 0:
        raise ValueError("predictions must contain at least one flow")
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma}")
    if reduction not in ("raft", "valid"):
        raise ValueError(f"reduction must be 'raft' or 'valid', got {reduction!r}")
    _check_gt(flow_gt, valid)
    mask = _valid_mask(flow_gt, valid, max_flow_px).unsqueeze(1)
    n = len(predictions)
    total = flow_gt.new_zeros(())
    denom = float(mask.sum()) * 2.0 if reduction == "valid" else None
    for i, pred in enumerate(predictions):
        if pred.shape != flow_gt.shape:
            raise ShapeError(
                f"predictions[{i}]: expected shape {tuple(flow_gt.shape)}, got {tuple(pred.shape)}"
            )
        masked = mask * (pred - flow_gt).abs()
        if denom is None:
            term = masked.mean()
        else:
            term = masked.sum() / max(denom, 1.0)
        total = total + gamma ** (n - i - 1) * term
    return total


class SequenceLoss(nn.Module):
    """Module form of :func:`sequence_loss` (configurable from YAML).

    Args:
        gamma: per-iteration decay.
        max_flow_px: GT magnitude cut-off in pixels (``None``: no cut-off).
        reduction: ``"raft"`` (mean over all elements, RAFT) or ``"valid"`` (mean over valid elements).

    Shape:
        - predictions: list of :math:`(B, 2, H, W)`; flow_gt: :math:`(B, 2, H, W)`; valid: :math:`(B, H, W)`
        - Output: scalar
    """

    def __init__(
        self,
        gamma: float = 0.8,
        max_flow_px: float | None = 400.0,
        reduction: Literal["raft", "valid"] = "raft",
    ) -> None:
        super().__init__()
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {gamma}")
        if reduction not in ("raft", "valid"):
            raise ValueError(f"reduction must be 'raft' or 'valid', got {reduction!r}")
        self.gamma = float(gamma)
        self.max_flow_px = None if max_flow_px is None else float(max_flow_px)
        self.reduction: Reduction = reduction

    def forward(
        self, predictions: Sequence[torch.Tensor], flow_gt: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        """See :func:`sequence_loss`."""
        return sequence_loss(predictions, flow_gt, valid, self.gamma, self.max_flow_px, self.reduction)

    def extra_repr(self) -> str:
        """Summarise the configuration."""
        return f"gamma={self.gamma}, max_flow_px={self.max_flow_px}, reduction={self.reduction!r}"


def downsample_flow_gt(
    flow_gt: torch.Tensor, valid: torch.Tensor, factor: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Average valid GT vectors over ``factor x factor`` blocks.

    The flow stays in **full-resolution pixels** (it is not divided by ``factor``), matching EV-FlowNet's
    coarse predictions, which the reference upsamples without rescaling. A block is valid if it holds at
    least one valid pixel.

    Args:
        flow_gt: (B, 2, H, W) flow in pixels, H and W divisible by ``factor``.
        valid: (B, H, W) bool.
        factor: block size (1 returns the inputs).

    Returns:
        ``(flow (B, 2, H/f, W/f), valid (B, H/f, W/f) bool)``.
    """
    if factor == 1:
        return flow_gt, valid
    h, w = flow_gt.shape[-2:]
    if factor < 1 or h % factor or w % factor:
        raise ShapeError(f"flow_gt {h}x{w} cannot be downsampled by {factor} (must divide H and W)")
    weight = valid.unsqueeze(1).to(flow_gt.dtype)
    summed = F.avg_pool2d(flow_gt * weight, factor) * factor**2
    count = F.avg_pool2d(weight, factor) * factor**2
    down = summed / count.clamp_min(1.0)
    return down, count.squeeze(1) > 0


def _penalty(diff: torch.Tensor, kind: str, eps: float, alpha: float) -> torch.Tensor:
    if kind == "l1":
        return diff.abs().sum(dim=1)
    return ((diff * diff + eps * eps) ** alpha).sum(dim=1)


def multiscale_flow_loss(
    predictions: Sequence[torch.Tensor],
    flow_gt: torch.Tensor,
    valid: torch.Tensor,
    weights: Sequence[float] | None = None,
    penalty: Literal["l1", "charbonnier"] = "charbonnier",
    eps: float = 1e-3,
    alpha: float = 0.45,
    max_flow_px: float | None = None,
) -> torch.Tensor:
    r"""Supervised multi-scale flow loss for EV-FlowNet-style outputs (our choice, see module docstring).

    For each prediction at scale s (its resolution divided into the GT's), the GT is downsampled with
    :func:`downsample_flow_gt` (valid-masked block mean, full-resolution pixel units); predictions already
    at GT resolution (``upsample_outputs=True``) are compared to the full GT. The per-pixel penalty,
    summed over the two components, is L1 or the generalised Charbonnier
    :math:`\rho(d) = (d^2 + \epsilon^2)^\alpha` (EV-FlowNet's robust penalty, α = 0.45), averaged over
    valid pixels of that scale, then combined as :math:`\sum_s w_s L_s`.

    Args:
        predictions: list of (B, 2, h_s, w_s) flows in pixels, any order.
        flow_gt: (B, 2, H, W) flow in pixels.
        valid: (B, H, W) bool (or float >= 0.5).
        weights: one weight per prediction (default: all 1).
        penalty: ``"l1"`` or ``"charbonnier"``.
        eps: Charbonnier ε (px).
        alpha: Charbonnier exponent.
        max_flow_px: optional GT magnitude cut-off.

    Returns:
        Scalar loss.
    """
    if len(predictions) == 0:
        raise ValueError("predictions must contain at least one flow")
    if penalty not in ("l1", "charbonnier"):
        raise ValueError(f"penalty must be 'l1' or 'charbonnier', got {penalty!r}")
    weights = [1.0] * len(predictions) if weights is None else [float(x) for x in weights]
    if len(weights) != len(predictions):
        raise ValueError(f"got {len(weights)} weights for {len(predictions)} predictions")
    _check_gt(flow_gt, valid)
    mask = _valid_mask(flow_gt, valid, max_flow_px)
    h, w = flow_gt.shape[-2:]
    total = flow_gt.new_zeros(())
    for i, (pred, wgt) in enumerate(zip(predictions, weights)):
        check_shape(pred, "B 2 H W", f"predictions[{i}]")
        ph, pw = pred.shape[-2:]
        if pred.shape[0] != flow_gt.shape[0] or h % ph or w % pw or h // ph != w // pw:
            raise ShapeError(
                f"predictions[{i}] {tuple(pred.shape)} is not an integer downscaling "
                f"of flow_gt {tuple(flow_gt.shape)}"
            )
        gt_s, ok_s = downsample_flow_gt(flow_gt, mask, h // ph)
        per_px = _penalty(pred - gt_s, penalty, eps, alpha)
        ok_f = ok_s.to(per_px.dtype)
        total = total + wgt * (per_px * ok_f).sum() / ok_f.sum().clamp_min(1.0)
    return total


class MultiScaleFlowLoss(nn.Module):
    """Module form of :func:`multiscale_flow_loss`.

    Args:
        weights: per-prediction weights (``None``: all 1).
        penalty: ``"l1"`` or ``"charbonnier"``.
        eps: Charbonnier ε in pixels.
        alpha: Charbonnier exponent.
        max_flow_px: optional GT magnitude cut-off.

    Shape:
        - predictions: list of :math:`(B, 2, H/s, W/s)`; flow_gt :math:`(B, 2, H, W)`; valid :math:`(B, H, W)`
        - Output: scalar
    """

    def __init__(
        self,
        weights: Sequence[float] | None = None,
        penalty: Literal["l1", "charbonnier"] = "charbonnier",
        eps: float = 1e-3,
        alpha: float = 0.45,
        max_flow_px: float | None = None,
    ) -> None:
        super().__init__()
        if penalty not in ("l1", "charbonnier"):
            raise ValueError(f"penalty must be 'l1' or 'charbonnier', got {penalty!r}")
        self.weights = None if weights is None else [float(x) for x in weights]
        self.penalty: Literal["l1", "charbonnier"] = penalty
        self.eps = float(eps)
        self.alpha = float(alpha)
        self.max_flow_px = max_flow_px

    def forward(
        self, predictions: Sequence[torch.Tensor], flow_gt: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        """See :func:`multiscale_flow_loss`."""
        return multiscale_flow_loss(
            predictions, flow_gt, valid, self.weights, self.penalty, self.eps, self.alpha, self.max_flow_px
        )

    def extra_repr(self) -> str:
        """Summarise the configuration."""
        return f"weights={self.weights}, penalty={self.penalty!r}, eps={self.eps}, alpha={self.alpha}"
