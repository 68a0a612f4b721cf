"""Comparisons of an estimated trajectory with its reference, and with the no-learning baselines.

:func:`compare_trajectories` is the one place that turns an (associated) estimate and reference into
the metric set the toolkit reports (names carry their protocol)::

    ate_sim3_m  ate_se3_m  mpe_pct  normalized_ape_pct  rpe_trans_m  rpe_rot_deg  path_length_m

:func:`trajectory_metrics` applies it to an :class:`~evo_toolkit.odometry.OdometryResult` (the
alignment of the relative metrics follows the run's translation scale), :func:`baseline_metrics` to
the zero-motion and constant-velocity baselines of a reference. :class:`OdometrySequenceMetrics` is
the torchmetrics form for Lightning loops: it collects per-sample relative motions of a test or
validation epoch (list states concatenated across processes), rebuilds each sequence in index order
(repeated samples, e.g. a distributed sampler's padding, kept once) and compares it, so several
devices give the same values as one.
"""

from __future__ import annotations

import warnings
import zlib
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal

import torch
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from evo_toolkit.metrics.functional.trajectory import (
    absolute_trajectory_error,
    mean_position_error,
    normalized_ape,
    relative_pose_error,
)
from evo_toolkit.trajectory import Trajectory, constant_velocity_trajectory, integrate, zero_motion_trajectory
from evo_toolkit.utils.errors import EvoToolkitError

if TYPE_CHECKING:
    from evo_toolkit.odometry import OdometryResult

__all__ = [
    "TRAJECTORY_METRIC_KEYS",
    "OdometrySequenceMetrics",
    "baseline_metrics",
    "compare_trajectories",
    "relative_alignment",
    "trajectory_metrics",
]

#: The keys of :func:`compare_trajectories`, in report order.
TRAJECTORY_METRIC_KEYS = (
    "ate_sim3_m",
    "ate_se3_m",
    "mpe_pct",
    "normalized_ape_pct",
    "rpe_trans_m",
    "rpe_rot_deg",
    "path_length_m",
)
RelativeAlignment = Literal["none", "sim3"]


def relative_alignment(scale_source: str) -> RelativeAlignment:
    """The alignment applied before the relative metrics (RPE, MPE) of a run with this ``scale_source``.

    ``"none"`` for metric steps (scale from ground truth: a Sim(3) fit would rescale them), ``"sim3"``
    for up-to-scale ones.
    """
    return "none" if scale_source == "ground_truth" else "sim3"


def compare_trajectories(
    estimate: Trajectory, reference: Trajectory, mpe_delta: int = 1, alignment: str = "sim3"
) -> dict[str, float]:
    """Trajectory metrics of an estimate against its (associated) reference.

    Keys (protocol in the name): ``ate_sim3_m`` and ``ate_se3_m`` (evo APE translation RMSE after
    Umeyama Sim(3) / SE(3) alignment on all poses), ``mpe_pct`` (the thesis' MPE, eq. 2.3-2.5,
    Δ = ``mpe_delta`` frames, consecutive pairs, after ``alignment``: ``"none"`` for metric
    estimates, ``"sim3"`` for up-to-scale ones), ``normalized_ape_pct`` (HKU/DEVO "MPE %/m": mean APE
    after Sim(3) / GT path length), ``rpe_trans_m`` / ``rpe_rot_deg`` (evo RPE RMSE, Δ = 1 frame,
    after ``alignment``), ``path_length_m``.

    A motionless estimate (all positions equal, e.g. the zero-motion baseline) has no unique Umeyama
    alignment (evo refuses it too); its metrics are then the closed-form optima: the best Sim(3) or
    SE(3) fit puts every estimated position on the reference centroid, so ATE is the RMS distance of
    the reference positions from their centroid, and relative errors (RPE, MPE) do not depend on any
    alignment of an estimate without motion.

    Raises:
        ShapeError: if the trajectories are not associated (different lengths).
        AlignmentError: for a degenerate reference (e.g. two poses).
    """
    est, ref = estimate.poses, reference.poses
    path = float(reference.path_length_m())
    p = est[:, :3, 3]
    if float((p - p[0]).abs().max()) < 1e-12:  # motionless estimate: closed form (see docstring)
        q = ref[:, :3, 3]
        dist = torch.linalg.vector_norm(q - q.mean(dim=0), dim=1)
        ate = float(dist.square().mean().sqrt())
        rpe = relative_pose_error(est, ref, delta=1, unit="frames", alignment="none")
        return {
            "ate_sim3_m": ate,
            "ate_se3_m": ate,
            "mpe_pct": float(mean_position_error(est, ref, delta=mpe_delta, alignment="none")),
            "normalized_ape_pct": 100.0 * float(dist.mean()) / path if path > 0 else float("nan"),
            "rpe_trans_m": float(rpe["trans"]["rmse"]),
            "rpe_rot_deg": float(rpe["rot"]["rmse"]),
            "path_length_m": path,
        }
    rpe = relative_pose_error(est, ref, delta=1, unit="frames", alignment=alignment)  # type: ignore[arg-type]
    return {
        "ate_sim3_m": float(absolute_trajectory_error(est, ref, alignment="sim3")),
        "ate_se3_m": float(absolute_trajectory_error(est, ref, alignment="se3")),
        "mpe_pct": float(mean_position_error(est, ref, delta=mpe_delta, alignment=alignment)),  # type: ignore[arg-type]
        "normalized_ape_pct": float(normalized_ape(est, ref, alignment="sim3")),
        "rpe_trans_m": float(rpe["trans"]["rmse"]),
        "rpe_rot_deg": float(rpe["rot"]["rmse"]),
        "path_length_m": path,
    }


def trajectory_metrics(
    result: OdometryResult, mpe_delta: int = 1, alignment: str | None = None
) -> dict[str, float]:
    """:func:`compare_trajectories` of one odometry run (needs ground truth).

    ``alignment`` is the one applied before the *relative* metrics (RPE, MPE); ``None`` picks it from
    the run (:func:`relative_alignment` of its ``scale_source``). ATE is always reported after both
    Sim(3) and SE(3) alignment.

    Raises:
        ValueError: if the run has no reference trajectory.
    """
    if result.reference is None:
        raise ValueError(f"trajectory_metrics: sequence {result.sequence!r} has no ground truth")
    if alignment is None:
        alignment = relative_alignment(result.scale_source)
    return compare_trajectories(result.estimate, result.reference, mpe_delta=mpe_delta, alignment=alignment)


def baseline_metrics(reference: Trajectory, mpe_delta: int = 1, alignment: str = "none") -> dict[str, dict]:
    """:func:`compare_trajectories` of the no-learning baselines (zero motion, constant velocity).

    Both baselines are metric (they take their step from ground truth), so the relative metrics use
    no alignment by default, as for TartanEVO with ground-truth scale.
    """
    return {
        "zero_motion": compare_trajectories(
            zero_motion_trajectory(reference), reference, mpe_delta, alignment
        ),
        "constant_velocity": compare_trajectories(
            constant_velocity_trajectory(reference), reference, mpe_delta, alignment
        ),
    }


# ------------------------------------------------------------------------------------- torchmetrics
def _sequence_code(name: str) -> int:
    """A process-independent int64 code of a sequence name (CRC-32)."""
    return zlib.crc32(name.encode("utf-8"))


def gather_names(names: dict[int, str], group: Any = None) -> dict[int, str]:
    """``names`` merged over every process of ``group`` (a collective: every rank calls it)."""
    dist = torch.distributed
    if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size(group) == 1:
        return dict(names)
    every: list[dict[int, str] | None] = [None] * dist.get_world_size(group)
    dist.all_gather_object(every, dict(names), group=group)
    out: dict[int, str] = {}
    for part in every:
        out.update(part or {})
    return out


class OdometrySequenceMetrics(Metric):
    """Per-sample relative motions of an epoch -> one trajectory per sequence -> :func:`compare_trajectories`.

    ``update(T_prev_curr, batch)`` stores, for every sample of the batch, the estimated motion
    ``T_prev_curr`` ``(B, 4, 4)`` with the batch's ``sequence`` (names), ``index``, ``timestamp_us``,
    ``dt_us`` (or ``t0_us``) and, when present, the ground truth ``T_prev_curr`` / ``T_world_cam``
    ``(B, 4, 4)``. States are lists concatenated across processes, so a sequence may be split over
    batches and devices in any order. ``compute()`` rebuilds each sequence in index order (a repeated
    index kept once), integrates the estimate from the reference's first pose, compares and returns the
    mean over sequences of every :data:`TRAJECTORY_METRIC_KEYS` entry but ``path_length_m`` (float64
    tensors; every sequence weighs the same); :meth:`compute_per_sequence` gives the per-sequence
    values, :meth:`results` the trajectories as :class:`~evo_toolkit.odometry.OdometryResult`.

    Args:
        mpe_delta: Δ (frames) of the MPE.
        scale_source: how the estimated motions got their translation length (``"ground_truth"``:
            TartanVO's test protocol; ``"network"``); sets the alignment of the relative metrics
            (:func:`relative_alignment`).
        skip_failed: leave out, with a warning, a sequence whose metrics cannot be computed (e.g. two
            poses: no unique alignment) instead of raising.
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    def __init__(
        self,
        mpe_delta: int = 1,
        scale_source: Literal["ground_truth", "network"] = "ground_truth",
        skip_failed: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if int(mpe_delta) < 1:
            raise ValueError(f"mpe_delta must be >= 1 frame, got {mpe_delta}")
        if scale_source not in ("ground_truth", "network"):
            raise ValueError(f"scale_source must be 'ground_truth' or 'network', got {scale_source!r}")
        self.mpe_delta, self.scale_source, self.skip_failed = int(mpe_delta), scale_source, bool(skip_failed)
        self._names: dict[int, str] = {}
        for name in ("seq", "index", "t0_us", "t1_us", "est", "gt_rel", "gt_world", "has_gt"):
            self.add_state(name, default=[], dist_reduce_fx="cat")

    def update(self, T_prev_curr: torch.Tensor, batch: Mapping[str, Any]) -> None:
        """Store one batch of estimated motions ``(B, 4, 4)`` and the batch's sample keys (see the class).

        Raises:
            KeyError: if the batch lacks ``sequence``, ``index``, ``timestamp_us`` or ``dt_us``/``t0_us``.
        """
        missing = [k for k in ("sequence", "index", "timestamp_us") if k not in batch]
        if "dt_us" not in batch and "t0_us" not in batch:
            missing.append("dt_us")
        if missing:
            raise KeyError(f"{type(self).__name__}: batches need {missing} (sample keys of the datasets)")
        n = T_prev_curr.shape[0]
        dev = self.device
        names = [str(s) for s in batch["sequence"]]
        codes = [_sequence_code(s) for s in names]
        self._names.update(zip(codes, names, strict=True))
        t1 = torch.as_tensor(batch["timestamp_us"]).reshape(n).to(dev, torch.int64)
        t0 = (
            torch.as_tensor(batch["t0_us"]).reshape(n).to(dev, torch.int64)
            if "t0_us" in batch
            else t1 - torch.as_tensor(batch["dt_us"]).reshape(n).to(dev, torch.int64)
        )
        has_gt = "T_prev_curr" in batch and "T_world_cam" in batch
        eye = torch.eye(4, dtype=torch.float64, device=dev).expand(n, 4, 4)
        self.seq.append(torch.tensor(codes, dtype=torch.int64, device=dev))  # type: ignore[attr-defined]
        self.index.append(torch.as_tensor(batch["index"]).reshape(n).to(dev, torch.int64))  # type: ignore[attr-defined]
        self.t0_us.append(t0)  # type: ignore[attr-defined]
        self.t1_us.append(t1)  # type: ignore[attr-defined]
        self.est.append(T_prev_curr.detach().to(dev, torch.float64))  # type: ignore[attr-defined]
        for key, state in (("T_prev_curr", self.gt_rel), ("T_world_cam", self.gt_world)):  # type: ignore[attr-defined]
            state.append(
                torch.as_tensor(batch[key]).detach().to(dev, torch.float64) if has_gt else eye.clone()
            )
        self.has_gt.append(torch.full((n,), has_gt, dtype=torch.bool, device=dev))  # type: ignore[attr-defined]

    def merge_state(self, incoming_state: dict[str, Any] | Metric) -> None:
        """Merge (torchmetrics') of another instance's states, plus the sequence names it has seen."""
        super().merge_state(incoming_state)
        if isinstance(incoming_state, OdometrySequenceMetrics):
            self._names.update(incoming_state._names)

    def _sync_dist(self, dist_sync_fn: Any = None, process_group: Any = None) -> None:
        """Torchmetrics' state sync, plus the sequence names every process has seen."""
        kwargs = {"dist_sync_fn": dist_sync_fn} if dist_sync_fn is not None else {}
        super()._sync_dist(process_group=process_group, **kwargs)
        self._names = gather_names(self._names, process_group)

    # ------------------------------------------------------------------------------ evaluation
    def _results(self) -> list[OdometryResult]:
        """One result per sequence from the (synced) states; sequences ordered by name."""
        from evo_toolkit.odometry import OdometryResult, sample_reference_trajectory

        names = self._names
        if isinstance(self.seq, list) and not self.seq:
            return []
        cols = {
            k: dim_zero_cat(getattr(self, k)).cpu()
            for k in ("seq", "index", "t0_us", "t1_us", "est", "gt_rel", "gt_world", "has_gt")
        }
        out = []
        for code in sorted(set(cols["seq"].tolist()), key=lambda c: names.get(c, str(c))):
            rows = torch.nonzero(cols["seq"] == code).flatten()
            order = rows[torch.argsort(cols["index"][rows], stable=True)]
            idx = cols["index"][order]
            keep = torch.ones_like(idx, dtype=torch.bool)
            keep[1:] = idx[1:] != idx[:-1]  # a repeated sample (distributed padding) once
            order = order[keep]
            name = names.get(code, str(code))
            samples = [
                {"t0_us": int(cols["t0_us"][i]), "timestamp_us": int(cols["t1_us"][i]), "sequence": name}
                | (
                    {"T_prev_curr": cols["gt_rel"][i], "T_world_cam": cols["gt_world"][i]}
                    if bool(cols["has_gt"][i])
                    else {}
                )
                for i in order.tolist()
            ]
            reference = sample_reference_trajectory(samples)
            ts = torch.cat((cols["t0_us"][order[:1]], cols["t1_us"][order]))
            motions = cols["est"][order]
            estimate = integrate(
                motions, reference.poses[0] if reference is not None else None, timestamps_us=ts
            )
            out.append(OdometryResult(estimate, reference, motions, self.scale_source, name))  # type: ignore[arg-type]
        return out

    def _per_sequence(self) -> dict[str, dict[str, float]]:
        out = {}
        for r in self._results():
            if r.reference is None:
                continue
            try:
                out[r.sequence] = trajectory_metrics(r, self.mpe_delta)
            except (EvoToolkitError, ValueError) as e:
                if not self.skip_failed:
                    raise
                warnings.warn(f"trajectory metrics skipped for {r.sequence!r}: {e}", stacklevel=2)
        return out

    def _synced(self, fn: Any) -> Any:
        if self._is_synced:
            return fn()
        with self.sync_context(dist_sync_fn=self.dist_sync_fn, should_sync=self._to_sync):
            return fn()

    def results(self) -> list[OdometryResult]:
        """Every sequence's estimated and reference trajectory (states synced across processes)."""
        return self._synced(self._results)

    def compute_per_sequence(self) -> dict[str, dict[str, float]]:
        """``{sequence: compare_trajectories(...)}`` for the sequences with ground truth (synced)."""
        return self._synced(self._per_sequence)

    def compute(self) -> dict[str, torch.Tensor]:
        """Mean over sequences of every metric (``{}`` when no sequence has ground truth)."""
        per = list(self._per_sequence().values())
        keys = [k for k in TRAJECTORY_METRIC_KEYS if k != "path_length_m"]
        return (
            {k: torch.tensor(sum(p[k] for p in per) / len(per), dtype=torch.float64) for k in keys}
            if per
            else {}
        )
