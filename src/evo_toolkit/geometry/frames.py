"""Frame conventions: NED (TartanAir) <-> camera optical frame.

Our camera frame is the optical frame: x right, y down, z forward. TartanAir (v1 and v2) stores
poses in NED: x forward, y right, z down, for both the world and the camera body. A point's
coordinates relate by ``p_ned = NED_FROM_CAM @ p_cam`` with::

    NED_FROM_CAM = [[0, 0, 1],
                    [1, 0, 0],
                    [0, 1, 0]]

A NED pose or motion ``T`` (world and body both NED) becomes a camera-convention one by the
similarity ``C^-1 T C`` with ``C = [[NED_FROM_CAM, 0], [0, 1]]`` (the world axes are re-labelled the
same way, as TartanVO's ``ned2cam`` does). The map is a group homomorphism, so it converts absolute
poses ``T_world_body`` and relative motions ``T_i^-1 T_j`` alike. Only TartanAir loaders and writers
(and the TartanVO pose head, which was trained on NED motions) call these functions.
"""

from __future__ import annotations

import torch

from evo_toolkit.utils.checks import check_shape

__all__ = ["NED_FROM_CAM", "cam_to_ned", "ned_to_cam", "ned_from_cam_matrix"]

NED_FROM_CAM = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], dtype=torch.float64)


def ned_from_cam_matrix(
    dtype: torch.dtype = torch.float64, device: torch.device | str | None = None
) -> torch.Tensor:
    """The homogeneous ``(4, 4)`` matrix ``C`` with ``p_ned = C @ p_cam``."""
    c = torch.eye(4, dtype=dtype, device=device)
    c[:3, :3] = NED_FROM_CAM.to(dtype=dtype, device=device)
    return c


def ned_to_cam(T_ned: torch.Tensor) -> torch.Tensor:
    """Convert NED poses/motions ``(..., 4, 4)`` to the camera optical convention: ``C^-1 T C``.

    Example:
        >>> T = torch.eye(4, dtype=torch.float64); T[0, 3] = 1.0  # 1 m forward in NED
        >>> ned_to_cam(T)[:3, 3].tolist()  # = 1 m along the optical axis z
        [0.0, 0.0, 1.0]
    """
    check_shape(T_ned, "* 4 4", "T_ned")
    c = ned_from_cam_matrix(T_ned.dtype, T_ned.device)
    return c.transpose(0, 1) @ T_ned @ c


def cam_to_ned(T_cam: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`ned_to_cam`: ``C T C^-1`` for ``(..., 4, 4)`` camera-convention poses."""
    check_shape(T_cam, "* 4 4", "T_cam")
    c = ned_from_cam_matrix(T_cam.dtype, T_cam.device)
    return c @ T_cam @ c.transpose(0, 1)
