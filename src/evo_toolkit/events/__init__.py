"""Event streams: the :class:`Events` container and DSEC-layout HDF5 storage (:mod:`.h5`)."""

from __future__ import annotations

from evo_toolkit.events.types import Events

__all__ = ["Events"]
