"""Umeyama alignment of point sets and trajectories (SE(3), Sim(3), scale only, origin).

Umeyama, S. "Least-squares estimation of transformation parameters between two point patterns",
IEEE TPAMI 13(4), 1991. Like evo, only the *positions* enter the fit; orientations are carried along.
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

import torch

from evo_toolkit.geometry.se3 import as_float64, pose_inverse
from evo_toolkit.trajectory.trajectory import Trajectory
from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import EvoToolkitError, ShapeError

__all__ = [
    "AlignmentError",
    "AlignmentMode",
    "SimilarityTransform",
    "align_poses",
    "align_trajectory",
    "umeyama_alignment",
    "umeyama_from_moments",
]

AlignmentMode = Literal["none", "se3", "sim3", "origin", "scale"]
_MODES = ("none", "se3", "sim3", "origin", "scale")


class AlignmentError(EvoToolkitError, ValueError):
    """The alignment is not defined (too few points, degenerate covariance, length mismatch)."""


class SimilarityTransform(NamedTuple):
    """``x -> s * R @ x + t`` applied to positions; orientations are left-multiplied by ``R``.

    Attributes:
        R: ``(3, 3)`` float64 rotation.
        t: ``(3,)`` float64 translation, metres.
        s: the scale factor (1.0 without scale correction).
    """

    R: torch.Tensor
    t: torch.Tensor
    s: float

    def matrix(self) -> torch.Tensor:
        """The ``(4, 4)`` float64 matrix ``[[s R, t], [0, 1]]`` acting on homogeneous positions."""
        M = torch.eye(4, dtype=self.R.dtype, device=self.R.device)
        M[:3, :3] = self.s * self.R
        M[:3, 3] = self.t
        return M

    def apply(self, poses: torch.Tensor) -> torch.Tensor:
        """Apply to ``(N, 4, 4)`` poses: rotation ``R @ R_i``, position ``s R p_i + t`` (scale, then move)."""
        out = poses.clone()
        out[:, :3, :3] = self.R @ poses[:, :3, :3]
        out[:, :3, 3] = self.s * poses[:, :3, 3] @ self.R.transpose(0, 1) + self.t
        return out


def umeyama_alignment(
    src: torch.Tensor | Any, dst: torch.Tensor | Any, with_scale: bool = False
) -> tuple[torch.Tensor, torch.Tensor, float]:
    """Least-squares similarity ``(R, t, s) = argmin sum_i |dst_i - (s R src_i + t)|^2`` (Umeyama 1991).

    Computed in float64 on the device of ``src``.

    Args:
        src: ``(N, 3)`` points to move (the estimate), metres.
        dst: ``(N, 3)`` target points (the reference), metres.
        with_scale: estimate the scale ``s`` too (Sim(3)); otherwise ``s = 1`` (SE(3)).

    Returns:
        ``(R (3, 3), t (3,), s)`` with ``R`` a proper rotation (det +1).

    Raises:
        ShapeError: if the shapes differ or are not ``(N, 3)``.
        AlignmentError: for fewer than 2 points or a covariance of rank < 2 (the rotation is then not
            unique), the same test as evo.
    """
    x = as_float64(src, "src")
    y = as_float64(dst, "dst").to(x.device)
    check_shape(x, "N 3", "src")
    check_shape(y, "N 3", "dst")
    if x.shape != y.shape:
        raise ShapeError(f"src and dst must have the same shape, got {tuple(x.shape)} and {tuple(y.shape)}")
    n = x.shape[0]
    if n < 2:
        raise AlignmentError(f"Umeyama alignment needs at least 2 points, got {n}")
    mx, my = x.mean(dim=0), y.mean(dim=0)
    xc, yc = x - mx, y - my
    var_x = (xc * xc).sum() / n  # eq. 36
    cov = yc.transpose(0, 1) @ xc / n  # eq. 38: 1/n sum (y_i - my)(x_i - mx)^T
    return umeyama_from_moments(mx, my, cov, var_x, with_scale)


def umeyama_from_moments(
    mean_src: torch.Tensor,
    mean_dst: torch.Tensor,
    cov: torch.Tensor,
    var_src: torch.Tensor | float,
    with_scale: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, float]:
    """The Umeyama solution from the point sets' moments (what :func:`umeyama_alignment` computes first).

    Args:
        mean_src: ``(3,)`` mean of the source points.
        mean_dst: ``(3,)`` mean of the target points.
        cov: ``(3, 3)`` cross-covariance ``1/n sum (dst_i - mean_dst)(src_i - mean_src)^T`` (eq. 38).
        var_src: variance of the source points, ``1/n sum |src_i - mean_src|^2`` (eq. 36).
        with_scale: estimate the scale too (Sim(3)).

    Returns:
        ``(R (3, 3), t (3,), s)`` as :func:`umeyama_alignment`.

    Raises:
        AlignmentError: for a covariance of rank < 2 (collinear or coincident points).
    """
    mx, my = mean_src, mean_dst
    U, D, Vh = torch.linalg.svd(cov)
    eps = torch.finfo(torch.float64).eps
    if int((D > eps).sum()) < 2:
        raise AlignmentError(
            f"degenerate covariance (singular values {D.tolist()}): the points are (nearly) collinear or "
            "coincident, so the Umeyama rotation is not unique"
        )
    S = torch.ones(3, dtype=cov.dtype, device=cov.device)
    if float(torch.linalg.det(U) * torch.linalg.det(Vh)) < 0.0:  # eq. 43
        S[2] = -1.0
    R = U @ torch.diag(S) @ Vh  # eq. 40
    s = float((D * S).sum() / var_src) if with_scale else 1.0  # eq. 42
    t = my - s * (R @ mx)  # eq. 41
    return R, t, s


def align_poses(
    estimate: torch.Tensor,
    reference: torch.Tensor,
    mode: AlignmentMode,
    align_first_n: int | None = None,
) -> tuple[torch.Tensor, SimilarityTransform]:
    """Align ``(N, 4, 4)`` float64 estimate poses to reference poses; see :func:`align_trajectory`."""
    if mode not in _MODES:
        raise ValueError(f"alignment mode must be one of {_MODES}, got {mode!r}")
    if estimate.shape != reference.shape:
        raise AlignmentError(
            f"estimate and reference must be associated (same length), got {estimate.shape[0]} and "
            f"{reference.shape[0]} poses"
        )
    eye = torch.eye(3, dtype=estimate.dtype, device=estimate.device)
    zero = torch.zeros(3, dtype=estimate.dtype, device=estimate.device)
    if mode == "none":
        return estimate.clone(), SimilarityTransform(eye, zero, 1.0)
    if estimate.shape[0] == 0:
        raise AlignmentError("cannot align an empty trajectory")
    if mode == "origin":
        T = reference[0] @ pose_inverse(estimate[0])
        tf = SimilarityTransform(T[:3, :3].clone(), T[:3, 3].clone(), 1.0)
        return tf.apply(estimate), tf
    n = estimate.shape[0] if align_first_n is None else int(align_first_n)
    if n < 2 or n > estimate.shape[0]:
        raise AlignmentError(f"align_first_n must be in [2, {estimate.shape[0]}], got {align_first_n}")
    with_scale = mode in ("sim3", "scale")
    R, t, s = umeyama_alignment(estimate[:n, :3, 3], reference[:n, :3, 3], with_scale=with_scale)
    tf = SimilarityTransform(eye, zero, s) if mode == "scale" else SimilarityTransform(R, t, s)
    return tf.apply(estimate), tf


def align_trajectory(
    estimate: Trajectory,
    reference: Trajectory,
    mode: AlignmentMode = "se3",
    align_first_n: int | None = None,
) -> tuple[Trajectory, SimilarityTransform]:
    """Align an (associated) estimate to a reference; returns a NEW trajectory and the transform.

    Modes (evo's ``PosePath3D.align`` / ``align_origin`` flags in brackets):

    - ``"none"``: unchanged copy.
    - ``"se3"``: Umeyama without scale on positions (``--align``).
    - ``"sim3"``: Umeyama with scale: positions scaled by ``s`` then moved by ``[R|t]``
      (``--align --correct_scale``); needed for monocular (up-to-scale) estimates.
    - ``"scale"``: only the Umeyama scale ``s`` is applied (``--correct_scale`` alone).
    - ``"origin"``: the rigid transform that puts the first estimated pose on the first reference
      pose (``--align_origin``).

    Args:
        estimate: estimated trajectory, associated to ``reference`` (same length, pose k <-> pose k).
        reference: ground truth.
        mode: one of the modes above.
        align_first_n: fit only on the first ``n`` poses (evo's ``--n_to_align``); all when ``None``.

    Returns:
        ``(aligned estimate, SimilarityTransform)``; the inputs are not modified.

    Raises:
        AlignmentError: on a length mismatch or a degenerate fit.
        ValueError: for an unknown mode.
    """
    ref = reference.poses.to(estimate.device)
    poses, tf = align_poses(estimate.poses, ref, mode, align_first_n)
    return Trajectory(estimate.timestamps_us, poses), tf
