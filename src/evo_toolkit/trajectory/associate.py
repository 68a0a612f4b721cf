"""Timestamp association of an estimated and a reference trajectory (nearest stamp, as evo's sync)."""

from __future__ import annotations

import numpy as np
import torch

from evo_toolkit.trajectory.trajectory import Trajectory
from evo_toolkit.utils.errors import EvoToolkitError

__all__ = ["AssociationError", "associate", "matching_time_indices"]


class AssociationError(EvoToolkitError, ValueError):
    """No (or not enough) timestamps of two trajectories could be matched."""


def matching_time_indices(
    stamps_1: np.ndarray | torch.Tensor,
    stamps_2: np.ndarray | torch.Tensor,
    max_diff_us: int,
    offset_2_us: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """For each stamp of ``stamps_1``, the index of the nearest stamp of ``stamps_2 + offset_2_us``.

    The rule of evo's ``sync.matching_time_indices``: a match is kept when the time difference is at
    most ``max_diff_us``; when two neighbours are equally near, the earlier one wins. Both inputs must be
    sorted (our trajectories always are). Vectorised with ``searchsorted``; exact integer arithmetic.

    Returns:
        ``(idx_1, idx_2)``, two int64 arrays of equal length (``idx_2`` may repeat).
    """
    s1 = np.asarray(torch.as_tensor(stamps_1).cpu(), dtype=np.int64)
    s2 = np.asarray(torch.as_tensor(stamps_2).cpu(), dtype=np.int64) + np.int64(offset_2_us)
    if s1.size == 0 or s2.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    upper = np.clip(np.searchsorted(s2, s1, side="right"), 0, s2.size - 1)
    lower = np.clip(upper - 1, 0, s2.size - 1)
    d_up = np.abs(s2[upper] - s1)
    d_lo = np.where(upper > 0, np.abs(s1 - s2[lower]), np.iinfo(np.int64).max)
    best = np.where(d_lo <= d_up, lower, upper)
    diff = np.minimum(d_lo, d_up)
    keep = diff <= int(max_diff_us)
    return np.nonzero(keep)[0].astype(np.int64), best[keep].astype(np.int64)


def associate(
    estimate: Trajectory,
    reference: Trajectory,
    max_diff_us: int = 10_000,
    offset_us: int = 0,
) -> tuple[Trajectory, Trajectory]:
    """Match the poses of two trajectories by nearest timestamp; return the matched subsets.

    The protocol of evo's ``sync.associate_trajectories`` with ``SyncMethod.nearest_time`` (no
    interpolation), evo called as ``(reference, estimate)``: for every stamp of the trajectory with
    *fewer* poses (the estimate when both are equally long), the nearest stamp of the other one is
    taken, kept if ``|t_est + offset_us - t_ref| <= max_diff_us``; unmatched poses are dropped. evo's
    default ``max_diff`` is 0.01 s = 10 000 µs; DEVO uses 1 s.

    Deviation from evo: evo can match one pose of the longer trajectory to several poses of the
    shorter one, which duplicates it. Our trajectories have unique timestamps, so when that happens
    only the pair with the smallest time difference is kept (the earlier one on a tie). Without such
    collisions the result is exactly evo's.

    Args:
        estimate: the estimated trajectory.
        reference: the ground-truth trajectory.
        max_diff_us: the largest accepted time difference, µs (>= 0).
        offset_us: added to the estimate's timestamps for the matching only (evo's ``t_offset``);
            both results keep their own timestamps.

    Returns:
        ``(estimate', reference')``: new trajectories of equal length, pose ``k`` of one matched to
        pose ``k`` of the other.

    Raises:
        ValueError: if ``max_diff_us`` is negative.
        AssociationError: if no timestamps match.
    """
    if int(max_diff_us) < 0:
        raise ValueError(f"max_diff_us must be >= 0, got {max_diff_us}")
    est_longer = len(estimate) > len(reference)
    short, long_ = (reference, estimate) if est_longer else (estimate, reference)
    # offset is applied to the estimate: t_est + offset ~ t_ref.
    off = int(offset_us) if est_longer else -int(offset_us)
    i_short, i_long = matching_time_indices(short.timestamps_us, long_.timestamps_us, max_diff_us, off)
    if i_short.size == 0:
        raise AssociationError(
            f"no matching timestamps between estimate ({len(estimate)} poses) and reference "
            f"({len(reference)} poses) with max_diff_us={max_diff_us} and offset_us={offset_us}"
        )
    if i_long.size > 1 and np.any(i_long[1:] == i_long[:-1]):
        s_short = short.timestamps_us.cpu().numpy()[i_short]
        s_long = long_.timestamps_us.cpu().numpy()[i_long] + off
        diff = np.abs(s_short - s_long)
        # i_long is non-decreasing: order by (i_long, diff, i_short) and keep the first of every run.
        order = np.lexsort((i_short, diff, i_long))
        first = np.ones(order.size, dtype=bool)
        first[1:] = i_long[order][1:] != i_long[order][:-1]
        kept = np.sort(order[first])
        i_short, i_long = i_short[kept], i_long[kept]
    dev = short.device
    a = short[torch.from_numpy(i_short).to(dev)]
    b = long_[torch.from_numpy(i_long).to(long_.device)]
    return (b, a) if est_longer else (a, b)
