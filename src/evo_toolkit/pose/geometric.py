"""Geometric pose head: the relative camera motion of a dense flow field by two-view geometry.

No learning: each flow field gives correspondences ``x0 -> x1 = x0 + flow(x0)`` between the previous
and the current image; the relative pose follows from the epipolar constraint
``x1_n^T E x0_n = 0`` (normalised coordinates ``x_n = K^-1 [u, v, 1]``, ``E = [t]_x R`` with
``X_curr = R X_prev + t``), solved robustly:

1. **Points**: the pixels with positive weight (validity mask x optional confidence), subsampled on a
   regular grid to at most ``max_points``.
2. **Initialisation**: MSAC over ``ransac_hypotheses`` random minimal samples (deterministic), each
   solved by the 8-point algorithm (Hartley & Zisserman, Alg. 11.1, with Hartley's normalisation,
   via :func:`kornia.geometry.epipolar.find_fundamental` on normalised coordinates) and projected
   onto the essential manifold (two equal singular values).
3. **IRLS**: ``irls_iterations`` weighted 8-point re-solves with Cauchy weights of the Sampson
   distance (scale from the median absolute deviation, never below ``min_sigma_px``).
4. **Cheirality**: of the four ``(R, t)`` of ``E``, the one with most points in front of both
   cameras (:func:`kornia.geometry.epipolar.motion_from_essential_choose_solution`).
5. **Refinement**: Gauss-Newton on the 5-DoF manifold (rotation, unit translation) minimising the
   Cauchy-weighted Sampson distances.
6. **Pure rotation**: when the flow is explained by a rotation alone (the parallax left after the
   best rotation, :func:`_kabsch`, is below ``min_parallax_px`` for half of the points), the rotation comes
   from that fit and the translation direction from the linear least-squares solve given it; the
   direction is then ill-conditioned by nature (there is no parallax to observe it).

The translation is up to scale: it is returned with unit length, or with length ``scale`` (metres)
as the learned head does (TartanVO's test protocol takes ``||t_gt||``), so both heads share one
odometry runner. It runs on any device; the solve is in float64.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix
from kornia.geometry.epipolar import find_fundamental, motion_from_essential_choose_solution
from torch import nn

from evo_toolkit.pose.head import PoseHeadOutput
from evo_toolkit.pose.postprocessing import matrix_to_motion
from evo_toolkit.utils.checks import check_shape

__all__ = ["GeometricPoseHead", "GeometricSolveInfo", "SolverOptions", "relative_pose_from_flow"]


@dataclass
class GeometricSolveInfo:
    """Diagnostics of one batch of geometric solves.

    Attributes:
        num_points: ``(B,)`` points used.
        inlier_fraction: ``(B,)`` share of points whose Sampson distance is below 3 sigma.
        sigma_px: ``(B,)`` robust scale of the Sampson distances, pixels.
        pure_rotation: ``(B,)`` bool, whether the rotation-only model was chosen.
    """

    num_points: torch.Tensor
    inlier_fraction: torch.Tensor
    sigma_px: torch.Tensor
    pure_rotation: torch.Tensor


def _skew(v: torch.Tensor) -> torch.Tensor:
    """``(..., 3)`` -> ``(..., 3, 3)`` cross-product matrices."""
    z = torch.zeros_like(v[..., 0])
    x, y, w = v.unbind(-1)
    return torch.stack(
        [torch.stack([z, -w, y], -1), torch.stack([w, z, -x], -1), torch.stack([-y, x, z], -1)], -2
    )


def _sampson(E: torch.Tensor, p0: torch.Tensor, p1: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """Signed Sampson residuals ``(N,)`` of homogeneous normalised points ``(N, 3)`` under ``E``."""
    Ex0 = p0 @ E.T  # (N, 3) rows: E x0
    Etx1 = p1 @ E  # (N, 3) rows: E^T x1
    num = (p1 * Ex0).sum(-1)
    den = Ex0[:, 0] ** 2 + Ex0[:, 1] ** 2 + Etx1[:, 0] ** 2 + Etx1[:, 1] ** 2
    return num / den.clamp_min(1e-30).sqrt()


def _cauchy_weights(r: torch.Tensor, min_sigma: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Cauchy IRLS weights of residuals ``r`` and the robust scale (1.4826 MAD, floored)."""
    sigma = (1.4826 * r.abs().median()).clamp_min(min_sigma)
    return 1.0 / (1.0 + (r / (2.3849 * sigma)) ** 2), sigma


def _project_essential(E: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """Nearest essential matrix (singular values ``(1, 1, 0)``)."""
    U, _, Vh = torch.linalg.svd(E)
    return U @ torch.diag(E.new_tensor([1.0, 1.0, 0.0])) @ Vh


def _eight_point(p0: torch.Tensor, p1: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Weighted 8-point essential matrix of normalised points (kornia, Hartley-normalised)."""
    F = find_fundamental(p0[None, :, :2], p1[None, :, :2], w[None])[0]
    return _project_essential(F)


_MSAC_POINTS = 1024


def _ransac_init(
    p0: torch.Tensor,
    p1: torch.Tensor,
    w: torch.Tensor,
    hypotheses: int,
    threshold: float,
    generator: torch.Generator,
) -> torch.Tensor:
    """Best essential matrix of ``hypotheses`` random 8-point samples by the MSAC score.

    The samples are drawn among the positively weighted points with a fixed generator (the result is
    deterministic); the score is ``sum w min(r^2, threshold^2)`` (Sampson ``r``) over a regular subset
    of at most 1024 of the points.
    """
    cand = torch.nonzero(w > 0).flatten()
    idx = cand[torch.randint(0, len(cand), (hypotheses, 8), generator=generator).to(p0.device)]
    F = find_fundamental(p0[idx][..., :2], p1[idx][..., :2])  # (H, 3, 3)
    U, _, Vh = torch.linalg.svd(F)
    E = U @ torch.diag_embed(F.new_tensor([1.0, 1.0, 0.0]).expand(hypotheses, 3)) @ Vh
    # score on a regular subset of at most _MSAC_POINTS points (the IRLS that follows uses them all)
    step = max(1, len(cand) // _MSAC_POINTS)
    sub = cand[::step]
    p0, p1, w = p0[sub], p1[sub], w[sub]
    Ex0 = torch.einsum("hij,nj->hni", E, p0)
    Etx1 = torch.einsum("hji,nj->hni", E, p1)
    num = (p1[None] * Ex0).sum(-1)
    den = Ex0[..., 0] ** 2 + Ex0[..., 1] ** 2 + Etx1[..., 0] ** 2 + Etx1[..., 1] ** 2
    r2 = num**2 / den.clamp_min(1e-30)
    score = (w[None] * r2.clamp(max=threshold**2)).sum(-1)
    score = torch.where(torch.isfinite(score), score, torch.full_like(score, float("inf")))
    return E[int(torch.argmin(score))]


def _kabsch(b0: torch.Tensor, b1: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Rotation ``R`` maximising ``sum w (b1 . R b0)`` for unit bearings ``(N, 3)`` (Kabsch)."""
    H = (b0 * w[:, None]).T @ b1  # (3, 3)
    U, _, Vh = torch.linalg.svd(H)
    d = torch.sign(torch.det(Vh.T @ U.T))
    D = torch.diag(H.new_tensor([1.0, 1.0, 1.0]) * torch.stack([H.new_tensor(1.0), H.new_tensor(1.0), d]))
    return Vh.T @ D @ U.T


def _translation_given_rotation(
    R: torch.Tensor,
    p0: torch.Tensor,
    p1: torch.Tensor,  # noqa: N803
    w: torch.Tensor,
) -> torch.Tensor:
    """Unit ``t`` minimising ``sum w (x1^T [t]_x R x0)^2`` (smallest eigenvector), sign by cheirality."""
    a = torch.cross(p0 @ R.T, p1, dim=-1)  # x1^T [t]_x R x0 = t . (R x0 x x1)
    M = (a * w[:, None]).T @ a
    _, vecs = torch.linalg.eigh(M)
    t = vecs[:, 0]
    # cheirality: depth of the points in the previous camera must be positive for most of them
    if _positive_depth_fraction(R, t, p0, p1) < _positive_depth_fraction(R, -t, p0, p1):
        t = -t
    return t


def _positive_depth_fraction(
    R: torch.Tensor,
    t: torch.Tensor,
    p0: torch.Tensor,  # noqa: N803
    p1: torch.Tensor,
) -> torch.Tensor:
    """Share of points triangulated (midpoint-free, least squares depth) in front of both cameras."""
    # x1 ~ R x0 z0 + t  ->  z0 (x1 x R x0) = - x1 x t
    rx0 = p0 @ R.T
    c1 = torch.cross(p1, rx0, dim=-1)
    c2 = -torch.cross(p1, t.expand_as(p1), dim=-1)
    z0 = (c1 * c2).sum(-1) / (c1 * c1).sum(-1).clamp_min(1e-30)
    z1 = z0 * rx0[:, 2] + t[2]
    return ((z0 > 0) & (z1 > 0)).double().mean()


def _refine(
    R: torch.Tensor,
    t: torch.Tensor,
    p0: torch.Tensor,
    p1: torch.Tensor,  # noqa: N803
    base_w: torch.Tensor,
    min_sigma: float,
    iterations: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Gauss-Newton on (rotation, unit translation) of the Cauchy-weighted Sampson residuals."""
    eps = 1e-7

    def residual(R_: torch.Tensor, t_: torch.Tensor) -> torch.Tensor:  # noqa: N803
        return _sampson(_skew(t_) @ R_, p0, p1)

    def perturb(
        x: torch.Tensor,
        R_: torch.Tensor,
        t_: torch.Tensor,
        b1: torch.Tensor,  # noqa: N803
        b2: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        Rn = axis_angle_to_rotation_matrix(x[None, :3])[0] @ R_
        tn = t_ + x[3] * b1 + x[4] * b2
        return Rn, tn / tn.norm()

    for _ in range(iterations):
        # tangent basis of the unit sphere at t
        helper = t.new_tensor([1.0, 0.0, 0.0]) if t[0].abs() < 0.9 else t.new_tensor([0.0, 1.0, 0.0])
        b1 = torch.linalg.cross(t, helper)
        b1 = b1 / b1.norm()
        b2 = torch.linalg.cross(t, b1)
        r0 = residual(R, t)
        w, _ = _cauchy_weights(r0, min_sigma)
        w = w * base_w
        J = torch.empty(r0.shape[0], 5, dtype=r0.dtype, device=r0.device)
        for k in range(5):
            x = torch.zeros(5, dtype=r0.dtype, device=r0.device)
            x[k] = eps
            Rk, tk = perturb(x, R, t, b1, b2)
            J[:, k] = (residual(Rk, tk) - r0) / eps
        A = (J * w[:, None]).T @ J
        g = (J * w[:, None]).T @ r0
        step = -torch.linalg.solve(A + 1e-9 * torch.eye(5, dtype=A.dtype, device=A.device), g)
        Rn, tn = perturb(step, R, t, b1, b2)
        old = (w * r0**2).sum()
        new = (w * residual(Rn, tn) ** 2).sum()
        if not torch.isfinite(new) or new > old:
            break
        R, t = Rn, tn
        if step.abs().max() < 1e-10:
            break
    return R, t


@dataclass(frozen=True)
class SolverOptions:
    """Settings of the robust two-view solve (:func:`relative_pose_from_flow`, :class:`GeometricPoseHead`)."""

    max_points: int = 4096
    """At most this many pixels per flow field (a regular sub-grid)."""
    irls_iterations: int = 5
    """Re-weighted 8-point solves after the initialisation."""
    refine_iterations: int = 10
    """Gauss-Newton steps on rotation x unit translation (0: no refinement)."""
    min_sigma_px: float = 0.05
    """Floor of the robust residual scale, pixels."""
    min_parallax_px: float = 0.05
    """Below this median parallax (pixels) the rotation-only model is used."""
    ransac_hypotheses: int = 256
    """Random 8-point samples of the MSAC initialisation (0: the weighted 8-point solve of all points)."""
    ransac_threshold_px: float = 1.0
    """MSAC truncation of the Sampson distance, pixels."""


def _solve_one(
    p0: torch.Tensor, p1: torch.Tensor, w: torch.Tensor, f_px: float, opts: SolverOptions
) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """``(R, t)`` with ``X1 = R X0 + t`` (unit ``t``) from homogeneous normalised points ``(N, 3)``."""
    min_sigma = opts.min_sigma_px / f_px
    n = p0.shape[0]
    if n < 8:
        raise ValueError(f"geometric pose: {n} usable flow vectors, need at least 8")
    b0 = p0 / p0.norm(dim=-1, keepdim=True)
    b1 = p1 / p1.norm(dim=-1, keepdim=True)
    R_rot = _kabsch(b0, b1, w)
    parallax = torch.linalg.cross(b1, b0 @ R_rot.T).norm(dim=-1) * f_px
    pure_rotation = bool(torch.quantile(parallax[w > 0], 0.5) < opts.min_parallax_px)
    if pure_rotation:
        R, t = R_rot, _translation_given_rotation(R_rot, p0, p1, w)
        r = _sampson(_skew(t) @ R, p0, p1)
        _, sigma = _cauchy_weights(r, min_sigma)
    else:
        if opts.ransac_hypotheses > 0:
            gen = torch.Generator().manual_seed(0)
            E = _ransac_init(p0, p1, w, opts.ransac_hypotheses, opts.ransac_threshold_px / f_px, gen)
        else:
            E = _eight_point(p0, p1, w)
        for _ in range(opts.irls_iterations):
            rw, sigma = _cauchy_weights(_sampson(E, p0, p1), min_sigma)
            E = _eight_point(p0, p1, w * rw)
        eye = torch.eye(3, dtype=p0.dtype, device=p0.device)[None]
        mask = (w > 0)[None]
        R, t, _, _ = motion_from_essential_choose_solution(
            E[None], eye, eye, p0[None, :, :2], p1[None, :, :2], mask=mask
        )
        R, t = R[0], t[0, :, 0]
        t = t / t.norm().clamp_min(1e-30)
        if opts.refine_iterations:
            R, t = _refine(R, t, p0, p1, w, min_sigma, opts.refine_iterations)
        r = _sampson(_skew(t) @ R, p0, p1)
        _, sigma = _cauchy_weights(r, min_sigma)
    info = {
        "num_points": torch.tensor(n),
        "inlier_fraction": (r.abs() < 3 * sigma).double().mean(),
        "sigma_px": sigma * f_px,
        "pure_rotation": torch.tensor(pure_rotation),
    }
    return R, t, info


def relative_pose_from_flow(
    flow: torch.Tensor,
    intrinsics: torch.Tensor,
    weights: torch.Tensor | None = None,
    options: SolverOptions | None = None,
) -> tuple[torch.Tensor, GeometricSolveInfo]:
    """Relative pose ``T_prev_curr`` (unit translation) of each flow field by robust two-view geometry.

    See the module docstring for the algorithm.

    Args:
        flow: ``(B, 2, H, W)`` forward flow, pixels (channel 0 = x).
        intrinsics: ``(B, 4)`` ``[fx, fy, cx, cy]`` at the flow's resolution, pixels.
        weights: ``(B, H, W)`` non-negative per-pixel weights (a validity mask, a confidence, an event
            mask; zero excludes a pixel), or ``None`` for all pixels with finite flow.
        options: the solver settings (``None``: the defaults of :class:`SolverOptions`).

    Returns:
        ``T_prev_curr`` ``(B, 4, 4)`` (maps points of the current camera into the previous one; unit
        translation; dtype of ``flow``) and :class:`GeometricSolveInfo`.

    Raises:
        ShapeError: on wrong shapes.
        ValueError: when a field has fewer than 8 usable pixels, or weights are negative.
    """
    check_shape(flow, "B 2 H W", "flow")
    b, _, h, w_px = flow.shape
    check_shape(intrinsics, "B 4", "intrinsics")
    if intrinsics.shape[0] != b:
        raise ValueError(f"geometric pose: {intrinsics.shape[0]} intrinsics for {b} flow fields")
    if weights is not None:
        check_shape(weights, "B H W", "weights")
        if weights.shape != (b, h, w_px):
            raise ValueError(f"geometric pose: weights {tuple(weights.shape)}, expected {(b, h, w_px)}")
        if bool((weights < 0).any()):
            raise ValueError("geometric pose: weights must be non-negative")
    opts = options if options is not None else SolverOptions()
    stride = max(1, int(((h * w_px) / max(opts.max_points, 8)) ** 0.5 + 0.999))
    dev = flow.device
    v, u = torch.meshgrid(
        torch.arange(0, h, stride, device=dev, dtype=torch.float64),
        torch.arange(0, w_px, stride, device=dev, dtype=torch.float64),
        indexing="ij",
    )
    fl = flow[:, :, ::stride, ::stride].to(torch.float64)
    wt = torch.ones_like(fl[:, 0]) if weights is None else weights[:, ::stride, ::stride].to(torch.float64)
    poses, infos = [], []
    for i in range(b):
        fx, fy, cx, cy = intrinsics[i].to(torch.float64).unbind()
        u1, v1 = u + fl[i, 0], v + fl[i, 1]
        keep = (wt[i] > 0) & torch.isfinite(u1) & torch.isfinite(v1)
        p0 = torch.stack([(u[keep] - cx) / fx, (v[keep] - cy) / fy, torch.ones_like(u[keep])], -1)
        p1 = torch.stack([(u1[keep] - cx) / fx, (v1[keep] - cy) / fy, torch.ones_like(u1[keep])], -1)
        R, t, info = _solve_one(p0, p1, wt[i][keep], float(0.5 * (fx + fy)), opts)
        T = torch.eye(4, dtype=torch.float64, device=dev)
        # X_curr = R X_prev + t  ->  T_prev_curr = [R^T, -R^T t]; report a unit translation
        T[:3, :3] = R.T
        t_prev = -(R.T @ t)
        T[:3, 3] = t_prev / t_prev.norm().clamp_min(1e-30)
        poses.append(T)
        infos.append(info)
    stats = {k: torch.stack([inf[k] for inf in infos]) for k in infos[0]}
    return torch.stack(poses).to(flow.dtype), GeometricSolveInfo(**stats)


class GeometricPoseHead(nn.Module):
    """A pose head without parameters: :func:`relative_pose_from_flow`, with the learned head's interface.

    Drop-in for :class:`~evo_toolkit.pose.FlowPoseHead` inside
    :class:`~evo_toolkit.odometry.TartanEVO`: same inputs, and the translation is scaled the same way
    (unit length, or ``scale`` metres).

    Args:
        options: the solver settings (``None``: the defaults of :class:`SolverOptions`; in a recipe,
            ``init_args: {options: {ransac_threshold_px: 0.5}}``).
        magnitude_head: optional learned head (e.g. the checkpoint's TartanVO head) whose translation
            length is used when no ``scale`` is given (geometry alone gives the direction, not the
            length: without it, translations have unit length).

    Shape:
        - flow: ``(B, 2, H, W)`` pixels; intrinsics: ``(B, 4)``; weights: ``(B, H, W)`` (optional).
        - output: :class:`~evo_toolkit.pose.PoseHeadOutput` with ``raw = motion`` ``(B, 6)`` (NED
          ``[t, r]``, as the learned head's ``motion``) and ``T_prev_curr`` ``(B, 4, 4)``.

    Example:
        >>> import torch
        >>> head = GeometricPoseHead()
        >>> flow = torch.zeros(1, 2, 48, 64); flow[:, 0] = 1.5  # a pure horizontal shift
        >>> out = head(flow, torch.tensor([[32.0, 32.0, 32.0, 24.0]]))
        >>> out.T_prev_curr.shape
        torch.Size([1, 4, 4])
    """

    def __init__(self, options: SolverOptions | None = None, magnitude_head: nn.Module | None = None) -> None:
        super().__init__()
        self.magnitude_head = magnitude_head
        self.options = options if options is not None else SolverOptions()
        self.last_info: GeometricSolveInfo | None = None

    #: the odometry runner passes per-pixel weights (e.g. the ground-truth validity mask)
    accepts_weights = True

    def forward(
        self,
        flow: torch.Tensor,
        intrinsics: torch.Tensor,
        scale: torch.Tensor | float | None = None,
        weights: torch.Tensor | None = None,
    ) -> PoseHeadOutput:
        """Relative pose of each flow field (see :func:`relative_pose_from_flow`).

        Args:
            flow: ``(B, 2, H, W)`` forward flow, pixels.
            intrinsics: ``(B, 4)`` ``[fx, fy, cx, cy]``.
            scale: translation length(s) in metres (float or ``(B,)``), or ``None``: the
                ``magnitude_head``'s length, or unit length without one.
            weights: ``(B, H, W)`` optional per-pixel weights.

        Returns:
            :class:`~evo_toolkit.pose.PoseHeadOutput`.
        """
        T, info = relative_pose_from_flow(flow, intrinsics, weights, self.options)
        self.last_info = info
        if scale is None and self.magnitude_head is not None:
            learned = self.magnitude_head(flow, intrinsics).T_prev_curr
            scale = torch.linalg.vector_norm(learned[:, :3, 3].to(T.dtype), dim=-1)
        if scale is not None:
            s = torch.as_tensor(scale, dtype=T.dtype, device=T.device).reshape(-1, 1)
            T = T.clone()
            T[:, :3, 3] = T[:, :3, 3] * s
        motion = matrix_to_motion(T)
        return PoseHeadOutput(raw=motion, motion=motion, T_prev_curr=T)

    def extra_repr(self) -> str:
        """Summarise the options."""
        return ", ".join(f"{k}={v}" for k, v in asdict(self.options).items())
