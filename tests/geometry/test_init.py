from __future__ import annotations

import evo_toolkit.geometry as geometry
from helpers_packages import assert_reexports_modules


def test_package_offers_every_module_name() -> None:
    # evo_toolkit.geometry re-exports each module's __all__ (the one list of its public names)
    modules = (geometry.flow, geometry.frames, geometry.pinhole, geometry.se3, geometry.warp)
    assert_reexports_modules(geometry, modules)


def test_names_users_import() -> None:
    from evo_toolkit.geometry import (
        NED_FROM_CAM,
        BackwardWarp,
        PinholeCamera,
        flow_from_depth_pose,
        interpolate_pose,
        pose_inverse,
        relative_pose,
        rotation_angle,
        se3_exp,
        so3_log,
    )

    # the names the package offered before it re-exported its modules' lists
    offered = (NED_FROM_CAM, BackwardWarp, PinholeCamera, flow_from_depth_pose, interpolate_pose)
    offered += (pose_inverse, relative_pose, rotation_angle, se3_exp, so3_log)
    assert all(x is not None for x in offered)
