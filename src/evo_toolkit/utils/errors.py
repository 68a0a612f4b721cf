"""Typed errors raised at the toolkit's boundaries.

Every error derives from :class:`EvoToolkitError` and from the built-in exception a caller would
naturally catch (``ValueError`` for bad values, ``FileNotFoundError`` is kept as is), so both
``except EvoToolkitError`` and ``except ValueError`` work.
"""

from __future__ import annotations


class EvoToolkitError(Exception):
    """Base class of all evo_toolkit errors."""


class ShapeError(EvoToolkitError, ValueError):
    """A tensor or array has the wrong shape (message names the argument and the expected shape)."""


class EventFormatError(EvoToolkitError, ValueError):
    """An event stream violates the event conventions (sorted int64 µs t, p in {-1,+1}, pixel range)."""


class DataFormatError(EvoToolkitError, ValueError):
    """A file on disk is malformed or misses a field (message names the file and the field)."""


class CheckpointError(EvoToolkitError, ValueError):
    """A checkpoint does not match the model (missing/unexpected keys or shape mismatch)."""


class SimulatorInputError(EvoToolkitError, ValueError):
    """A simulator input (image dtype/range, timestamp order, parameter value) is invalid."""
