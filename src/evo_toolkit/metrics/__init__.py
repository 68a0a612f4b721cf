"""Metrics: functional twins (:mod:`evo_toolkit.metrics.functional`) and torchmetrics classes.

Flow: :class:`EndPointError`, :class:`NPixelAccuracy`, :class:`FlowOutlierPercentage`,
:class:`MVSECOutlier`, :class:`AngularError` (sum/count states). Trajectories:
:class:`AbsoluteTrajectoryError`, :class:`RelativePoseError`, :class:`MeanPositionError`,
:class:`NormalizedAPE` (whole-trajectory list states). Every class has a ``key`` (or ``keys``) that
names its protocol, for log names such as ``test/ate_sim3_m``.
"""

from __future__ import annotations

from evo_toolkit.metrics.flow import (
    AngularError,
    EndPointError,
    FlowOutlierPercentage,
    MVSECOutlier,
    NPixelAccuracy,
)
from evo_toolkit.metrics.trajectory import (
    AbsoluteTrajectoryError,
    MeanPositionError,
    NormalizedAPE,
    RelativePoseError,
    sequence_id,
)

__all__ = [
    "AbsoluteTrajectoryError",
    "AngularError",
    "EndPointError",
    "FlowOutlierPercentage",
    "MVSECOutlier",
    "MeanPositionError",
    "NPixelAccuracy",
    "NormalizedAPE",
    "RelativePoseError",
    "sequence_id",
]
