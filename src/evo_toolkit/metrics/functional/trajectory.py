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
from typing import Any, Literal

import numpy as np
import torch

from evo_toolkit.trajectory._se3 import as_float64, check_se3, relative_se3, rotation_angle
from evo_toolkit.trajectory.align import AlignmentError, AlignmentMode, align_poses
from evo_toolkit.trajectory.trajectory import Trajectory
from evo_toolkit.utils.checks import check_shape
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
        check_se3(P, name)
    return P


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
    s = torch.sort(e).values
    n = s.numel()
    median = s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])
    return {
        "rmse": math.sqrt(float((e * e).mean())),
        "mean": float(e.mean()),
        "median": float(median),
        "std": float(e.std(correction=0)),
        "min": float(s[0]),
        "max": float(s[-1]),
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
    P, _ = align_poses(P, Q, alignment, align_first_n)
    return torch.linalg.vector_norm(P[:, :3, 3] - Q[:, :3, 3], dim=-1)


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
    P = _poses(poses, "poses")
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
    steps = _step_lengths(P[:, :3, 3].cpu().numpy())
    if not all_pairs:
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


def relative_pose_errors(
    estimate: PoseInput,
    reference: PoseInput,
    delta: float = 1,
    unit: Literal["frames", "meters"] = "frames",
    all_pairs: bool = False,
    alignment: AlignmentMode = "none",
    rel_delta_tol: float = 0.1,
    pairs_from_reference: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-pair RPE: translation (P,) m, rotation (P,) deg, pairs (P, 2); see :func:`relative_pose_error`."""
    P, Q = _pair(estimate, reference)
    P, _ = align_poses(P, Q, alignment)
    pairs = rpe_pairs(Q if pairs_from_reference else P, delta, unit, all_pairs, rel_delta_tol)
    if pairs.shape[0] == 0:
        z = torch.zeros(0, dtype=torch.float64, device=P.device)
        return z, z.clone(), pairs
    i, j = pairs[:, 0].to(P.device), pairs[:, 1].to(P.device)
    E = relative_se3(relative_se3(Q[i], Q[j]), relative_se3(P[i], P[j]))
    trans = torch.linalg.vector_norm(E[:, :3, 3], dim=-1)
    rot = torch.rad2deg(rotation_angle(E[:, :3, :3]))
    return trans, rot, pairs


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
        estimate, reference, delta, unit, all_pairs, alignment, rel_delta_tol, pairs_from_reference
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
    P, _ = align_poses(P, Q, alignment)
    pairs = rpe_pairs(P, delta, "frames", all_pairs)
    i, j = pairs[:, 0].to(P.device), pairs[:, 1].to(P.device)
    Q_ij = relative_se3(Q[i], Q[j])
    E = relative_se3(Q_ij, relative_se3(P[i], P[j]))
    ref_motion = torch.linalg.vector_norm(Q_ij[:, :3, 3], dim=-1)
    keep = ref_motion >= float(min_ref_motion_m)
    if not bool(keep.any()):
        raise ValueError(
            f"no pair with reference motion >= {min_ref_motion_m} m for delta={delta} frames "
            f"({pairs.shape[0]} pairs before the guard)"
        )
    ratio = torch.linalg.vector_norm(E[keep, :3, 3], dim=-1) / ref_motion[keep]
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
        P, _ = align_poses(P, Q, "se3", align_first_n=n)
    elif alignment in ("sim3", "se3"):
        P, _ = align_poses(P, Q, alignment)
    else:
        raise ValueError(f"alignment must be 'se3_first_5s', 'sim3' or 'se3', got {alignment!r}")
    length = float(torch.linalg.vector_norm(Q[1:, :3, 3] - Q[:-1, :3, 3], dim=-1).sum())
    if not length > 0:
        raise ValueError("the reference path length is zero: the normalised APE is undefined")
    err = torch.linalg.vector_norm(P[:, :3, 3] - Q[:, :3, 3], dim=-1)
    return 100.0 * float(err.mean()) / length
