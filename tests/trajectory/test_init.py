from __future__ import annotations

import importlib
import inspect

import evo_toolkit.trajectory as trajectory_pkg
from helpers_packages import assert_reexports_modules

MODULES = ("align", "associate", "baselines", "integrate", "io", "trajectory")


def test_package_offers_every_module_name() -> None:
    # evo_toolkit.trajectory re-exports each module's __all__ (the one list of its public names)
    modules = [importlib.import_module(f"evo_toolkit.trajectory.{m}") for m in MODULES]
    assert_reexports_modules(trajectory_pkg, modules)


def test_names_users_import() -> None:
    from evo_toolkit.trajectory import (
        AlignmentError,
        AssociationError,
        Trajectory,
        TrajectoryFile,
        align_trajectory,
        associate,
        constant_velocity_trajectory,
        integrate,
        read_trajectory,
        write_tum,
    )

    # the names the package offered before it re-exported its modules' lists; ``associate`` and
    # ``integrate`` are the functions, not the modules of the same names
    assert inspect.isfunction(associate) and inspect.isfunction(integrate)
    assert inspect.isclass(Trajectory) and inspect.isclass(TrajectoryFile)
    assert issubclass(AlignmentError, Exception) and issubclass(AssociationError, Exception)
    assert all(inspect.isfunction(f) for f in (align_trajectory, constant_velocity_trajectory))
    assert all(inspect.isfunction(f) for f in (read_trajectory, write_tum))
    old = set(
        "AlignmentError AlignmentMode AssociationError SimilarityTransform Trajectory TrajectoryFile "
        "TrajectoryFileWarning align_poses align_trajectory associate constant_velocity_trajectory "
        "detect_trajectory_format integrate matching_time_indices read_euroc read_kitti read_kitti_poses "
        "read_kitti_times read_trajectory read_tum relative_motions umeyama_alignment write_kitti write_tum "
        "zero_motion_trajectory".split()
    )
    assert old <= set(trajectory_pkg.__all__)
