"""Trajectories: container, integration, timestamp association, Umeyama alignment and TUM/KITTI/EuRoC I/O.

:class:`Trajectory` holds int64 µs timestamps and float64 ``T_world_cam`` poses; alignment
(SE(3)/Sim(3)/scale/origin) always returns new objects. The package offers every public name of its
modules; each module's ``__all__`` is the one list of them.
"""

from __future__ import annotations

# the modules under private names: the package's ``associate`` and ``integrate`` are the functions
from evo_toolkit.trajectory import align as _align
from evo_toolkit.trajectory import associate as _associate
from evo_toolkit.trajectory import baselines as _baselines
from evo_toolkit.trajectory import integrate as _integrate
from evo_toolkit.trajectory import io as _io
from evo_toolkit.trajectory import trajectory as _trajectory
from evo_toolkit.trajectory.align import *  # noqa: F403
from evo_toolkit.trajectory.associate import *  # noqa: F403
from evo_toolkit.trajectory.baselines import *  # noqa: F403
from evo_toolkit.trajectory.integrate import *  # noqa: F403
from evo_toolkit.trajectory.io import *  # noqa: F403
from evo_toolkit.trajectory.trajectory import *  # noqa: F403

__all__ = [
    *_align.__all__,
    *_associate.__all__,
    *_baselines.__all__,
    *_integrate.__all__,
    *_io.__all__,
    *_trajectory.__all__,
]
