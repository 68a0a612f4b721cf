"""Geometry: frame conventions (NED <-> camera), pinhole cameras, SE(3) helpers, flow from depth + pose.

The package offers every public name of its modules; each module's ``__all__`` is the one list of them.
"""

from __future__ import annotations

from evo_toolkit.geometry import flow, frames, pinhole, se3, warp
from evo_toolkit.geometry.flow import *  # noqa: F403
from evo_toolkit.geometry.frames import *  # noqa: F403
from evo_toolkit.geometry.pinhole import *  # noqa: F403
from evo_toolkit.geometry.se3 import *  # noqa: F403
from evo_toolkit.geometry.warp import *  # noqa: F403

__all__ = [*flow.__all__, *frames.__all__, *pinhole.__all__, *se3.__all__, *warp.__all__]
