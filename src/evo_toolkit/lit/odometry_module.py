"""``OdometryModule``: TartanEVO on the test split of a datamodule, with the trajectory metrics.

``evo-toolkit test --config recipes/pose/test_tartanevo.yaml`` runs it (``Trainer.test``, so any
number of devices: the per-sample motions are gathered by
:class:`~evo_toolkit.metrics.comparison.OdometrySequenceMetrics`, which rebuilds each sequence in
the order of the samples' ``index`` before comparing it, so batches may arrive in any order and
from any device).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Literal

import lightning as L
import torch

from evo_toolkit.metrics.comparison import OdometrySequenceMetrics
from evo_toolkit.odometry import FLOW_SOURCES, TartanEVO, default_checkpoint, load_tartanevo
from evo_toolkit.odometry.checkpoints import PoseHeadChoice, load_tartanevo_weights

__all__ = ["OdometryModule"]


class OdometryModule(L.LightningModule):
    """Evaluation of :class:`~evo_toolkit.odometry.TartanEVO` with ``Trainer.test`` / ``predict``.

    Args:
        model: the TartanEVO network; ``None``: built from ``checkpoint`` (presets recognised from the
            weights).
        checkpoint: a TartanEVO file or a stage-2 PoseModule checkpoint, loaded strictly (into
            ``model`` when given); ``None`` with ``model=None``: the shipped small checkpoint.
        pose_head: ``"stage2"`` (TartanEVO) or ``"stage1"`` (the head trained on ground-truth flow,
            in files exported with one).
        flow_source: ``"network"`` (the flow network's estimate) or ``"ground_truth"`` (the batch's
            ``flow`` into the pose head), as in :func:`~evo_toolkit.odometry.run_odometry`.
        scale_from_gt: TartanVO's test protocol (translation length from ground truth); see
            :mod:`evo_toolkit.odometry.run`.
        mpe_delta: Δ (frames) of the thesis' MPE.
        output_dir: where the global-zero process writes trajectories (TUM), plots and
            ``metrics.json`` (``None``: nothing written).

    Logged: ``test/ate_sim3_m``, ``test/ate_se3_m``, ``test/mpe_pct``, ``test/normalized_ape_pct``,
    ``test/rpe_trans_m``, ``test/rpe_rot_deg`` (means over sequences).
    """

    def __init__(
        self,
        model: TartanEVO | None = None,
        checkpoint: str | None = None,
        pose_head: PoseHeadChoice = "stage2",
        flow_source: Literal["network", "ground_truth"] = "network",
        scale_from_gt: bool = True,
        mpe_delta: int = 1,
        output_dir: str | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["model"])
        if flow_source not in FLOW_SOURCES:
            raise ValueError(f"OdometryModule: flow_source must be in {FLOW_SOURCES}, got {flow_source!r}")
        if model is None:
            model, _ = load_tartanevo(checkpoint or default_checkpoint(), pose_head=pose_head)
        elif checkpoint is not None:
            load_tartanevo_weights(model, checkpoint, pose_head)
        self.model = model
        self.trajectory = OdometrySequenceMetrics(
            mpe_delta, "ground_truth" if scale_from_gt else "network", skip_failed=True
        )
        self.sequence_metrics: dict[str, dict[str, float]] = {}

    def _step(self, batch: dict[str, Any]) -> torch.Tensor:
        scale = None
        if self.hparams.scale_from_gt:
            if "T_prev_curr" not in batch:
                raise KeyError("OdometryModule: scale_from_gt=True needs T_prev_curr in the batch")
            scale = torch.linalg.vector_norm(batch["T_prev_curr"][:, :3, 3], dim=1)
        if self.hparams.flow_source == "ground_truth":
            flow = batch["flow"].float()
            return self.model.pose_head(flow, batch["intrinsics"].to(flow.dtype), scale=scale).T_prev_curr
        k0, k1 = self.model.input_keys
        bins = self.model.num_bins
        if k0 == "voxel_t0" and bins is not None and batch[k0].shape[1] != bins:
            raise ValueError(
                f"OdometryModule: the data gives {batch[k0].shape[1]}-bin voxel grids but the flow network "
                f"takes {bins} (set data.init_args.num_bins={bins})"
            )
        return self.model(batch[k0], batch[k1], batch["intrinsics"], scale=scale).pose.T_prev_curr

    def on_test_epoch_start(self) -> None:
        """Forget the motions of an earlier test run."""
        self.trajectory.reset()

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        """Estimate the batch's motions and store them for the sequence metrics."""
        self.trajectory.update(self._step(batch), batch)

    def on_test_epoch_end(self) -> None:
        """Log the means over sequences; the global-zero process writes the outputs where configured."""
        self.sequence_metrics = self.trajectory.compute_per_sequence()
        means = self.trajectory.compute()
        if means:
            self.log_dict({f"test/{k}": float(v) for k, v in means.items()}, sync_dist=True)
        source = self.hparams.flow_source
        results = [dataclasses.replace(r, flow_source=source) for r in self.trajectory.results()]
        if self.hparams.output_dir and self.trainer.is_global_zero:
            from evo_toolkit.evaluation import write_odometry_outputs

            doc = {
                "scale_source": self.trajectory.scale_source,
                "flow_source": self.hparams.flow_source,
                "pose_head": self.hparams.pose_head,
                "sequences": self.sequence_metrics,
            }
            write_odometry_outputs(results, doc, Path(self.hparams.output_dir))
        self.trajectory.reset()

    def predict_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, torch.Tensor]:
        """Predictions for one batch."""
        return {"T_prev_curr": self._step(batch), "index": batch["index"]}
