"""SE(3) helpers over ``kornia.geometry.liegroup`` and ``kornia.geometry.conversions``.

Conventions (``docs/conventions.md``): a pose ``T_a_b`` ``(..., 4, 4)`` maps points of frame ``b`` into frame
``a``: ``p_a = T_a_b @ p_b``. Quaternions are ``(w, x, y, z)`` (Hamilton, kornia's order). Tangent
vectors ``xi`` ``(..., 6)`` use the order of :meth:`kornia.geometry.liegroup.Se3.log`:
``[upsilon (3), omega (3)]``, translation part first, rotation vector last, where ``upsilon =
V(omega)^-1 t`` is the true se(3) coordinate (not the raw translation; that is TartanVO's ``[t,
rotvec]`` "SE2se" parametrisation, which :func:`pose_to_translation_rotvec` gives).

Trajectory maths should run in float64; every function follows its input's dtype and device
(:func:`as_float64` coerces any input, :func:`check_se3` validates a batch of poses). This module is the
toolkit's only copy of these helpers; the closed forms (inverse, rotation angle) are plain tensor
algebra, the exp/log maps come from kornia.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from kornia.geometry.conversions import (
    axis_angle_to_rotation_matrix,
    quaternion_to_rotation_matrix,
    rotation_matrix_to_axis_angle,
    rotation_matrix_to_quaternion,
)
from kornia.geometry.liegroup import Se3, So3

from evo_toolkit.utils.checks import check_shape, checks_enabled

__all__ = [
    "SE3_ATOL",
    "as_float64",
    "check_se3",
    "interpolate_pose",
    "matrix_to_quaternion_wxyz",
    "pose_from_rotation_translation",
    "pose_from_translation_quaternion",
    "pose_from_translation_rotvec",
    "pose_inverse",
    "pose_to_translation_quaternion",
    "pose_to_translation_rotvec",
    "quaternion_wxyz_to_matrix",
    "relative_pose",
    "rotation_angle",
    "se3_exp",
    "se3_log",
    "so3_exp",
    "so3_log",
    "transform_points",
]


def _follow_grad(out: torch.Tensor, *inputs: torch.Tensor) -> torch.Tensor:
    """Detach ``out`` unless an input needs grad.

    kornia's ``Se3``/``So3`` register their data as ``nn.Parameter`` (``requires_grad=True``), so their
    results carry an autograd graph even for plain inputs; that graph would break ``.numpy()`` and
    keep memory alive in trajectory code.
    """
    if any(x.requires_grad for x in inputs):
        return out
    return out.detach()


def _broadcast_shapes(*shapes: tuple[int, ...] | torch.Size) -> tuple[int, ...]:
    """Broadcast shapes in plain Python (``torch.broadcast_shapes`` imports sympy on first use, ~1 s)."""
    ndim = max((len(s) for s in shapes), default=0)
    out = [1] * ndim
    for s in shapes:
        for i, d in enumerate(s, start=ndim - len(s)):
            if d != 1:
                if out[i] not in (1, d):
                    raise ValueError(f"shapes {[tuple(x) for x in shapes]} do not broadcast")
                out[i] = d
    return tuple(out)


#: Absolute tolerance of the SE(3) validity test (``max|R^T R - I|``, ``|det R - 1|``, last row).
#: KITTI and TUM files store 6 to 9 significant digits, so a much tighter bound rejects real files.
SE3_ATOL = 1e-4


def as_float64(x: Any, name: str) -> torch.Tensor:
    """Return ``x`` (tensor, numpy array or nested sequence) as a float64 tensor (device kept, detached).

    Raises:
        TypeError: for non-numeric input (the message names ``name``).
    """
    if isinstance(x, torch.Tensor):
        if not (x.is_floating_point() or x.dtype in (torch.int32, torch.int64)):
            raise TypeError(f"{name}: expected a real-valued tensor, got dtype {x.dtype}")
        return x.detach().to(torch.float64)
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{name}: cannot convert {type(x).__name__} to a float64 array ({e})") from e
    return torch.from_numpy(arr.copy())


def check_se3(T: torch.Tensor, name: str, atol: float = SE3_ATOL) -> None:  # noqa: N803
    """Raise ``ValueError`` unless every ``(..., 4, 4)`` matrix in ``T`` is a rigid transform within ``atol``.

    Checks finiteness, the last row ``[0, 0, 0, 1]``, ``R^T R = I`` and ``det R = 1``. Skipped when
    checks are disabled (``EVO_TOOLKIT_DISABLE_CHECKS=1``). The message names the first bad index.
    """
    check_shape(T, "* 4 4", name)
    if not checks_enabled() or T.numel() == 0:
        return
    flat = T.reshape(-1, 4, 4)
    finite = torch.isfinite(flat).flatten(1).all(dim=1)
    if not bool(finite.all()):
        i = int((~finite).nonzero()[0, 0])
        raise ValueError(f"{name}[{i}]: pose contains NaN or inf")
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=flat.dtype, device=flat.device)
    row_err = (flat[:, 3, :] - bottom).abs().amax(dim=1)
    R = flat[:, :3, :3]
    eye = torch.eye(3, dtype=flat.dtype, device=flat.device)
    orth_err = (R.transpose(-1, -2) @ R - eye).abs().flatten(1).amax(dim=1)
    det_err = (torch.linalg.det(R) - 1.0).abs()
    bad = (row_err > atol) | (orth_err > atol) | (det_err > atol)
    if bool(bad.any()):
        i = int(bad.nonzero()[0, 0])
        raise ValueError(
            f"{name}[{i}]: not a valid SE(3) pose within atol={atol:g} "
            f"(last-row error {float(row_err[i]):.3g}, max|R^T R - I| {float(orth_err[i]):.3g}, "
            f"|det R - 1| {float(det_err[i]):.3g})"
        )


def se3_exp(xi: torch.Tensor) -> torch.Tensor:
    """Exponential map se(3) -> SE(3) (kornia ``Se3.exp``).

    Args:
        xi: ``(..., 6)`` tangent vectors ``[upsilon, omega]`` (kornia order).

    Returns:
        ``(..., 4, 4)`` homogeneous transforms.
    """
    check_shape(xi, "* 6", "xi")
    return _follow_grad(Se3.exp(xi).matrix(), xi)


def se3_log(T: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """Logarithm map SE(3) -> se(3) (kornia ``Se3.log``), inverse of :func:`se3_exp`.

    Args:
        T: ``(..., 4, 4)`` rigid transforms.

    Returns:
        ``(..., 6)`` tangent vectors ``[upsilon, omega]``, ``|omega| <= pi``.
    """
    check_shape(T, "* 4 4", "T")
    return _follow_grad(Se3.from_matrix(T).log(), T)


def so3_exp(omega: torch.Tensor) -> torch.Tensor:
    """Rotation vector ``(..., 3)`` (radians) -> rotation matrix ``(..., 3, 3)`` (kornia)."""
    check_shape(omega, "* 3", "omega")
    return axis_angle_to_rotation_matrix(omega.reshape(-1, 3)).reshape(*omega.shape[:-1], 3, 3)


def so3_log(R: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """Rotation matrix ``(..., 3, 3)`` -> rotation vector ``(..., 3)`` (radians, norm <= pi) (kornia)."""
    check_shape(R, "* 3 3", "R")
    return _follow_grad(So3.from_matrix(R).log(), R)


def pose_inverse(T: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """Closed-form inverse ``[R^T, -R^T t]`` of rigid transforms ``(..., 4, 4)``."""
    check_shape(T, "* 4 4", "T")
    R = T[..., :3, :3]
    t = T[..., :3, 3:]
    Rt = R.transpose(-1, -2)
    out = torch.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -Rt @ t
    out[..., 3, 3] = 1.0
    return out


def relative_pose(T_w_a: torch.Tensor, T_w_b: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """``T_a_b = inv(T_w_a) @ T_w_b`` for ``(..., 4, 4)`` poses (e.g. ``T_prev_curr``)."""
    check_shape(T_w_a, "* 4 4", "T_w_a")
    check_shape(T_w_b, "* 4 4", "T_w_b")
    return pose_inverse(T_w_a) @ T_w_b


def transform_points(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """Apply ``T_a_b`` ``(..., 4, 4)`` to points ``(..., N, 3)`` of frame b -> ``(..., N, 3)`` in frame a.

    ``T`` broadcasts against the leading dims of ``points``; the last point dim may be any size ``N``.
    """
    check_shape(T, "* 4 4", "T")
    check_shape(points, "* 3", "points")
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    return points @ R.transpose(-1, -2) + t[..., None, :]


def quaternion_wxyz_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Quaternions ``(..., 4)`` ``(w, x, y, z)`` -> rotation matrices ``(..., 3, 3)`` (normalised first)."""
    check_shape(q, "* 4", "q")
    return quaternion_to_rotation_matrix(q)


def matrix_to_quaternion_wxyz(R: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """Rotation matrices ``(..., 3, 3)`` -> unit quaternions ``(..., 4)`` ``(w, x, y, z)`` with ``w >= 0``.

    Unlike kornia's ``rotation_matrix_to_quaternion`` the sign is canonicalised (``w >= 0``), so files
    written from it are reproducible.
    """
    check_shape(R, "* 3 3", "R")
    q = rotation_matrix_to_quaternion(R)
    return torch.where(q[..., :1] < 0, -q, q)


def pose_from_rotation_translation(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """``(..., 3, 3)`` rotations and ``(..., 3)`` translations -> ``(..., 4, 4)`` transforms."""
    check_shape(R, "* 3 3", "R")
    check_shape(t, "* 3", "t")
    batch = _broadcast_shapes(R.shape[:-2], t.shape[:-1])
    out = torch.zeros(*batch, 4, 4, dtype=R.dtype, device=R.device)
    out[..., :3, :3] = R
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def pose_from_translation_quaternion(t: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Translations ``(..., 3)`` and quaternions ``(..., 4)`` ``(w, x, y, z)`` -> ``(..., 4, 4)``."""
    return pose_from_rotation_translation(quaternion_wxyz_to_matrix(q), t)


def pose_to_translation_quaternion(T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # noqa: N803
    """``(..., 4, 4)`` -> translations ``(..., 3)``, quaternions ``(..., 4)`` ``(w, x, y, z)``, ``w >= 0``."""
    check_shape(T, "* 4 4", "T")
    return T[..., :3, 3].clone(), matrix_to_quaternion_wxyz(T[..., :3, :3])


def pose_from_translation_rotvec(tr: torch.Tensor) -> torch.Tensor:
    """``(..., 6)`` ``[t, rotvec]`` (TartanVO's "se" parametrisation) -> ``(..., 4, 4)``."""
    check_shape(tr, "* 6", "tr")
    return pose_from_rotation_translation(so3_exp(tr[..., 3:]), tr[..., :3])


def pose_to_translation_rotvec(T: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """``(..., 4, 4)`` -> ``(..., 6)`` ``[t, rotvec]`` (raw translation, then rotation vector)."""
    check_shape(T, "* 4 4", "T")
    R = T[..., :3, :3]
    rv = rotation_matrix_to_axis_angle(R.reshape(-1, 3, 3)).reshape(*R.shape[:-2], 3)
    return torch.cat((T[..., :3, 3], rv), dim=-1)


def rotation_angle(R: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """Geodesic angle ``(...,)`` (radians, ``[0, pi]``) of rotations ``(..., 3, 3)`` or poses ``(..., 4, 4)``.

    Uses ``atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)``, accurate near 0 and pi, unlike
    ``arccos((tr R - 1) / 2)`` (whose error near 0 is about ``sqrt(eps)``: 1e-8 rad in float64,
    3e-4 rad = 0.02 deg in float32).
    """
    R3 = R[..., :3, :3]
    s = torch.stack(
        (R3[..., 2, 1] - R3[..., 1, 2], R3[..., 0, 2] - R3[..., 2, 0], R3[..., 1, 0] - R3[..., 0, 1]), dim=-1
    )
    sin = 0.5 * torch.linalg.vector_norm(s, dim=-1)
    cos = 0.5 * (R3[..., 0, 0] + R3[..., 1, 1] + R3[..., 2, 2] - 1.0)
    return torch.atan2(sin, cos)


def interpolate_pose(T0: torch.Tensor, T1: torch.Tensor, alpha: float | torch.Tensor) -> torch.Tensor:  # noqa: N803
    """Interpolate poses: SLERP on rotation, linear on translation.

    ``R(alpha) = R0 exp(alpha log(R0^T R1))`` (the shorter arc) and ``t(alpha) = (1 - alpha) t0 + alpha t1``.
    This is the usual "SO(3) x R^3" interpolation of pose timestamps (not the SE(3) screw motion).

    Args:
        T0: ``(..., 4, 4)`` pose at ``alpha = 0``.
        T1: ``(..., 4, 4)`` pose at ``alpha = 1``.
        alpha: a float or a tensor broadcastable to the batch shape ``(...)``; values outside
            ``[0, 1]`` extrapolate.

    Returns:
        ``(..., 4, 4)`` interpolated poses.
    """
    check_shape(T0, "* 4 4", "T0")
    check_shape(T1, "* 4 4", "T1")
    a = torch.as_tensor(alpha, dtype=T0.dtype, device=T0.device)
    R0 = T0[..., :3, :3]
    R1 = T1[..., :3, :3]
    batch = _broadcast_shapes(R0.shape[:-2], R1.shape[:-2], a.shape)
    R0b = R0.expand(*batch, 3, 3)
    dR = (R0.transpose(-1, -2) @ R1).expand(*batch, 3, 3)
    omega = so3_log(dR.reshape(-1, 3, 3)).reshape(*batch, 3)
    R = R0b @ so3_exp(omega * a.expand(batch)[..., None])
    t = (1.0 - a)[..., None] * T0[..., :3, 3] + a[..., None] * T1[..., :3, 3]
    return pose_from_rotation_translation(R, t.expand(*batch, 3))
