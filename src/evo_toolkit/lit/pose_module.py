"""``PoseModule``: the thesis' two-stage fine-tuning of the TartanVO pose head.

* **Stage 1** (``flow_source="ground_truth"``): the pose head learns from ground-truth flow (invalid
  pixels set to zero) and the ground-truth relative pose, with TartanVO's up-to-scale loss on the
  ``pose_std``-normalised NED motion.
* **Stage 2** (``flow_source="network"``): a flow network, loaded from a flow checkpoint
  (``flow_checkpoint``: a :class:`~evo_toolkit.lit.FlowModule` checkpoint or an official E-RAFT file),
  is frozen — parameters without gradients *and* kept in eval mode every epoch, so BatchNorm never
  updates — and the pose head (initialised from stage 1 with ``pose_checkpoint``) learns from its
  output. Initialisation goes through these explicit arguments, never through ``--ckpt_path``,
  which is only for resuming the same stage.

Validation logs the loss, per-step translation-direction and rotation errors and the trajectory
metrics of the validation sequences (:class:`~evo_toolkit.metrics.comparison.OdometrySequenceMetrics`,
translation scale from ground truth as in TartanVO's test protocol; on any number of devices).
"""

from __future__ import annotations

from typing import Any, Literal

import lightning as L
import torch
from torch import nn

from evo_toolkit.flow.predict import predict_flow
from evo_toolkit.lit.callbacks import freeze_module
from evo_toolkit.metrics.comparison import OdometrySequenceMetrics
from evo_toolkit.odometry.checkpoints import load_flow_weights, load_submodule_weights
from evo_toolkit.pose import FlowPoseHead, UpToScaleLoss, matrix_to_motion, motion_to_matrix, normalize_motion
from evo_toolkit.pose.postprocessing import postprocess_pose

__all__ = ["PoseModule"]


class PoseModule(L.LightningModule):
    """Two-stage pose-head fine-tuning (see the module docstring).

    Args:
        pose_head: the TartanVO pose head (fresh, or with official weights via its ``weights`` argument).
        flow_net: the flow network for stage 2 (frozen); unused in stage 1.
        flow_source: ``"ground_truth"`` (stage 1) or ``"network"`` (stage 2).
        flow_checkpoint: weights for ``flow_net`` (stage 2; see :func:`load_flow_weights`).
        pose_checkpoint: a stage-1 PoseModule checkpoint whose ``pose_head.*`` initialises the head.
        flow_iters: E-RAFT iterations in stage 2.
        loss: default :class:`~evo_toolkit.pose.UpToScaleLoss`.
        lr, weight_decay: AdamW settings.
        scheduler: ``"cosine"`` (annealed over the run) or ``"constant"``.
        mpe_delta: Δ (frames) of the MPE in validation.

    Batch keys: ``flow``/``flow_valid`` (stage 1) or ``voxel_t0``/``voxel_t1`` (stage 2),
    ``intrinsics``, ``T_prev_curr``; ``sequence``/``index``/``timestamp_us``/``dt_us``/``T_world_cam``
    for trajectory metrics.
    """

    def __init__(
        self,
        pose_head: FlowPoseHead | None = None,
        flow_net: nn.Module | None = None,
        flow_source: Literal["ground_truth", "network"] = "ground_truth",
        flow_checkpoint: str | None = None,
        pose_checkpoint: str | None = None,
        flow_iters: int = 12,
        loss: nn.Module | None = None,
        lr: float = 1e-4,
        weight_decay: float = 1e-5,
        scheduler: Literal["cosine", "constant"] = "cosine",
        mpe_delta: int = 1,
    ) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["pose_head", "flow_net", "loss"])
        if flow_source not in ("ground_truth", "network"):
            raise ValueError(f"flow_source must be 'ground_truth' or 'network', got {flow_source!r}")
        if flow_source == "network" and flow_net is None:
            raise ValueError("PoseModule: flow_source='network' (stage 2) needs a flow_net")
        self.pose_head = pose_head if pose_head is not None else FlowPoseHead()
        self.flow_net = flow_net
        if flow_checkpoint is not None:
            if flow_net is None:
                raise ValueError("PoseModule: flow_checkpoint given without a flow_net")
            load_flow_weights(flow_net, flow_checkpoint)
        if pose_checkpoint is not None:
            load_submodule_weights(self.pose_head, pose_checkpoint, "pose_head.")
        if self.flow_net is not None:
            freeze_module(self.flow_net)
        self.loss = loss if loss is not None else UpToScaleLoss()
        self.val_trajectory = OdometrySequenceMetrics(mpe_delta, "ground_truth", skip_failed=True)

    # ----------------------------------------------------------------------------------- helpers
    def on_train_epoch_start(self) -> None:
        """Put the frozen network back in eval mode."""
        # Lightning calls .train() on the whole module each epoch: put the frozen network back in eval.
        if self.flow_net is not None:
            freeze_module(self.flow_net)

    def _flow(self, batch: dict[str, Any]) -> torch.Tensor:
        if self.hparams.flow_source == "ground_truth":
            return batch["flow"] * batch["flow_valid"][:, None].to(batch["flow"].dtype)
        with torch.no_grad():
            preds, _ = predict_flow(self.flow_net, batch, iters=self.hparams.flow_iters)
        return preds[-1].detach()

    def _forward(self, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        flow = self._flow(batch)
        out = self.pose_head(flow, batch["intrinsics"].to(flow.dtype))
        gt_motion = matrix_to_motion(batch["T_prev_curr"].to(out.raw.dtype))
        return out.raw, normalize_motion(gt_motion), gt_motion

    @staticmethod
    def _errors(raw: torch.Tensor, gt_motion: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-sample translation-direction error (deg) and rotation error (deg) of the raw output."""
        motion = postprocess_pose(raw)
        t, tg = motion[:, :3], gt_motion[:, :3]
        cos = torch.nn.functional.cosine_similarity(t, tg, dim=1, eps=1e-9).clamp(-1, 1)
        R_err = motion_to_matrix(motion)[:, :3, :3].transpose(1, 2) @ motion_to_matrix(gt_motion)[:, :3, :3]
        trace = R_err.diagonal(dim1=1, dim2=2).sum(-1)
        rot = torch.arccos(((trace - 1) / 2).clamp(-1, 1))
        return torch.rad2deg(torch.arccos(cos)), torch.rad2deg(rot)

    def forward(self, batch: dict[str, Any]):
        """Run the network on a batch."""
        return self.pose_head(self._flow(batch), batch["intrinsics"])

    # --------------------------------------------------------------------------------------- steps
    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        """One optimisation step; returns the loss."""
        raw, target, gt_motion = self._forward(batch)
        loss = self.loss(raw, target)
        bs = raw.shape[0]
        t_err, r_err = self._errors(raw.detach(), gt_motion)
        self.log("train/loss", loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=bs)
        self.log("train/trans_dir_err_deg", t_err.mean(), on_epoch=True, batch_size=bs)
        self.log("train/rot_err_deg", r_err.mean(), on_epoch=True, batch_size=bs)
        return loss

    def on_validation_epoch_start(self) -> None:
        """Forget the motions of the previous validation epoch."""
        self.val_trajectory.reset()

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        """Validate one batch."""
        raw, target, gt_motion = self._forward(batch)
        bs = raw.shape[0]
        t_err, r_err = self._errors(raw, gt_motion)
        self.log("val/loss", self.loss(raw, target), on_epoch=True, prog_bar=True, batch_size=bs)
        self.log("val/trans_dir_err_deg", t_err.mean(), on_epoch=True, batch_size=bs)
        self.log("val/rot_err_deg", r_err.mean(), on_epoch=True, batch_size=bs)
        if "sequence" in batch and "index" in batch:
            scale = torch.linalg.vector_norm(gt_motion[:, :3], dim=1)
            motion = postprocess_pose(raw, scale=scale)
            self.val_trajectory.update(motion_to_matrix(motion.double()), batch)

    def on_validation_epoch_end(self) -> None:
        """Log the epoch-level metrics."""
        if not self.trainer.sanity_checking and self.val_trajectory.update_count:
            means = self.val_trajectory.compute()  # gathered over devices; a 2-pose sequence is skipped
            for k in ("ate_sim3_m", "mpe_pct", "rpe_trans_m", "rpe_rot_deg"):
                if k in means:
                    self.log(f"val/{k}", float(means[k]), sync_dist=True)
        self.val_trajectory.reset()

    # ---------------------------------------------------------------------------------- optimiser
    def configure_optimizers(self) -> Any:
        """AdamW with the configured schedule."""
        opt = torch.optim.AdamW(
            self.pose_head.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay
        )
        if self.hparams.scheduler == "constant":
            return opt
        total = max(int(self.trainer.estimated_stepping_batches), 1)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=total)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
