"""Chain relative motions into a trajectory, and the inverse (relative motions of a trajectory)."""

from __future__ import annotations

from typing import Any

import torch

from evo_toolkit.geometry.se3 import as_float64, check_se3, relative_pose
from evo_toolkit.trajectory.trajectory import Trajectory
from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError

__all__ = ["integrate", "relative_motions"]


def _prefix_products(M: torch.Tensor) -> torch.Tensor:
    """Inclusive prefix products ``P_k = M_0 @ M_1 @ ... @ M_k`` of ``(N, 4, 4)`` matrices.

    Hillis-Steele scan: ``ceil(log2 N)`` batched matmuls instead of ``N`` sequential ones. The order
    of the products is kept (matrix products do not commute), only the bracketing changes, so the
    result equals the sequential chain up to float64 rounding.
    """
    P = M.clone()
    n = P.shape[0]
    d = 1
    while d < n:
        P = torch.cat((P[:d], P[:-d] @ P[d:]), dim=0)
        d *= 2
    return P


def integrate(
    T_prev_curr: torch.Tensor | Any,
    T_world_first: torch.Tensor | Any | None = None,
    *,
    timestamps_us: torch.Tensor | Any,
) -> Trajectory:
    """Chain relative motions into absolute poses: ``T_world_{k+1} = T_world_k @ T_prev_curr[k]``.

    ``T_prev_curr[k]`` is the motion of sample ``k`` (``inv(T_world_cam(t0)) @ T_world_cam(t1)``, the
    sample-dict convention), so ``N`` motions give ``N + 1`` poses, the first being ``T_world_first``.
    Computed in float64 (the input is converted), on the input's device.

    Args:
        T_prev_curr: ``(N, 4, 4)`` relative rigid motions.
        T_world_first: ``(4, 4)`` pose of the first frame; identity when ``None``.
        timestamps_us: ``(N + 1,)`` int64 µs: ``t0`` of the first motion followed by ``t1`` of every motion.

    Returns:
        The :class:`Trajectory` of ``N + 1`` poses.

    Raises:
        ShapeError: on wrong shapes or a timestamp count other than ``N + 1``.
        ValueError: if a motion (or ``T_world_first``) is not SE(3), or timestamps do not increase.

    Example:
        >>> step = torch.eye(4, dtype=torch.float64); step[2, 3] = 0.5   # 0.5 m forward
        >>> traj = integrate(step.repeat(4, 1, 1), timestamps_us=torch.arange(5) * 50_000)
        >>> traj.positions[-1].tolist()
        [0.0, 0.0, 2.0]
    """
    M = as_float64(T_prev_curr, "T_prev_curr")
    check_shape(M, "N 4 4", "T_prev_curr")
    check_se3(M, "T_prev_curr")
    if T_world_first is None:
        T0 = torch.eye(4, dtype=torch.float64, device=M.device)
    else:
        T0 = as_float64(T_world_first, "T_world_first").to(M.device)
        check_shape(T0, "4 4", "T_world_first")
        check_se3(T0, "T_world_first")
    ts = torch.as_tensor(timestamps_us)
    if ts.ndim != 1 or ts.shape[0] != M.shape[0] + 1:
        raise ShapeError(
            f"timestamps_us: expected shape ({M.shape[0] + 1},) for {M.shape[0]} motions "
            f"(t0 of the first motion, then t1 of each), got {tuple(ts.shape)}"
        )
    poses = torch.cat((T0[None], T0 @ _prefix_products(M)), dim=0) if M.shape[0] else T0[None]
    return Trajectory(ts, poses)


def relative_motions(traj: Trajectory) -> torch.Tensor:
    """The motions between consecutive poses, ``inv(T_i) @ T_{i+1}``: the inverse of :func:`integrate`.

    Args:
        traj: a trajectory with ``N`` poses.

    Returns:
        ``(N - 1, 4, 4)`` float64 relative motions ``T_prev_curr`` (empty for ``N < 2``).
    """
    if len(traj) < 2:
        return torch.zeros(0, 4, 4, dtype=torch.float64, device=traj.device)
    return relative_pose(traj.poses[:-1], traj.poses[1:])
