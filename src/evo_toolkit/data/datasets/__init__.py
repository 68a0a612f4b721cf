"""Torch datasets yielding the common sample dict (see :mod:`evo_toolkit.data`)."""

from __future__ import annotations

from evo_toolkit.data.datasets.dsec import DSECFlow
from evo_toolkit.data.datasets.mvsec import MVSECFlow, MVSECOdometry
from evo_toolkit.data.datasets.tartanair import TartanAirV2
from evo_toolkit.data.datasets.vector import VECtorOdometry

__all__ = ["DSECFlow", "MVSECFlow", "MVSECOdometry", "TartanAirV2", "VECtorOdometry"]
