"""Re-exports of the SE(3) helpers of :mod:`evo_toolkit.geometry.se3` under their former names.

The helpers live in :mod:`evo_toolkit.geometry.se3` (the only copy). This module remains only for
``evo_toolkit.metrics.functional.trajectory``, which still imports ``relative_se3`` and friends from
here; new code imports :mod:`evo_toolkit.geometry.se3` directly.
"""

from __future__ import annotations

from evo_toolkit.geometry.se3 import SE3_ATOL, as_float64, check_se3, rotation_angle
from evo_toolkit.geometry.se3 import pose_inverse as se3_inverse
from evo_toolkit.geometry.se3 import relative_pose as relative_se3

__all__ = ["SE3_ATOL", "as_float64", "check_se3", "relative_se3", "rotation_angle", "se3_inverse"]
