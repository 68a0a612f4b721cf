"""Optical-flow metrics as torchmetrics classes (DDP-safe sum and count states).

Each class pools over all evaluated pixels of every ``update`` (``sum / count``, reduced with
``dist_reduce_fx="sum"``), so splitting the data into batches or across processes gives the same value
as one pass; never a mean of batch means. With ``reduction="samples"`` (MVSEC / ``event_flow``'s
convention) every class averages per-sample values instead, skipping samples without evaluated
pixels; the states are still sums and counts, so batches and processes still do not matter. The
functional twins in :mod:`evo_toolkit.metrics.functional.flow` hold the definitions and the pixel-set rules.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import torch
from torchmetrics import Metric

from evo_toolkit.metrics.functional.flow import (
    _norm_dim1,
    angular_error_map,
    endpoint_error_map,
    flow_pixel_mask,
    mvsec_valid_mask,
)

__all__ = ["AngularError", "EndPointError", "FlowOutlierPercentage", "MVSECOutlier", "NPixelAccuracy"]

_Mask = torch.Tensor | None


def _fmt(t: float) -> str:
    return f"{float(t):g}"


def _check_thresholds(thresholds: Sequence[float], name: str) -> tuple[float, ...]:
    ts = tuple(float(t) for t in thresholds)
    if not ts or any(not t > 0 for t in ts):
        raise ValueError(f"{name} must be a non-empty sequence of positive thresholds (px), got {thresholds}")
    return ts


class _FlowMetric(Metric):
    """Sum and count states; ``update`` checks nothing itself and hands the batch to :meth:`_add`.

    :meth:`_add` gives per-sample sums ``(B,)`` or ``(B, K)`` and evaluated-pixel counts ``(B,)`` to
    :meth:`_accumulate`, which pools them (``reduction="pixels"``) or averages per-sample values
    (``"samples"``). ``compute()`` is ``_scale * total / count`` (NaN before any evaluated pixel).
    """

    is_differentiable = False
    full_state_update = False
    _scale: float = 1.0

    def __init__(self, reduction: Literal["pixels", "samples"] = "pixels", **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if reduction not in ("pixels", "samples"):
            raise ValueError(f"reduction must be 'pixels' or 'samples', got {reduction!r}")
        self.reduction = reduction

    def _accumulate(self, sums: torch.Tensor, n: torch.Tensor) -> None:
        """Add per-sample ``sums`` ``(B,)``/``(B, K)`` over ``n`` ``(B,)`` evaluated pixels each."""
        sums = sums.to(torch.float64)
        if self.reduction == "pixels":
            self.total += sums.sum(dim=0)
            self.count += n.sum()
        else:
            keep = n > 0
            per = sums[keep] / (n[keep].to(torch.float64).reshape(-1, *([1] * (sums.ndim - 1))))
            self.total += per.sum(dim=0)
            self.count += keep.sum()

    def _sum_count_states(self, size: int | None = None) -> None:
        shape = () if size is None else (size,)
        self.add_state("total", default=torch.zeros(shape, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros((), dtype=torch.int64), dist_reduce_fx="sum")

    def update(
        self,
        pred: torch.Tensor,
        gt: torch.Tensor,
        valid: torch.Tensor | None = None,
        event_mask: torch.Tensor | None = None,
    ) -> None:
        """Add a batch: flows ``(B, 2, H, W)`` px, masks ``(B, H, W)`` (``None``: all pixels)."""
        self._add(pred.detach(), gt, valid, event_mask)

    def _add(self, pred: torch.Tensor, gt: torch.Tensor, valid: _Mask, event_mask: _Mask) -> None:
        raise NotImplementedError

    def compute(self) -> torch.Tensor:
        """The pooled value (see the class)."""
        return self._scale * self.total / self.count


class EndPointError(_FlowMetric):
    """Average end-point error (AEE), pixels; twin of :func:`~evo_toolkit.metrics.functional.end_point_error`.

    ``update(pred, gt, valid=None, event_mask=None)`` with flows ``(B, 2, H, W)`` and masks
    ``(B, H, W)``; ``compute()`` returns a float64 scalar (NaN before any evaluated pixel).

    Args:
        reduction: ``"pixels"`` pools all evaluated pixels (DSEC); ``"samples"`` averages per-sample
            means (MVSEC / ``event_flow``), skipping samples without evaluated pixels (every class
            takes it).
        use_event_mask: if ``True``, ``update`` requires ``event_mask`` (so a protocol that evaluates
            only pixels with events cannot silently run without it).

    Attributes:
        key: the log name, ``"epe"`` (``"epe_samples"`` for the per-sample reduction).

    Example:
        >>> m = EndPointError()
        >>> m.update(torch.zeros(2, 2, 4, 4), torch.ones(2, 2, 4, 4))
        >>> round(float(m.compute()), 6)
        1.414214
    """

    higher_is_better = False

    def __init__(
        self, reduction: Literal["pixels", "samples"] = "pixels", use_event_mask: bool = False, **kwargs: Any
    ) -> None:
        super().__init__(reduction, **kwargs)
        self.use_event_mask = bool(use_event_mask)
        self.key = "epe" if reduction == "pixels" else "epe_samples"
        self._sum_count_states()

    def _add(self, pred: torch.Tensor, gt: torch.Tensor, valid: _Mask, event_mask: _Mask) -> None:
        if self.use_event_mask and event_mask is None:
            raise ValueError(f"{type(self).__name__}(use_event_mask=True): update() needs event_mask")
        epe = endpoint_error_map(pred, gt)
        mask = flow_pixel_mask(gt, valid, event_mask)
        self._accumulate((epe * mask).flatten(1).sum(dim=1, dtype=torch.float64), mask.flatten(1).sum(dim=1))


class _ThresholdCounts(_FlowMetric):
    """Per-threshold pixel counts: pixels whose EPE is strictly below (or above) each threshold."""

    _above: bool = False  # count EPE > threshold (outliers) instead of EPE < threshold
    _key_format = "{}"

    def __init__(self, thresholds: Sequence[float], **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.thresholds = _check_thresholds(thresholds, "thresholds")
        self.keys = tuple(self._key_format.format(_fmt(t)) for t in self.thresholds)
        self._sum_count_states(len(self.thresholds))

    def _add(self, pred: torch.Tensor, gt: torch.Tensor, valid: _Mask, event_mask: _Mask) -> None:
        epe = endpoint_error_map(pred, gt)
        mask = flow_pixel_mask(gt, valid, event_mask)
        th = torch.tensor(self.thresholds, dtype=epe.dtype, device=epe.device)[:, None, None, None]
        hits = ((epe[None] > th) if self._above else (epe[None] < th)) & mask[None]  # (K, B, H, W)
        self._accumulate(hits.flatten(2).sum(dim=2).T, mask.flatten(1).sum(dim=1))

    def compute(self) -> dict[str, torch.Tensor]:
        """``{key: fraction}`` (or percent, see the class)."""
        value = self._scale * self.total / self.count
        return {k: value[i] for i, k in enumerate(self.keys)}


class NPixelAccuracy(_ThresholdCounts):
    """Fractions of evaluated pixels with EPE strictly below each threshold (the seed's N-px accuracy).

    ``update(pred, gt, valid=None, event_mask=None)``; ``compute()`` returns
    ``{"acc_1px": ..., "acc_3px": ..., "acc_5px": ...}`` (fractions in ``[0, 1]``, higher is better).

    Args:
        thresholds: pixel thresholds.

    Attributes:
        keys: the result keys, in threshold order.
    """

    higher_is_better = True
    _key_format = "acc_{}px"

    def __init__(self, thresholds: Sequence[float] = (1, 3, 5), **kwargs: Any) -> None:
        super().__init__(thresholds, **kwargs)


class FlowOutlierPercentage(_ThresholdCounts):
    """DSEC's nPE: percent of evaluated pixels with EPE strictly above each threshold (lower is better).

    ``compute()`` returns ``{"npe1": ..., "npe2": ..., "npe3": ...}`` in percent.

    Args:
        thresholds: pixel thresholds (DSEC reports 1, 2, 3).

    Attributes:
        keys: the result keys, in threshold order.
    """

    higher_is_better = False
    _above = True
    _scale = 100.0  # percent
    _key_format = "npe{}"

    def __init__(self, thresholds: Sequence[float] = (1, 2, 3), **kwargs: Any) -> None:
        super().__init__(thresholds, **kwargs)


class MVSECOutlier(_FlowMetric):
    """MVSEC outlier percentage: EPE > 3 px and > 5% of the GT magnitude.

    Twin of :func:`~evo_toolkit.metrics.functional.mvsec_outlier_percentage`. Pooled over all
    evaluated pixels (``event_flow`` divides a batch sum by a per-sample count).

    Args:
        exclude_zero_gt: evaluate only pixels with non-zero GT flow (MVSEC convention).

    Attributes:
        key: ``"outlier_mvsec_pct"``.
    """

    higher_is_better = False
    _scale = 100.0  # percent

    def __init__(self, exclude_zero_gt: bool = True, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.exclude_zero_gt = bool(exclude_zero_gt)
        self.key = "outlier_mvsec_pct"
        self._sum_count_states()

    def _add(self, pred: torch.Tensor, gt: torch.Tensor, valid: _Mask, event_mask: _Mask) -> None:
        epe = endpoint_error_map(pred, gt)
        if self.exclude_zero_gt:
            mask = mvsec_valid_mask(gt, valid, event_mask)
        else:
            mask = flow_pixel_mask(gt, valid, event_mask)
        mag = _norm_dim1(gt.to(epe.dtype))
        out = (epe > 3.0) & (epe > 0.05 * mag) & mask
        self._accumulate(out.flatten(1).sum(dim=1), mask.flatten(1).sum(dim=1))


class AngularError(_FlowMetric):
    """Mean angular error (degrees) between ``(u, v, 1)`` and ``(u_gt, v_gt, 1)`` over evaluated pixels.

    Attributes:
        key: ``"ae_deg"``.
    """

    higher_is_better = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.key = "ae_deg"
        self._sum_count_states()

    def _add(self, pred: torch.Tensor, gt: torch.Tensor, valid: _Mask, event_mask: _Mask) -> None:
        ae = angular_error_map(pred, gt)
        mask = flow_pixel_mask(gt, valid, event_mask)
        self._accumulate((ae * mask).flatten(1).sum(dim=1, dtype=torch.float64), mask.flatten(1).sum(dim=1))
