"""Shared helpers: typed errors, shape checks, seeding, atomic file writes (:mod:`evo_toolkit.utils.io`)."""

from __future__ import annotations

from evo_toolkit.utils.checks import check_shape, checks_enabled
from evo_toolkit.utils.errors import (
    CheckpointError,
    DataFormatError,
    EventFormatError,
    EvoToolkitError,
    ShapeError,
    SimulatorInputError,
)
from evo_toolkit.utils.seeding import make_generator

__all__ = [
    "CheckpointError",
    "DataFormatError",
    "EventFormatError",
    "EvoToolkitError",
    "ShapeError",
    "SimulatorInputError",
    "check_shape",
    "checks_enabled",
    "make_generator",
]
