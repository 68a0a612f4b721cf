"""Trajectory metrics (functional): ATE, RPE, the seed's MPE and the HKU/DEVO normalised APE.

Every function takes an *associated* estimate and reference (same length, pose ``k`` <-> pose ``k``;
see :func:`evo_toolkit.trajectory.associate`) as :class:`~evo_toolkit.trajectory.Trajectory` objects or
``(N, 4, 4)`` camera-to-world poses (torch or numpy), and computes in float64 on the input's device.
The protocols follow ``docs/metrics.md`` §1-§7; evo 1.38 is the reference implementation the
tests agree with (to 1e-9). Arguments are ``estimate`` first, ``reference`` second (evo's CLI takes
the reference first; pass them by keyword when in doubt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from evo_toolkit.geometry.se3 import SE3_ATOL, as_float64, check_se3
from evo_toolkit.metrics.functional import _trajectory_kernels as _kernels
from evo_toolkit.trajectory.align import (
    AlignmentError,
    AlignmentMode,
    align_poses,
    umeyama_alignment,
    umeyama_from_moments,
)
from evo_toolkit.trajectory.trajectory import Trajectory
from evo_toolkit.utils.checks import check_shape, checks_enabled
from evo_toolkit.utils.errors import ShapeError

__all__ = [
    "absolute_trajectory_error",
    "absolute_translation_errors",
    "error_statistics",
    "mean_position_error",
    "normalized_ape",
    "relative_pose_error",
    "relative_pose_errors",
    "rpe_pairs",
]

PoseInput = Trajectory | torch.Tensor | np.ndarray
NormalizedAPEAlignment = Literal["se3_first_5s", "sim3", "se3"]
_STATS = ("rmse", "mean", "median", "std", "min", "max")


def _poses(x: PoseInput | Any, name: str) -> torch.Tensor:
    P = x.poses if isinstance(x, Trajectory) else as_float64(x, name)
    check_shape(P, "N 4 4", name)
    if not isinstance(x, Trajectory):
        _check_se3_fast(P, name)
    return P


def _components(P: torch.Tensor) -> torch.Tensor:
    """``(16, N)`` contiguous entries of ``(N, 4, 4)`` poses: row ``4 a + b`` holds ``P[:, a, b]``.

    The metrics below work on these rows: element-wise operations on long contiguous vectors are much
    faster than batched 3x3 products or reductions over the short strided matrix axes.
    """
    return P.reshape(-1, 16).transpose(0, 1).contiguous()


def _check_se3_fast(P: torch.Tensor, name: str) -> None:
    """:func:`~evo_toolkit.geometry.se3.check_se3` on ``(N, 4, 4)`` poses, element-wise on columns.

    The same tests (finite, last row, ``R^T R = I``, ``det R = 1`` within ``SE3_ATOL``) without batched
    3x3 products or determinants; any failure is handed to ``check_se3``, which raises its message.
    """
    if not checks_enabled() or P.shape[0] == 0:
        return
    if _kernels.usable(P):
        if not _kernels.se3_max_error(P) <= SE3_ATOL:
            check_se3(P, name)
        return
    c = _components(P)
    col = [(c[b], c[4 + b], c[8 + b]) for b in range(3)]

    def dot(u: tuple[torch.Tensor, ...], v: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    err = torch.maximum((c[12:15].abs().amax(dim=0)), (c[15] - 1.0).abs())
    for a, b in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)):
        err = torch.maximum(err, (dot(col[a], col[b]) - (1.0 if a == b else 0.0)).abs())
    c1, c2 = col[1], col[2]
    cross = (c1[1] * c2[2] - c1[2] * c2[1], c1[2] * c2[0] - c1[0] * c2[2], c1[0] * c2[1] - c1[1] * c2[0])
    err = torch.maximum(err, (dot(col[0], cross) - 1.0).abs())
    if not bool((err <= SE3_ATOL).all()) or not bool(torch.isfinite(c[(3, 7, 11), :]).all()):
        check_se3(P, name)


def _pair(estimate: PoseInput, reference: PoseInput) -> tuple[torch.Tensor, torch.Tensor]:
    P = _poses(estimate, "estimate")
    Q = _poses(reference, "reference").to(P.device)
    if P.shape[0] != Q.shape[0]:
        raise ShapeError(
            f"estimate has {P.shape[0]} poses and reference {Q.shape[0]}: associate them first "
            "(evo_toolkit.trajectory.associate)"
        )
    if P.shape[0] == 0:
        raise ValueError("estimate and reference are empty")
    return P, Q


def error_statistics(errors: torch.Tensor) -> dict[str, float]:
    """Summary statistics of an error vector, as evo computes them.

    rmse, mean, median (numpy's: the mean of the middle two for even counts), std (population,
    ``ddof=0``), min, max.

    Raises:
        ValueError: for an empty vector.
    """
    e = errors.reshape(-1).to(torch.float64)
    if e.numel() == 0:
        raise ValueError("no errors to summarise (empty error vector)")
    n = e.numel()
    # the middle order statistics by selection (O(n)), not a full sort
    a = e.detach().cpu().numpy()
    mid = np.partition(a, [n // 2 - 1, n // 2] if n > 1 else [0])
    median = float(mid[n // 2]) if n % 2 else 0.5 * (float(mid[n // 2 - 1]) + float(mid[n // 2]))
    return {
        "rmse": math.sqrt(float((e * e).mean())),
        "mean": float(e.mean()),
        "median": median,
        "std": float(e.std(correction=0)),
        "min": float(a.min()),
        "max": float(a.max()),
    }


# --------------------------------------------------------------------------------------- APE / ATE
def absolute_translation_errors(
    estimate: PoseInput,
    reference: PoseInput,
    alignment: AlignmentMode = "se3",
    align_first_n: int | None = None,
) -> torch.Tensor:
    """Per-pose translation errors ``|p_est,i - p_ref,i|`` (m) after the chosen alignment, ``(N,)`` float64.

    evo ``APE`` with ``PoseRelation.translation_part``; see :func:`absolute_trajectory_error`.
    """
    P, Q = _pair(estimate, reference)
    if alignment in ("se3", "sim3") and _kernels.usable(P, Q):
        n = _first_n(P, align_first_n)
        mx, my, cov, var = _kernels.position_moments(P, Q, n)
        R, t, scale = umeyama_from_moments(mx, my, cov, var, with_scale=alignment == "sim3")
        return _kernels.aligned_errors(P, Q, R, t, scale)  # one pass, no (N, 3) temporaries
    return torch.linalg.vector_norm(_aligned_positions(P, Q, alignment, align_first_n) - Q[:, :3, 3], dim=-1)


def _first_n(P: torch.Tensor, align_first_n: int | None) -> int:
    """How many poses the alignment is fitted on (all, or evo's ``--n_to_align``), checked."""
    n = P.shape[0] if align_first_n is None else int(align_first_n)
    if n < 2 or n > P.shape[0]:
        raise AlignmentError(f"align_first_n must be in [2, {P.shape[0]}], got {align_first_n}")
    return n


def _aligned_positions(
    P: torch.Tensor, Q: torch.Tensor, alignment: str, align_first_n: int | None = None
) -> torch.Tensor:
    """``(N, 3)`` estimate positions after :func:`~evo_toolkit.trajectory.align_poses` (positions only).

    The Umeyama modes move the positions only (``(s p) R^T + t``, the same expression as
    ``SimilarityTransform.apply``), so the orientations are not multiplied for nothing; the other
    modes (and every error) go through ``align_poses`` itself.
    """
    if alignment == "none":
        return P[:, :3, 3]
    if alignment not in ("se3", "sim3", "scale") or P.shape[0] == 0:
        return align_poses(P, Q, alignment, align_first_n)[0][:, :3, 3]  # type: ignore[arg-type]
    n = _first_n(P, align_first_n)
    R, t, scale = umeyama_alignment(P[:n, :3, 3], Q[:n, :3, 3], with_scale=alignment != "se3")
    if alignment == "scale":
        R = torch.eye(3, dtype=P.dtype, device=P.device)
        t = torch.zeros(3, dtype=P.dtype, device=P.device)
    return scale * P[:, :3, 3] @ R.transpose(0, 1) + t


def absolute_trajectory_error(
    estimate: PoseInput,
    reference: PoseInput,
    alignment: AlignmentMode = "se3",
    align_first_n: int | None = None,
) -> float:
    """Absolute trajectory error: RMSE of the position error after alignment, metres.

    Protocol: evo ``evo_ape`` with ``PoseRelation.translation_part`` and statistic ``rmse``.
    ``alignment="se3"`` is ``evo_ape -a`` (the seed's rigid/Horn ATE), ``"sim3"`` is ``-as`` (needed
    for monocular, up-to-scale estimates; DEVO reports 100x this in cm), ``"scale"`` is ``-s``,
    ``"origin"`` is ``--align_origin`` and ``"none"`` compares raw positions. The Umeyama fit uses
    positions only (all poses, or the first ``align_first_n``: evo's ``--n_to_align``). This is not
    TartanVO's ATE, whose scale maps the estimate up to the reference with a different estimator
    (equal only for a perfect fit).

    Args:
        estimate: associated estimate, :class:`Trajectory` or ``(N, 4, 4)``.
        reference: associated ground truth, same length.
        alignment: ``"none" | "se3" | "sim3" | "scale" | "origin"``.
        align_first_n: fit the alignment on the first ``n`` poses only (``None``: all).

    Returns:
        ATE in metres (Python float).

    Raises:
        ShapeError: on unequal lengths or bad shapes.
        AlignmentError: for a degenerate alignment (collinear or coincident positions).

    Example:
        >>> Q = torch.eye(4, dtype=torch.float64).repeat(4, 1, 1); Q[:, 0, 3] = torch.arange(4.0)
        >>> Q[:, 1, 3] = torch.tensor([0.0, 1.0, 0.0, 1.0])
        >>> P = Q.clone(); P[:, :3, 3] *= 0.5   # half-scale copy
        >>> round(absolute_trajectory_error(P, Q, alignment="sim3"), 12)
        0.0
    """
    e = absolute_translation_errors(estimate, reference, alignment, align_first_n)
    return math.sqrt(float((e * e).mean()))


# ------------------------------------------------------------------------------------------- RPE
def _step_lengths(p: np.ndarray) -> np.ndarray:
    return np.linalg.norm(p[1:] - p[:-1], axis=1)


def rpe_pairs(
    poses: PoseInput,
    delta: float,
    unit: Literal["frames", "meters"] = "frames",
    all_pairs: bool = False,
    rel_delta_tol: float = 0.1,
) -> torch.Tensor:
    """Index pairs ``(i, j)`` of the RPE, chosen on ``poses`` as evo's ``filters`` do.

    - ``frames``, consecutive: ids ``0, delta, 2 delta, ...``; pairs of neighbouring ids (non-overlapping).
    - ``frames``, ``all_pairs``: every ``(i, i + delta)`` (sliding window, ``N - delta`` pairs).
    - ``meters``, consecutive: walk along the path from pose 0, cut a new id when the distance
      accumulated since the last id reaches ``delta``; pairs of neighbouring ids.
    - ``meters``, ``all_pairs``: for each ``i``, the ``j > i`` whose path distance from ``i`` is
      nearest to ``delta`` (earliest on ties), kept if within ``delta * rel_delta_tol``. Vectorised
      with a binary search on the (non-decreasing) accumulated distance instead of evo's O(N^2) scan.

    Args:
        poses: ``(N, 4, 4)`` poses or a :class:`Trajectory` (normally the estimate).
        delta: pair distance, frames (integer >= 1) or metres (> 0).
        unit: ``"frames"`` or ``"meters"``.
        all_pairs: sliding (all) pairs instead of consecutive ones.
        rel_delta_tol: relative tolerance of the ``meters`` + ``all_pairs`` mode.

    Returns:
        ``(P, 2)`` int64 CPU tensor of pairs (``P`` may be 0).

    Raises:
        ValueError: for an unknown unit or a bad ``delta``.
    """
    return _rpe_pairs(_poses(poses, "poses"), delta, unit, all_pairs, rel_delta_tol)


def _rpe_pairs(
    P: torch.Tensor, delta: float, unit: str, all_pairs: bool, rel_delta_tol: float = 0.1
) -> torch.Tensor:
    """:func:`rpe_pairs` on validated ``(N, 4, 4)`` poses."""
    n = P.shape[0]
    if unit == "frames":
        if float(delta) != int(delta) or int(delta) < 1:
            raise ValueError(f"delta must be an integer >= 1 for unit='frames', got {delta}")
        d = int(delta)
        if all_pairs:
            i = np.arange(max(n - d, 0))
            return torch.from_numpy(np.stack((i, i + d), axis=1).astype(np.int64))
        ids = np.arange(0, n, d)
        return torch.from_numpy(np.stack((ids[:-1], ids[1:]), axis=1).astype(np.int64))
    if unit != "meters":
        raise ValueError(f"unit must be 'frames' or 'meters', got {unit!r}")
    delta = float(delta)
    if not delta > 0:
        raise ValueError(f"delta must be > 0 for unit='meters', got {delta}")
    if n < 2:
        return torch.zeros(0, 2, dtype=torch.int64)
    steps = _kernels.step_lengths(P) if _kernels.usable(P) else _step_lengths(P[:, :3, 3].cpu().numpy())
    if not all_pairs:
        if _kernels.available():
            a = _kernels.path_ids(steps, delta)  # the same sequential accumulation, compiled
        else:
            ids = [0]
            acc = 0.0
            for k, step in enumerate(steps.tolist(), start=1):
                acc += step
                if acc >= delta:
                    ids.append(k)
                    acc = 0.0
            a = np.asarray(ids, dtype=np.int64)
        return torch.from_numpy(np.stack((a[:-1], a[1:]), axis=1))
    s = np.concatenate(([0.0], np.cumsum(steps)))
    tol = delta * float(rel_delta_tol)
    i = np.arange(n - 1)
    k = np.searchsorted(s, s[i] + delta, side="left")  # first index with s >= s_i + delta (k > i)
    k = np.maximum(k, i + 1)
    # lower candidate: the first index of the plateau holding s[k - 1], but after i
    lo = np.maximum(np.searchsorted(s, s[np.maximum(k - 1, 0)], side="left"), i + 1)
    has_lo = k - 1 >= i + 1
    up = np.minimum(k, n - 1)
    has_up = k <= n - 1
    err_lo = np.where(has_lo, np.abs((s[lo] - s[i]) - delta), np.inf)
    err_up = np.where(has_up, np.abs((s[up] - s[i]) - delta), np.inf)
    j = np.where(err_lo <= err_up, lo, up)
    err = np.minimum(err_lo, err_up)
    keep = err <= tol
    return torch.from_numpy(np.stack((i[keep], j[keep]), axis=1).astype(np.int64))


@dataclass(frozen=True)
class _RpeOptions:
    """The pair-selection options of :func:`relative_pose_error` (documented there)."""

    all_pairs: bool = False
    alignment: AlignmentMode = "none"
    rel_delta_tol: float = 0.1
    pairs_from_reference: bool = False


def relative_pose_errors(
    estimate: PoseInput,
    reference: PoseInput,
    delta: float = 1,
    unit: Literal["frames", "meters"] = "frames",
    **options: Any,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-pair RPE: translation (P,) m, rotation (P,) deg, pairs (P, 2).

    The values behind :func:`relative_pose_error`, with its arguments; ``options`` are its
    ``all_pairs``, ``alignment``, ``rel_delta_tol`` and ``pairs_from_reference`` (by name; another name
    raises ``TypeError``).
    """
    opts = _RpeOptions(**options)
    P, Q = _pair(estimate, reference)
    if opts.alignment != "none":
        P, _ = align_poses(P, Q, opts.alignment)
    pairs = _rpe_pairs(Q if opts.pairs_from_reference else P, delta, unit, opts.all_pairs, opts.rel_delta_tol)
    if pairs.shape[0] == 0:
        z = torch.zeros(0, dtype=torch.float64, device=P.device)
        return z, z.clone(), pairs
    trans, rot, _ = _pair_errors(P, Q, pairs, rotation=True)
    return trans, rot, pairs


def _pair_errors(
    P: torch.Tensor, Q: torch.Tensor, pairs: torch.Tensor, rotation: bool
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """Translation (m), rotation (deg) of ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``, ``|trans(Q_i^-1 Q_j)|``.

    Without forming 4x4 products: ``trans(E_ij) = R_dQ^T (t_dP - t_dQ)``, so its norm is
    ``|t_dP - t_dQ|`` with ``t_dP = R_Pi^T (p_Pj - p_Pi)``; and ``R(E_ij)`` is conjugate (by
    ``R_Qj``) to ``M = C_i C_j^T`` with ``C_k = R_Qk R_Pk^T``, hence has the same angle, read from its
    trace and skew part as :func:`~evo_toolkit.geometry.se3.rotation_angle` does
    (``atan2(|vee(M - M^T)| / 2, (tr M - 1) / 2)``). Everything runs on ``(P,)`` vectors.

    Returns:
        ``(P,)`` translation errors, ``(P,)`` rotation errors in degrees (``None`` unless
        ``rotation``) and ``(P,)`` reference motions, float64.
    """
    if _kernels.usable(P, Q):
        trans, rot, ref_motion = _kernels.pair_errors(P, Q, pairs, rotation)
        return trans, None if rot is None else torch.rad2deg(rot), ref_motion
    i, j = pairs[:, 0].to(P.device), pairs[:, 1].to(P.device)
    cp, cq = _components(P), _components(Q)
    cpi, cqi = cp[:, i], cq[:, i]
    dpos_p = cp[(3, 7, 11), :][:, j] - cpi[(3, 7, 11), :]
    dpos_q = cq[(3, 7, 11), :][:, j] - cqi[(3, 7, 11), :]

    def rotate_inverse(c: torch.Tensor, d: torch.Tensor) -> torch.Tensor:  # R^T d, R = rows of c
        return torch.stack([c[a] * d[0] + c[4 + a] * d[1] + c[8 + a] * d[2] for a in range(3)])

    d = rotate_inverse(cpi, dpos_p) - rotate_inverse(cqi, dpos_q)
    trans = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    dq = rotate_inverse(cqi, dpos_q)
    ref_motion = (dq[0] * dq[0] + dq[1] * dq[1] + dq[2] * dq[2]).sqrt()
    if not rotation:
        return trans, None, ref_motion

    def rot_products(c_q: torch.Tensor, c_p: torch.Tensor) -> list[list[torch.Tensor]]:  # C = R_Q R_P^T
        return [[c_q[4 * a] * c_p[4 * b] + c_q[4 * a + 1] * c_p[4 * b + 1] + c_q[4 * a + 2] * c_p[4 * b + 2]
                 for b in range(3)] for a in range(3)]

    if 2 * pairs.shape[0] < P.shape[0]:
        ci, cj = rot_products(cqi, cpi), rot_products(cq[:, j], cp[:, j])
    else:
        c_all = torch.stack([torch.stack(r) for r in rot_products(cq, cp)])  # (3, 3, N)
        gi, gj = c_all[:, :, i], c_all[:, :, j]
        ci = [[gi[a, b] for b in range(3)] for a in range(3)]
        cj = [[gj[a, b] for b in range(3)] for a in range(3)]

    def m(a: int, b: int) -> torch.Tensor:  # entry (a, b) of M = C_i C_j^T
        return ci[a][0] * cj[b][0] + ci[a][1] * cj[b][1] + ci[a][2] * cj[b][2]

    v0, v1, v2 = m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)
    sin = 0.5 * (v0 * v0 + v1 * v1 + v2 * v2).sqrt()
    cos = 0.5 * (m(0, 0) + m(1, 1) + m(2, 2) - 1.0)
    return trans, torch.rad2deg(torch.atan2(sin, cos)), ref_motion


def relative_pose_error(
    estimate: PoseInput,
    reference: PoseInput,
    delta: float = 1,
    unit: Literal["frames", "meters"] = "frames",
    all_pairs: bool = False,
    alignment: AlignmentMode = "none",
    rel_delta_tol: float = 0.1,
    pairs_from_reference: bool = False,
) -> dict[str, Any]:
    """Relative pose error statistics, translation (m) and rotation (deg), as ``evo_rpe``.

    Protocol: evo ``RPE`` (TUM RGB-D definition) ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` over the
    pairs of :func:`rpe_pairs` chosen on the estimate (or the reference with
    ``pairs_from_reference``); translation = ``|trans(E_ij)|`` (``PoseRelation.translation_part``,
    evo_rpe's default), rotation = ``angle(R(E_ij))`` in degrees (``rotation_angle_deg``). RPE is
    invariant to a rigid change of world frame but not to scale: for up-to-scale estimates use
    ``alignment="sim3"`` (``evo_rpe -as``) or ``"scale"``. Not TartanVO's random-pair RPE, which is
    unseeded and not reproducible.

    Args:
        estimate: associated estimate.
        reference: associated ground truth.
        delta: pair distance in ``unit`` (frames: integer).
        unit: ``"frames"`` or ``"meters"`` (evo's ``-u f`` / ``-u m``; seconds are not supported by evo).
        all_pairs: all (sliding) pairs instead of consecutive ones (evo's ``--all_pairs``).
        alignment: applied to the estimate before the pairs are chosen (evo_rpe ``-a`` / ``-as``).
        rel_delta_tol: tolerance of ``meters`` + ``all_pairs`` (evo's default 0.1).
        pairs_from_reference: choose the pairs on the reference (evo's ``--pairs_from_reference``).

    Returns:
        ``{"trans": stats in metres, "rot": stats in degrees, "num_pairs": int}``, each ``stats`` a dict
        ``{"rmse", "mean", "median", "std", "min", "max"}`` of floats (see :func:`error_statistics`).

    Raises:
        ShapeError: on unequal lengths.
        ValueError: if no pair satisfies ``delta`` (for example ``delta`` longer than the trajectory).
    """
    trans, rot, pairs = relative_pose_errors(
        estimate,
        reference,
        delta,
        unit,
        all_pairs=all_pairs,
        alignment=alignment,
        rel_delta_tol=rel_delta_tol,
        pairs_from_reference=pairs_from_reference,
    )
    if pairs.shape[0] == 0:
        raise ValueError(
            f"no RPE pairs for delta={delta} {unit} (all_pairs={all_pairs}): is the trajectory too short?"
        )
    return {"trans": error_statistics(trans), "rot": error_statistics(rot), "num_pairs": int(pairs.shape[0])}


# ------------------------------------------------------------------------------------------- MPE
def mean_position_error(
    estimate: PoseInput,
    reference: PoseInput,
    delta: int = 1,
    all_pairs: bool = False,
    alignment: AlignmentMode = "none",
    min_ref_motion_m: float = 1e-6,
) -> float:
    """The seed document's relative mean position error, percent of the distance travelled over ``delta``.

    ``MPE = 100 / |S| * sum_{(i, j) in S} |trans(E_ij)| / |trans(Q_i^-1 Q_j)|`` with
    ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` (evo's RPE error, eq. 2.3-2.5 of the seed) and
    ``j = i + delta`` frames. ``S`` = consecutive non-overlapping pairs ``(0, d), (d, 2d), ...`` or,
    with ``all_pairs``, every ``(i, i + d)``. The ratio is dimensionless (the "/m" of "%/m" is
    nominal). Pairs whose reference motion is below ``min_ref_motion_m`` are left out (the ratio is
    undefined there); this guard is ours, the seed does not state one. Very sensitive at small
    ``delta``. This is NOT the "MPE %/m" of the ESVO/EVO/HKU comparison tables: that is
    :func:`normalized_ape`.

    Args:
        estimate: associated estimate.
        reference: associated ground truth.
        delta: pair distance in frames (>= 1).
        all_pairs: sliding pairs instead of consecutive ones.
        alignment: applied first; ``"sim3"`` or ``"scale"`` for up-to-scale estimates (a rigid
            alignment does not change the value).
        min_ref_motion_m: smallest reference displacement of a pair to be counted, metres.

    Returns:
        MPE in percent (Python float).

    Raises:
        ValueError: if no pair is left.
    """
    P, Q = _pair(estimate, reference)
    if alignment != "none":
        P, _ = align_poses(P, Q, alignment)
    pairs = _rpe_pairs(P, delta, "frames", all_pairs)
    trans, _, ref_motion = _pair_errors(P, Q, pairs, rotation=False)
    keep = ref_motion >= float(min_ref_motion_m)
    if not bool(keep.any()):
        raise ValueError(
            f"no pair with reference motion >= {min_ref_motion_m} m for delta={delta} frames "
            f"({pairs.shape[0]} pairs before the guard)"
        )
    ratio = trans[keep] / ref_motion[keep]
    return 100.0 * float(ratio.mean())


# ------------------------------------------------------------------------------ normalised APE
def normalized_ape(
    estimate: PoseInput,
    reference: PoseInput,
    alignment: NormalizedAPEAlignment = "sim3",
    timestamps_us: torch.Tensor | np.ndarray | None = None,
    align_window_s: float = 5.0,
) -> float:
    """Mean position error after alignment divided by the ground-truth path length, percent ("MPE %/m").

    The quantity of the ESVO / EVO / ESVIO / PL-EVIO / HKU comparison tables ("0.24 means 0.24 m mean
    error per 100 m"): ``100 * mean_i |p_est,i - p_ref,i| / L_ref`` with ``L_ref`` the reference's
    total path length.

    - ``"sim3"`` (the default; DEVO ``eval_utils``): Sim(3) Umeyama on all poses.
    - ``"se3_first_5s"`` (arclab-hku ``Results_for_comparison.md``): SE(3) Umeyama fitted on the poses
      within the first ``align_window_s`` seconds (``t - t_0 <= 5 s``, reference clock) and applied to
      all; needs metric-scale estimates.
    - ``"se3"``: SE(3) Umeyama on all poses.

    Args:
        estimate: associated estimate.
        reference: associated ground truth.
        alignment: see above.
        timestamps_us: ``(N,)`` µs stamps for ``"se3_first_5s"`` when plain poses are given (taken
            from ``reference``, else ``estimate``, when they are :class:`Trajectory` objects).
        align_window_s: length of the alignment window, seconds.

    Returns:
        Normalised APE in percent (Python float).

    Raises:
        ValueError: for an unknown alignment, missing timestamps, or a zero-length reference path.
        AlignmentError: if the alignment window holds fewer than 2 poses or a degenerate set.
    """
    P, Q = _pair(estimate, reference)
    if alignment == "se3_first_5s":
        if timestamps_us is None:
            src = reference if isinstance(reference, Trajectory) else estimate
            if not isinstance(src, Trajectory):
                raise ValueError(
                    "alignment='se3_first_5s' needs timestamps: pass Trajectory objects or timestamps_us"
                )
            timestamps_us = src.timestamps_us
        ts = torch.as_tensor(np.asarray(torch.as_tensor(timestamps_us).cpu()), dtype=torch.int64)
        if ts.shape != (P.shape[0],):
            raise ShapeError(f"timestamps_us: expected shape ({P.shape[0]},), got {tuple(ts.shape)}")
        n = int(((ts - ts[0]) <= round(float(align_window_s) * 1e6)).sum())
        if n < 2:
            raise AlignmentError(f"only {n} pose(s) within the first {align_window_s} s: cannot align")
        p = _aligned_positions(P, Q, "se3", n)
    elif alignment in ("sim3", "se3"):
        p = _aligned_positions(P, Q, alignment)
    else:
        raise ValueError(f"alignment must be 'se3_first_5s', 'sim3' or 'se3', got {alignment!r}")
    length = float(torch.linalg.vector_norm(Q[1:, :3, 3] - Q[:-1, :3, 3], dim=-1).sum())
    if not length > 0:
        raise ValueError("the reference path length is zero: the normalised APE is undefined")
    err = torch.linalg.vector_norm(p - Q[:, :3, 3], dim=-1)
    return 100.0 * float(err.mean()) / length
