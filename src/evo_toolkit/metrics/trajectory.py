"""Trajectory metrics as torchmetrics classes that accumulate whole trajectories.

``update(estimate, reference, sequence=0)`` stores timestamps and poses of both trajectories (list
states reduced with ``dist_reduce_fx="cat"``); a sequence may arrive in several chunks, from several
processes, in any order. ``compute()`` groups the rows by sequence, sorts them by time, associates
estimate and reference (the explicit step: exact timestamps by default, or evo's nearest-stamp
association with ``max_diff_us``), evaluates the functional metric per sequence and returns the mean
over sequences (every sequence weighs the same); :meth:`compute_per_sequence` gives the individual
values. Repeated rows with one timestamp (for example padding of a distributed sampler) are kept once.
"""

from __future__ import annotations

import zlib
from typing import Any, Literal

import torch
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from evo_toolkit.metrics.functional.trajectory import (
    NormalizedAPEAlignment,
    absolute_trajectory_error,
    mean_position_error,
    normalized_ape,
    relative_pose_error,
)
from evo_toolkit.trajectory.align import AlignmentMode
from evo_toolkit.trajectory.associate import associate
from evo_toolkit.trajectory.trajectory import Trajectory

__all__ = [
    "AbsoluteTrajectoryError",
    "MeanPositionError",
    "NormalizedAPE",
    "RelativePoseError",
    "sequence_id",
]


def sequence_id(sequence: int | str) -> int:
    """A process-independent integer id of a sequence: the int itself, or CRC-32 of a name."""
    if isinstance(sequence, bool) or not isinstance(sequence, (int, str)):
        raise TypeError(f"sequence must be an int or a str, got {type(sequence).__name__}")
    return int(sequence) if isinstance(sequence, int) else zlib.crc32(sequence.encode("utf-8"))


def _unique_sorted(ts: torch.Tensor, poses: torch.Tensor) -> Trajectory:
    order = torch.argsort(ts, stable=True)
    ts, poses = ts[order], poses[order]
    keep = torch.ones_like(ts, dtype=torch.bool)
    keep[1:] = ts[1:] != ts[:-1]
    return Trajectory(ts[keep], poses[keep])


class _TrajectoryMetric(Metric):
    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    def __init__(self, max_diff_us: int | None = None, offset_us: int = 0, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if max_diff_us is not None and int(max_diff_us) < 0:
            raise ValueError(f"max_diff_us must be >= 0 or None, got {max_diff_us}")
        self.max_diff_us = None if max_diff_us is None else int(max_diff_us)
        self.offset_us = int(offset_us)
        self._names: dict[int, str] = {}
        for side in ("est", "ref"):
            self.add_state(f"{side}_t", default=[], dist_reduce_fx="cat")
            self.add_state(f"{side}_poses", default=[], dist_reduce_fx="cat")
            self.add_state(f"{side}_seq", default=[], dist_reduce_fx="cat")

    def update(self, estimate: Trajectory, reference: Trajectory, sequence: int | str = 0) -> None:
        """Store (a chunk of) one sequence's estimated and reference trajectory.

        Args:
            estimate: estimated poses with their timestamps.
            reference: ground truth with its timestamps (need not be associated yet).
            sequence: the sequence this chunk belongs to (int, or a name hashed with CRC-32).
        """
        for name, tr in (("estimate", estimate), ("reference", reference)):
            if not isinstance(tr, Trajectory):
                raise TypeError(f"{name} must be a Trajectory, got {type(tr).__name__}")
        sid = sequence_id(sequence)
        if isinstance(sequence, str):
            self._names[sid] = sequence
        dev = self.device
        for side, tr in (("est", estimate), ("ref", reference)):
            getattr(self, f"{side}_t").append(tr.timestamps_us.to(dev))
            getattr(self, f"{side}_poses").append(tr.poses.to(dev))
            getattr(self, f"{side}_seq").append(torch.full((len(tr),), sid, dtype=torch.int64, device=dev))

    def _pairs(self) -> dict[int, tuple[Trajectory, Trajectory]]:
        if not self.est_t:  # type: ignore[attr-defined]
            raise ValueError(f"{type(self).__name__}.compute() called before any update()")
        cols = {k: dim_zero_cat(getattr(self, k)) for k in
                ("est_t", "est_poses", "est_seq", "ref_t", "ref_poses", "ref_seq")}
        out = {}
        for sid in sorted(set(cols["est_seq"].tolist())):
            me, mr = cols["est_seq"] == sid, cols["ref_seq"] == sid
            est = _unique_sorted(cols["est_t"][me], cols["est_poses"][me])
            ref = _unique_sorted(cols["ref_t"][mr], cols["ref_poses"][mr])
            if self.max_diff_us is None:
                if not torch.equal(est.timestamps_us, ref.timestamps_us):
                    raise ValueError(
                        f"sequence {self._names.get(sid, sid)}: estimate and reference timestamps differ; "
                        "associate them first or construct the metric with max_diff_us"
                    )
            else:
                est, ref = associate(est, ref, max_diff_us=self.max_diff_us, offset_us=self.offset_us)
            out[sid] = (est, ref)
        return out

    def _value(self, estimate: Trajectory, reference: Trajectory) -> dict[str, float]:
        raise NotImplementedError

    def _sync_dist(self, dist_sync_fn: Any = None, process_group: Any = None) -> None:
        """Torchmetrics' state sync, plus the sequence names every process has seen."""
        from evo_toolkit.metrics.comparison import gather_names

        kwargs = {"dist_sync_fn": dist_sync_fn} if dist_sync_fn is not None else {}
        super()._sync_dist(process_group=process_group, **kwargs)
        self._names = gather_names(self._names, process_group)

    def merge_state(self, incoming_state: dict[str, Any] | Metric) -> None:
        """Merge (torchmetrics') another instance's states, plus the sequence names it has seen."""
        super().merge_state(incoming_state)
        if isinstance(incoming_state, _TrajectoryMetric):
            self._names.update(incoming_state._names)

    def _per_sequence(self) -> dict[int | str, dict[str, float]]:
        return {self._names.get(s, s): self._value(e, r) for s, (e, r) in self._pairs().items()}

    def compute_per_sequence(self) -> dict[int | str, dict[str, float]]:
        """``{sequence: {key: value}}``, states and sequence names gathered over processes first."""
        if self._is_synced:
            return self._per_sequence()
        with self.sync_context(dist_sync_fn=self.dist_sync_fn, should_sync=self._to_sync):
            return self._per_sequence()

    def _mean(self) -> dict[str, torch.Tensor]:
        per = list(self._per_sequence().values())
        return {k: torch.tensor(sum(p[k] for p in per) / len(per), dtype=torch.float64) for k in per[0]}


class AbsoluteTrajectoryError(_TrajectoryMetric):
    """ATE: RMSE of the position error after alignment, metres (evo ``evo_ape``).

    See :func:`~evo_toolkit.metrics.functional.absolute_trajectory_error`.

    Args:
        alignment: ``"se3"`` (evo ``-a``), ``"sim3"`` (``-as``, monocular), ``"scale"``, ``"origin"``,
            ``"none"``.
        align_first_n: fit the alignment on the first ``n`` poses only.
        max_diff_us: ``None``: timestamps must match exactly; else evo's nearest-stamp association.
        offset_us: time offset added to the estimate for the association.

    Attributes:
        key: ``"ate_{alignment}_m"`` (``"_first{n}"`` inserted with ``align_first_n``), e.g. ``ate_sim3_m``.
    """

    def __init__(
        self,
        alignment: AlignmentMode = "se3",
        align_first_n: int | None = None,
        max_diff_us: int | None = None,
        offset_us: int = 0,
        **kwargs: Any,
    ) -> None:
        super().__init__(max_diff_us, offset_us, **kwargs)
        if alignment not in ("none", "se3", "sim3", "origin", "scale"):
            raise ValueError(f"alignment must be one of none/se3/sim3/origin/scale, got {alignment!r}")
        self.alignment = alignment
        self.align_first_n = align_first_n
        self.key = f"ate_{alignment}" + (f"_first{align_first_n}" if align_first_n else "") + "_m"

    def _value(self, estimate: Trajectory, reference: Trajectory) -> dict[str, float]:
        return {self.key: absolute_trajectory_error(estimate, reference, self.alignment, self.align_first_n)}

    def compute(self) -> torch.Tensor:
        """Mean over sequences of the per-sequence ATE (float64 scalar, metres)."""
        return self._mean()[self.key]


class MeanPositionError(_TrajectoryMetric):
    """The seed's relative MPE in percent (see :func:`~evo_toolkit.metrics.functional.mean_position_error`).

    Not the "MPE %/m" of the ESVO/EVO comparison tables; that one is :class:`NormalizedAPE`.

    Args:
        delta: pair distance, frames.
        all_pairs: sliding pairs instead of consecutive ones.
        alignment: applied first (``"sim3"`` for up-to-scale estimates).
        min_ref_motion_m: pairs with less reference motion are left out.
        max_diff_us: association (see :class:`AbsoluteTrajectoryError`).
        offset_us: association time offset.

    Attributes:
        key: ``"mpe_d{delta}[_all]_{alignment}_pct"``.
    """

    def __init__(
        self,
        delta: int = 1,
        all_pairs: bool = False,
        alignment: AlignmentMode = "none",
        min_ref_motion_m: float = 1e-6,
        max_diff_us: int | None = None,
        offset_us: int = 0,
        **kwargs: Any,
    ) -> None:
        super().__init__(max_diff_us, offset_us, **kwargs)
        if int(delta) < 1:
            raise ValueError(f"delta must be >= 1 frame, got {delta}")
        self.delta, self.all_pairs, self.alignment = int(delta), bool(all_pairs), alignment
        self.min_ref_motion_m = float(min_ref_motion_m)
        self.key = f"mpe_d{self.delta}{'_all' if all_pairs else ''}_{alignment}_pct"

    def _value(self, estimate: Trajectory, reference: Trajectory) -> dict[str, float]:
        v = mean_position_error(
            estimate, reference, self.delta, self.all_pairs, self.alignment, self.min_ref_motion_m
        )
        return {self.key: v}

    def compute(self) -> torch.Tensor:
        """Mean over sequences, percent."""
        return self._mean()[self.key]


class RelativePoseError(_TrajectoryMetric):
    """RPE translation (m) and rotation (deg) statistics, as ``evo_rpe``.

    See :func:`~evo_toolkit.metrics.functional.relative_pose_error`. ``compute()`` returns a dict
    ``{f"{key}_trans_{stat}_m", f"{key}_rot_{stat}_deg"}`` for stat in rmse/mean/median/std/min/max,
    each the mean over sequences.

    Args:
        delta: pair distance in ``unit``.
        unit: ``"frames"`` or ``"meters"``.
        all_pairs: sliding pairs.
        alignment: applied before the pairs are chosen (``"sim3"`` for monocular).
        rel_delta_tol: tolerance of ``meters`` + ``all_pairs``.
        max_diff_us: association (see :class:`AbsoluteTrajectoryError`).
        offset_us: association time offset.

    Attributes:
        key: ``"rpe_d{delta}{f|m}[_all][_{alignment}]"``, e.g. ``rpe_d1f``.
    """

    def __init__(
        self,
        delta: float = 1,
        unit: Literal["frames", "meters"] = "frames",
        all_pairs: bool = False,
        alignment: AlignmentMode = "none",
        rel_delta_tol: float = 0.1,
        max_diff_us: int | None = None,
        offset_us: int = 0,
        **kwargs: Any,
    ) -> None:
        super().__init__(max_diff_us, offset_us, **kwargs)
        if unit not in ("frames", "meters"):
            raise ValueError(f"unit must be 'frames' or 'meters', got {unit!r}")
        self.delta, self.unit, self.all_pairs, self.alignment = delta, unit, bool(all_pairs), alignment
        self.rel_delta_tol = float(rel_delta_tol)
        self.key = (
            f"rpe_d{float(delta):g}{'f' if unit == 'frames' else 'm'}"
            + ("_all" if all_pairs else "")
            + ("" if alignment == "none" else f"_{alignment}")
        )

    def _value(self, estimate: Trajectory, reference: Trajectory) -> dict[str, float]:
        r = relative_pose_error(
            estimate, reference, self.delta, self.unit, self.all_pairs, self.alignment, self.rel_delta_tol
        )
        out = {f"{self.key}_trans_{k}_m": v for k, v in r["trans"].items()}
        out.update({f"{self.key}_rot_{k}_deg": v for k, v in r["rot"].items()})
        return out

    def compute(self) -> dict[str, torch.Tensor]:
        """Mean over sequences of every statistic."""
        return self._mean()


class NormalizedAPE(_TrajectoryMetric):
    """HKU/DEVO "MPE %/m": mean APE after alignment / GT path length, percent.

    See :func:`~evo_toolkit.metrics.functional.normalized_ape`; comparable with the ESVO/EVO tables.

    Args:
        alignment: ``"sim3"`` (DEVO), ``"se3_first_5s"`` (arclab-hku) or ``"se3"``.
        align_window_s: window of ``"se3_first_5s"``, seconds.
        max_diff_us: association (see :class:`AbsoluteTrajectoryError`).
        offset_us: association time offset.

    Attributes:
        key: ``"nape_{alignment}_pct"``.
    """

    def __init__(
        self,
        alignment: NormalizedAPEAlignment = "sim3",
        align_window_s: float = 5.0,
        max_diff_us: int | None = None,
        offset_us: int = 0,
        **kwargs: Any,
    ) -> None:
        super().__init__(max_diff_us, offset_us, **kwargs)
        if alignment not in ("se3_first_5s", "sim3", "se3"):
            raise ValueError(f"alignment must be 'se3_first_5s', 'sim3' or 'se3', got {alignment!r}")
        self.alignment, self.align_window_s = alignment, float(align_window_s)
        self.key = f"nape_{alignment}_pct"

    def _value(self, estimate: Trajectory, reference: Trajectory) -> dict[str, float]:
        v = normalized_ape(estimate, reference, self.alignment, align_window_s=self.align_window_s)
        return {self.key: v}

    def compute(self) -> torch.Tensor:
        """Mean over sequences, percent."""
        return self._mean()[self.key]


