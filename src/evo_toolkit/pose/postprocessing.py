"""TartanVO output post-processing: ``pose_std``, translation scale, and the NED -> camera conversion.

TartanVO's network output is the motion ``inv(T_i) @ T_{i+1}`` of TartanAir's NED body frame
(x forward, y right, z down) as ``[t_x, t_y, t_z, r_x, r_y, r_z]``: ``t`` is the translation column of
the 4x4 matrix in metres (not the se(3) tangent ``rho``) and ``r`` the rotation vector (radians) of its
rotation block (``Datasets/transformation.py``: ``SE2se``/``se2SE``), each divided by
``pose_std = [0.13] * 3 + [0.013] * 3`` during training (``TartanVO.py``).

**This module is the one place in** :mod:`evo_toolkit.pose` **where TartanVO's NED motion vectors meet
our camera convention** (x right, y down, z forward; ``T_prev_curr`` maps points of the current frame
into the previous one). :func:`motion_to_matrix` turns a NED motion vector into ``T_prev_curr`` with
:func:`evo_toolkit.geometry.ned_to_cam` (the similarity ``C^-1 T C``), and :func:`matrix_to_motion`
is its inverse (used to build training targets). A 1 m forward motion is ``t = (1, 0, 0)`` in NED
and ``T_prev_curr[:3, 3] = (0, 0, 1)`` in our frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix, rotation_matrix_to_axis_angle

from evo_toolkit.geometry.frames import cam_to_ned, ned_to_cam
from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError

__all__ = [
    "POSE_STD",
    "denormalize_motion",
    "matrix_to_motion",
    "motion_to_matrix",
    "normalize_motion",
    "postprocess_pose",
    "scale_translation",
]

#: TartanVO's output normalisation ``[tx, ty, tz, rx, ry, rz]`` (metres, radians).
POSE_STD: tuple[float, ...] = (0.13, 0.13, 0.13, 0.013, 0.013, 0.013)


def _std_tensor(pose_std: Sequence[float] | torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    std = torch.as_tensor(pose_std, dtype=like.dtype, device=like.device)
    if std.shape != (6,):
        raise ShapeError(f"pose_std: expected 6 values [tx..rz], got shape {tuple(std.shape)}")
    return std


def denormalize_motion(
    raw: torch.Tensor, pose_std: Sequence[float] | torch.Tensor = POSE_STD
) -> torch.Tensor:
    """Undo TartanVO's output normalisation: ``raw * pose_std``.

    Args:
        raw: ``(B, 6)`` network output.
        pose_std: the six standard deviations (TartanVO: :data:`POSE_STD`).

    Returns:
        ``(B, 6)`` motion ``[t (m), r (rad)]`` in the NED body frame.

    Raises:
        ShapeError: for bad shapes.
    """
    check_shape(raw, "B 6", "raw")
    return raw * _std_tensor(pose_std, raw)


def normalize_motion(
    motion: torch.Tensor, pose_std: Sequence[float] | torch.Tensor = POSE_STD
) -> torch.Tensor:
    """TartanVO's training-target normalisation ``motion / pose_std`` (inverse of :func:`denormalize_motion`).

    Args:
        motion: ``(B, 6)`` NED motion ``[t (m), r (rad)]``.
        pose_std: the six standard deviations.

    Returns:
        ``(B, 6)`` normalised motion, comparable with the raw network output.

    Raises:
        ShapeError: for bad shapes.
    """
    check_shape(motion, "B 6", "motion")
    return motion / _std_tensor(pose_std, motion)


def scale_translation(
    motion: torch.Tensor, scale: torch.Tensor | float, *, eps: float = 1e-12
) -> torch.Tensor:
    """Rescale the translation to a given length, keeping its direction (TartanVO's test-time scale).

    TartanVO predicts translation up to scale; ``test_batch`` replaces it by
    ``t / ||t|| * ||t_gt||``. We divide by ``max(||t||, eps)`` so that a zero translation stays zero
    instead of becoming NaN (the official code has no epsilon). The rotation is untouched.

    Args:
        motion: ``(B, 6)`` motion ``[t, r]``.
        scale: translation length(s) in metres, a float or a ``(B,)`` tensor (e.g. ``||t_gt||``).
        eps: lower bound of the norm in the division.

    Returns:
        ``(B, 6)`` new motion with ``||t|| = scale``.

    Raises:
        ShapeError: if ``motion`` is not ``(B, 6)`` or ``scale`` is not a scalar or ``(B,)``.
    """
    check_shape(motion, "B 6", "motion")
    s = torch.as_tensor(scale, dtype=motion.dtype, device=motion.device)
    if s.dim() == 0:
        s = s.expand(motion.shape[0])
    if s.shape != (motion.shape[0],):
        raise ShapeError(f"scale: expected a scalar or shape ({motion.shape[0]},), got {tuple(s.shape)}")
    t = motion[:, :3]
    norm = torch.linalg.vector_norm(t, dim=1, keepdim=True).clamp_min(eps)
    return torch.cat((t / norm * s[:, None], motion[:, 3:]), dim=1)


def postprocess_pose(
    raw: torch.Tensor,
    *,
    pose_std: Sequence[float] | torch.Tensor = POSE_STD,
    scale: torch.Tensor | float | None = None,
    eps: float = 1e-12,
) -> torch.Tensor:
    """TartanVO's post-processing: ``raw * pose_std``, then (optionally) the translation scale.

    Without ``scale`` the translation keeps the network's own magnitude (``raw * 0.13``), as TartanVO
    does when no ground-truth motion is given.

    Args:
        raw: ``(B, 6)`` network output.
        pose_std: the six output standard deviations.
        scale: translation length(s) in metres (float or ``(B,)``), or ``None``.
        eps: see :func:`scale_translation`.

    Returns:
        ``(B, 6)`` NED motion ``[t (m), r (rad)]``.
    """
    motion = denormalize_motion(raw, pose_std)
    if scale is not None:
        motion = scale_translation(motion, scale, eps=eps)
    return motion


def motion_to_matrix(motion: torch.Tensor) -> torch.Tensor:
    """Turn a TartanVO NED motion vector into ``T_prev_curr`` in our camera convention.

    ``T_ned = [[exp(r), t], [0, 1]]`` (rotation vector -> matrix via kornia), then
    ``T_prev_curr = C^-1 T_ned C`` (:func:`evo_toolkit.geometry.ned_to_cam`).

    Args:
        motion: ``(B, 6)`` ``[t_x, t_y, t_z, r_x, r_y, r_z]`` in the NED body frame (m, rad), e.g. the
            output of :func:`postprocess_pose`.

    Returns:
        ``(B, 4, 4)`` ``T_prev_curr`` (maps points of the current camera frame into the previous one;
        x right, y down, z forward), dtype/device of ``motion``.

    Raises:
        ShapeError: if ``motion`` is not ``(B, 6)``.

    Example:
        >>> T = motion_to_matrix(torch.tensor([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]]))  # 1 m forward (NED x)
        >>> T[0, :3, 3].tolist()
        [0.0, 0.0, 1.0]
    """
    check_shape(motion, "B 6", "motion")
    T = torch.zeros(motion.shape[0], 4, 4, dtype=motion.dtype, device=motion.device)
    T[:, :3, :3] = axis_angle_to_rotation_matrix(motion[:, 3:])
    T[:, :3, 3] = motion[:, :3]
    T[:, 3, 3] = 1.0
    return ned_to_cam(T)


def matrix_to_motion(T_prev_curr: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`motion_to_matrix`: ``T_prev_curr`` (camera convention) -> NED motion vector.

    Use it to build TartanVO training targets from our samples' ``T_prev_curr``.

    Args:
        T_prev_curr: ``(B, 4, 4)`` relative poses in our camera convention.

    Returns:
        ``(B, 6)`` ``[t, r]`` in the NED body frame (m, rad; rotation angle in [0, pi]).

    Raises:
        ShapeError: if the input is not ``(B, 4, 4)``.
    """
    check_shape(T_prev_curr, "B 4 4", "T_prev_curr")
    T = cam_to_ned(T_prev_curr)
    rotvec = rotation_matrix_to_axis_angle(T[:, :3, :3].contiguous())
    return torch.cat((T[:, :3, 3], rotvec), dim=1)
