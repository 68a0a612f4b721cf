"""``OdometryModule``: TartanEVO evaluation on sequences (trajectory metrics), per-sequence accumulation.

Trajectory metrics need whole, time-ordered sequences, so evaluation loaders must not shuffle, and
trajectory metrics are computed on a single device (with several devices, Lightning's distributed
sampler interleaves samples across ranks; the module then logs only per-step metrics and warns).
"""

from __future__ import annotations

import json
import os
import warnings
from collections import defaultdict
from pathlib import Path
from typing import Any

import lightning as L
import torch

from evo_toolkit.odometry import OdometryResult, TartanEVO, sample_reference_trajectory
from evo_toolkit.odometry.checkpoints import load_submodule_weights
from evo_toolkit.trajectory import Trajectory, integrate

__all__ = [
    "OdometryModule",
    "SequenceAccumulator",
    "baseline_metrics",
    "compare_trajectories",
    "trajectory_metrics",
]


def trajectory_metrics(
    result: OdometryResult, mpe_delta: int = 1, alignment: str | None = None
) -> dict[str, float]:
    """The thesis' trajectory metrics of one run (needs ground truth); see :func:`compare_trajectories`.

    ``alignment`` is the one applied before the *relative* metrics (RPE, MPE); ``None`` picks it from
    the run: ``"none"`` when the translation scale came from ground truth (the steps are already
    metric, and a Sim(3) fit would rescale them), ``"sim3"`` for up-to-scale runs. ATE is always
    reported after both Sim(3) and SE(3) alignment.
    """
    if result.reference is None:
        raise ValueError(f"trajectory_metrics: sequence {result.sequence!r} has no ground truth")
    if alignment is None:
        alignment = "none" if result.scale_source == "ground_truth" else "sim3"
    return compare_trajectories(result.estimate, result.reference, mpe_delta=mpe_delta, alignment=alignment)


def compare_trajectories(
    estimate: Trajectory, reference: Trajectory, mpe_delta: int = 1, alignment: str = "sim3"
) -> dict[str, float]:
    """Trajectory metrics of an estimate against its (associated) reference.

    Keys (protocol in the name): ``ate_sim3_m`` and ``ate_se3_m`` (evo APE translation RMSE after
    Umeyama Sim(3) / SE(3) alignment on all poses), ``mpe_pct`` (the thesis' MPE, eq. 2.3-2.5,
    Δ = ``mpe_delta`` frames, consecutive pairs, after ``alignment``: ``"none"`` for metric
    estimates, ``"sim3"`` for up-to-scale ones), ``normalized_ape_pct`` (HKU/DEVO
    "MPE %/m": mean APE after Sim(3) / GT path length), ``rpe_trans_m`` / ``rpe_rot_deg`` (evo RPE RMSE,
    Δ = 1 frame, after ``alignment``), ``path_length_m``.

    A motionless estimate (all positions equal, e.g. the zero-motion baseline) has no unique Umeyama
    alignment (evo refuses it too); its metrics are then the closed-form optima: the best Sim(3) or
    SE(3) fit puts every estimated position on the reference centroid, so ATE is the RMS distance of
    the reference positions from their centroid, and relative errors (RPE, MPE) do not depend on any
    alignment of an estimate without motion.
    """
    from evo_toolkit.metrics.functional import (
        absolute_trajectory_error,
        mean_position_error,
        normalized_ape,
        relative_pose_error,
    )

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
    rpe = relative_pose_error(est, ref, delta=1, unit="frames", alignment=alignment)
    return {
        "ate_sim3_m": float(absolute_trajectory_error(est, ref, alignment="sim3")),
        "ate_se3_m": float(absolute_trajectory_error(est, ref, alignment="se3")),
        "mpe_pct": float(mean_position_error(est, ref, delta=mpe_delta, alignment=alignment)),
        "normalized_ape_pct": float(normalized_ape(est, ref, alignment="sim3")),
        "rpe_trans_m": float(rpe["trans"]["rmse"]),
        "rpe_rot_deg": float(rpe["rot"]["rmse"]),
        "path_length_m": path,
    }


def baseline_metrics(reference: Trajectory, mpe_delta: int = 1, alignment: str = "none") -> dict[str, dict]:
    """Metrics of the no-learning baselines (zero motion, constant velocity) on ``reference``.

    Both baselines are metric (they take their step from ground truth), so the relative metrics use
    no alignment by default, as for TartanEVO with ground-truth scale.
    """
    from evo_toolkit.trajectory import constant_velocity_trajectory, zero_motion_trajectory

    return {
        "zero_motion": compare_trajectories(
            zero_motion_trajectory(reference), reference, mpe_delta, alignment
        ),
        "constant_velocity": compare_trajectories(
            constant_velocity_trajectory(reference), reference, mpe_delta, alignment
        ),
    }


class SequenceAccumulator:
    """Collects per-sample relative motions of an evaluation epoch and turns them into trajectories."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget everything stored."""
        self._rows: dict[str, list[tuple[int, dict[str, Any], torch.Tensor]]] = defaultdict(list)

    def update(self, batch: dict[str, Any], T_prev_curr_est: torch.Tensor) -> None:
        """Store one batch: ``T_prev_curr_est`` ``(B, 4, 4)`` and the batch's metadata."""
        names = batch.get("sequence")
        if names is None or "index" not in batch:
            raise KeyError("SequenceAccumulator: batches need 'sequence' and 'index' keys")
        for b in range(T_prev_curr_est.shape[0]):
            meta = {
                "timestamp_us": int(batch["timestamp_us"][b]),
                "dt_us": int(batch["dt_us"][b]),
                "sequence": names[b],
            }
            if "t0_us" in batch:
                meta["t0_us"] = int(batch["t0_us"][b])
            for k in ("T_prev_curr", "T_world_cam"):
                if k in batch:
                    meta[k] = batch[k][b].detach().double().cpu()
            self._rows[names[b]].append(
                (int(batch["index"][b]), meta, T_prev_curr_est[b].detach().double().cpu())
            )

    def results(self, scale_source: str) -> list[OdometryResult]:
        """One :class:`OdometryResult` per sequence, samples sorted by index."""
        out = []
        for name in sorted(self._rows):
            rows = sorted(self._rows[name], key=lambda r: r[0])
            metas = [m for _, m, _ in rows]
            motions = torch.stack([T for _, _, T in rows])
            reference = sample_reference_trajectory(metas)
            t0 = metas[0].get("t0_us", metas[0]["timestamp_us"] - metas[0]["dt_us"])
            ts = torch.tensor([t0] + [m["timestamp_us"] for m in metas], dtype=torch.int64)
            estimate = integrate(
                motions, reference.poses[0] if reference is not None else None, timestamps_us=ts
            )
            out.append(OdometryResult(estimate, reference, motions, scale_source, name))  # type: ignore[arg-type]
        return out


def write_odometry_outputs(
    results: list[OdometryResult], metrics: dict[str, dict[str, float]], out_dir: Path
) -> None:
    """Write TUM trajectories, plots and ``metrics.json`` of an evaluation under ``out_dir``."""
    from evo_toolkit.trajectory.io import write_tum
    from evo_toolkit.viz import plot_trajectories

    out_dir.mkdir(parents=True, exist_ok=True)
    for r in results:
        write_tum(out_dir / f"{r.sequence}_estimate.tum", r.estimate)
        if r.reference is not None:
            write_tum(out_dir / f"{r.sequence}_reference.tum", r.reference)
        plot_trajectories(
            r.estimate.positions.numpy(),
            r.reference.positions.numpy() if r.reference is not None else None,
            labels=("TartanEVO" if r.flow_source == "network" else "pose head on GT flow", "ground truth"),
            path=out_dir / f"{r.sequence}_trajectory.png",
        )
    tmp = out_dir / ".metrics.json.tmp"
    tmp.write_text(json.dumps(metrics, indent=2, sort_keys=True))
    os.replace(tmp, out_dir / "metrics.json")


class OdometryModule(L.LightningModule):
    """Evaluation of :class:`~evo_toolkit.odometry.TartanEVO` with ``Trainer.test`` / ``predict``.

    Args:
        model: the TartanEVO network.
        checkpoint: optional Lightning checkpoint of a :class:`~evo_toolkit.lit.PoseModule` (stage 2)
            whose ``flow_net.*`` and ``pose_head.*`` weights are loaded strictly into ``model``.
        scale_from_gt: TartanVO's test protocol (translation length from ground truth); see
            :mod:`evo_toolkit.odometry`.
        mpe_delta: Δ (frames) of the thesis' MPE.
        output_dir: where to write trajectories (TUM), plots and ``metrics.json`` (``None``: nothing written).

    Logged: ``test/ate_sim3_m``, ``test/ate_se3_m``, ``test/mpe_pct``, ``test/normalized_ape_pct``,
    ``test/rpe_trans_m``, ``test/rpe_rot_deg`` (means over sequences).
    """

    def __init__(
        self,
        model: TartanEVO,
        checkpoint: str | None = None,
        scale_from_gt: bool = True,
        mpe_delta: int = 1,
        output_dir: str | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["model"])
        self.model = model
        if checkpoint is not None:
            load_tartanevo_checkpoint(self.model, checkpoint)
        self.accumulator = SequenceAccumulator()
        self.results: list[OdometryResult] = []
        self.sequence_metrics: dict[str, dict[str, float]] = {}

    def _step(self, batch: dict[str, Any]) -> torch.Tensor:
        scale = None
        if self.hparams.scale_from_gt:
            if "T_prev_curr" not in batch:
                raise KeyError("OdometryModule: scale_from_gt=True needs T_prev_curr in the batch")
            scale = torch.linalg.vector_norm(batch["T_prev_curr"][:, :3, 3], dim=1)
        out = self.model(batch["voxel_t0"], batch["voxel_t1"], batch["intrinsics"], scale=scale)
        return out.pose.T_prev_curr

    def on_test_epoch_start(self) -> None:
        """Reset the per-sequence accumulator."""
        self.accumulator.reset()

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        """Test one batch."""
        self.accumulator.update(batch, self._step(batch))

    def on_test_epoch_end(self) -> None:
        """Log the epoch-level metrics (and write outputs where configured)."""
        scale_source = "ground_truth" if self.hparams.scale_from_gt else "network"
        if self.trainer.world_size > 1:
            warnings.warn(
                "OdometryModule: trajectory metrics need one device; run evaluation with devices=1",
                stacklevel=1,
            )
            return
        self.results = self.accumulator.results(scale_source)
        self.sequence_metrics = {
            r.sequence: trajectory_metrics(r, self.hparams.mpe_delta)
            for r in self.results
            if r.reference is not None
        }
        if self.sequence_metrics:
            keys = next(iter(self.sequence_metrics.values())).keys()
            means = {
                k: sum(m[k] for m in self.sequence_metrics.values()) / len(self.sequence_metrics)
                for k in keys
            }
            self.log_dict({f"test/{k}": v for k, v in means.items() if k != "path_length_m"})
        if self.hparams.output_dir:
            doc = {"scale_source": scale_source, "sequences": self.sequence_metrics}
            write_odometry_outputs(self.results, doc, Path(self.hparams.output_dir))

    def predict_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, torch.Tensor]:
        """Predictions for one batch."""
        return {"T_prev_curr": self._step(batch), "index": batch["index"]}


def load_tartanevo_checkpoint(model: TartanEVO, path: str | os.PathLike) -> TartanEVO:
    """Load the ``flow_net.*`` and ``pose_head.*`` weights of a stage-2 PoseModule checkpoint, strictly.

    Raises:
        FileNotFoundError: missing file.
        CheckpointError: missing prefix or mismatching keys (named in the message).
    """
    load_submodule_weights(model.flow_net, path, "flow_net.")
    load_submodule_weights(model.pose_head, path, "pose_head.")
    return model
