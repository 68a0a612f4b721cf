"""Private SE(3) helpers for trajectories: coercion to float64 tensors, validation, inverse, angles.

All trajectory maths runs in float64 on the device of its input. These helpers are small on purpose;
quaternion conversions come from :mod:`kornia.geometry.conversions`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from evo_toolkit.utils.checks import check_shape, checks_enabled

#: Absolute tolerance of the SE(3) validity test (``max|R^T R - I|``, ``|det R - 1|``, last row).
#: KITTI and TUM files store 6 to 9 significant digits, so a much tighter bound rejects real files.
SE3_ATOL = 1e-4


def as_float64(x: Any, name: str) -> torch.Tensor:
    """Return ``x`` (tensor, numpy array or nested sequence) as a float64 tensor (device kept)."""
    if isinstance(x, torch.Tensor):
        if not (x.is_floating_point() or x.dtype in (torch.int32, torch.int64)):
            raise TypeError(f"{name}: expected a real-valued tensor, got dtype {x.dtype}")
        return x.detach().to(torch.float64)
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{name}: cannot convert {type(x).__name__} to a float64 array ({e})") from e
    return torch.from_numpy(arr.copy())


def check_se3(T: torch.Tensor, name: str, atol: float = SE3_ATOL) -> None:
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


def se3_inverse(T: torch.Tensor) -> torch.Tensor:
    """Closed-form inverse ``[R^T, -R^T t; 0, 1]`` of rigid transforms ``(..., 4, 4)``."""
    R = T[..., :3, :3]
    t = T[..., :3, 3:]
    Rt = R.transpose(-1, -2)
    out = torch.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -(Rt @ t)
    out[..., 3, 3] = 1.0
    return out


def relative_se3(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """``A^-1 @ B`` for rigid transforms (the motion from ``A`` to ``B`` expressed in ``A``)."""
    return se3_inverse(A) @ B


def rotation_angle(R: torch.Tensor) -> torch.Tensor:
    """Rotation angle ``(...,)`` in radians, in ``[0, pi]``, of rotation matrices ``(..., 3, 3)``.

    Uses ``atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)``, which is accurate near 0 and pi, unlike
    ``arccos((tr R - 1) / 2)`` (whose error near 0 is about ``sqrt(eps)``).
    """
    s = torch.stack(
        (R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]), dim=-1
    )
    sin = 0.5 * torch.linalg.vector_norm(s, dim=-1)
    cos = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    return torch.atan2(sin, cos)
