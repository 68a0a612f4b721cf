"""TartanVO's up-to-scale pose loss.

TartanVO (Wang et al., CoRL 2020, arXiv:2011.00359, Sec. "up-to-scale loss") trains the pose network
with a translation term that compares only directions, so that the scale ambiguity of monocular
motion does not enter the loss::

    L_p = || t_hat / max(||t_hat||, eps) - t / max(||t||, eps) ||_2 + || r_hat - r ||_2

with ``eps = 1e-6`` (paper). The training code is not released, so the following choices are ours and
documented here: both norms are plain (not squared) L2 norms per sample, the two terms are combined
with weights ``trans_weight`` and ``rot_weight`` (default 1, the paper's sum), and the per-sample loss
is averaged over the batch (``reduction="mean"``). TartanVO regresses ``pose_std``-normalised outputs,
so the natural inputs are ``pred = raw`` and ``gt = normalize_motion(gt_motion)``
(:func:`evo_toolkit.pose.normalize_motion`); the translation direction does not depend on the
(isotropic) translation ``pose_std``, the rotation term is then measured in units of 0.013 rad.
The paper adds a flow loss (``L = lambda * L_f + L_p``) for end-to-end training; that belongs to the
training module, not here.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError

__all__ = ["UpToScaleLoss", "up_to_scale_loss", "up_to_scale_loss_terms"]

Reduction = Literal["mean", "sum", "none"]


def up_to_scale_loss_terms(
    pred: torch.Tensor, gt: torch.Tensor, *, eps: float = 1e-6
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-sample translation-direction and rotation terms of the up-to-scale loss.

    Args:
        pred: ``(B, 6)`` predicted ``[t, r]`` (any consistent scaling, e.g. the raw network output).
        gt: ``(B, 6)`` target ``[t, r]`` in the same units and frame.
        eps: lower bound of the translation norms (paper: 1e-6).

    Returns:
        ``(trans, rot)``, each ``(B,)``: ``||t_hat/max(||t_hat||,eps) - t/max(||t||,eps)||`` and
        ``||r_hat - r||``.

    Raises:
        ShapeError: if the inputs are not ``(B, 6)`` or their shapes differ.
    """
    check_shape(pred, "B 6", "pred")
    check_shape(gt, "B 6", "gt")
    if pred.shape != gt.shape:
        raise ShapeError(f"pred {tuple(pred.shape)} and gt {tuple(gt.shape)} must have the same shape")
    if not eps > 0:
        raise ValueError(f"eps must be positive, got {eps}")
    t_hat, t = pred[:, :3], gt[:, :3]
    d_hat = t_hat / torch.linalg.vector_norm(t_hat, dim=1, keepdim=True).clamp_min(eps)
    d = t / torch.linalg.vector_norm(t, dim=1, keepdim=True).clamp_min(eps)
    trans = torch.linalg.vector_norm(d_hat - d, dim=1)
    rot = torch.linalg.vector_norm(pred[:, 3:] - gt[:, 3:], dim=1)
    return trans, rot


def up_to_scale_loss(
    pred: torch.Tensor,
    gt: torch.Tensor,
    *,
    trans_weight: float = 1.0,
    rot_weight: float = 1.0,
    eps: float = 1e-6,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    """TartanVO's up-to-scale loss ``trans_weight * L_t + rot_weight * L_r`` (see the module docstring).

    Args:
        pred: ``(B, 6)`` predicted motion ``[t, r]``.
        gt: ``(B, 6)`` target motion, same units and frame.
        trans_weight: weight of the translation-direction term.
        rot_weight: weight of the rotation term.
        eps: lower bound of the translation norms.
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"`` (per-sample ``(B,)``).

    Returns:
        Scalar loss, or ``(B,)`` for ``reduction="none"``.

    Raises:
        ShapeError: for bad shapes.
        ValueError: for an unknown reduction.

    Example:
        >>> gt = torch.tensor([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
        >>> up_to_scale_loss(2.0 * gt, gt).item()  # same direction, other scale: zero loss
        0.0
    """
    if reduction not in ("mean", "sum", "none"):
        raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
    trans, rot = up_to_scale_loss_terms(pred, gt, eps=eps)
    loss = trans_weight * trans + rot_weight * rot
    if reduction == "mean":
        return loss.mean()
    if reduction == "sum":
        return loss.sum()
    return loss


class UpToScaleLoss(nn.Module):
    """Module form of :func:`up_to_scale_loss`.

    Args:
        trans_weight: weight of the translation-direction term.
        rot_weight: weight of the rotation term.
        eps: lower bound of the translation norms (paper: 1e-6).
        reduction: ``"mean"``, ``"sum"`` or ``"none"``.

    Shape:
        - pred: :math:`(B, 6)`
        - gt: :math:`(B, 6)`
        - Output: scalar, or :math:`(B,)` for ``reduction="none"``.
    """

    def __init__(
        self,
        trans_weight: float = 1.0,
        rot_weight: float = 1.0,
        eps: float = 1e-6,
        reduction: Reduction = "mean",
    ) -> None:
        super().__init__()
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        if not eps > 0:
            raise ValueError(f"eps must be positive, got {eps}")
        self.trans_weight = float(trans_weight)
        self.rot_weight = float(rot_weight)
        self.eps = float(eps)
        self.reduction: Reduction = reduction

    def forward(self, pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
        """Compute the loss (see :func:`up_to_scale_loss`)."""
        return up_to_scale_loss(
            pred,
            gt,
            trans_weight=self.trans_weight,
            rot_weight=self.rot_weight,
            eps=self.eps,
            reduction=self.reduction,
        )

    def extra_repr(self) -> str:
        """Summarise the configuration."""
        return (
            f"trans_weight={self.trans_weight}, rot_weight={self.rot_weight}, eps={self.eps}, "
            f"reduction={self.reduction!r}"
        )
