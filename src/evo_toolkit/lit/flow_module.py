"""``FlowModule``: trains and evaluates an event-based optical-flow backbone (E-RAFT or EV-FlowNet).

Training follows E-RAFT / RAFT: AdamW, a one-cycle learning-rate schedule with linear annealing
(``pct_start=0.05``, ``cycle_momentum=False``), the exponentially weighted sequence loss over the
refinement iterations (``gamma=0.8``, masked by flow validity and ``max_flow``), and gradient clipping
through the Trainer (``gradient_clip_val: 1.0`` in the recipes). EV-FlowNet is trained with its
multi-scale loss. Validation and test report AEE and the N-px accuracies over valid pixels, and log
flow colour images (standard colour wheel) to whatever logger the Trainer has.

The flow network ``flow_net`` is injected (``class_path``/``init_args`` in the recipe), so the same
module trains the full E-RAFT on a GPU and ``eraft-small`` on a CPU. It is called ``flow_net`` as in
TartanEVO and the PoseModule; the old name ``backbone`` (recipes ``model.init_args.backbone``,
checkpoints with ``backbone.*`` weights) is still read, with a warning naming the new key.
"""

from __future__ import annotations

import warnings
from typing import Any, Literal

import lightning as L
import torch
from torch import nn

from evo_toolkit.flow import EVFlowNet
from evo_toolkit.flow.losses import MultiScaleFlowLoss, SequenceLoss
from evo_toolkit.flow.predict import predict_flow
from evo_toolkit.lit.logging import log_images
from evo_toolkit.metrics import EndPointError, NPixelAccuracy
from evo_toolkit.viz import flow_to_color

__all__ = ["FlowModule"]


class FlowModule(L.LightningModule):
    """Lightning wrapper for flow training / evaluation.

    Args:
        flow_net: the flow network (``ERAFT``, ``EVFlowNet`` or ``FrameRAFT``).
        loss: training loss; default ``SequenceLoss(gamma=0.8)`` for E-RAFT and
            ``MultiScaleFlowLoss()`` for EV-FlowNet.
        iters: refinement iterations in training (E-RAFT); ``val_iters`` in validation/test
            (default: the same).
        lr: peak learning rate of the one-cycle schedule (E-RAFT retraining note: 1e-4 to 2e-4).
        weight_decay: AdamW weight decay (RAFT: 1e-4 / 1e-5).
        adam_eps: AdamW epsilon (RAFT: 1e-8).
        scheduler: ``"onecycle"`` (RAFT's) or ``"constant"``.
        pct_start: fraction of steps spent warming up (RAFT: 0.05).
        image_log_every_n_epochs: log flow colour images for the first validation batch every N epochs
            (0 disables).
        max_logged_images: images per logging call.
        backbone: the old name of ``flow_net`` (accepted with a ``DeprecationWarning``).
        init_weights: start from the flow weights of this file (any kind
            :func:`~evo_toolkit.odometry.checkpoints.load_flow_weights` reads: a TartanEVO file, a
            FlowModule/PoseModule checkpoint, an official E-RAFT file; strict), or ``"shipped"`` for
            the bundled TartanEVO checkpoint's flow network; ``None`` starts from scratch. A fine-tuning
            initialisation, not a resume (``--ckpt_path`` resumes a run).

    Batch keys: ``voxel_t0``, ``voxel_t1`` (or ``histogram``), ``flow``, ``flow_valid``.
    Logged: ``train/loss``, ``train/epe``, ``val/epe``, ``val/1pe_acc`` ... (``{stage}/epe``,
    ``{stage}/acc_{n}px``).
    """

    def __init__(
        self,
        flow_net: nn.Module | None = None,
        loss: nn.Module | None = None,
        iters: int = 12,
        val_iters: int | None = None,
        lr: float = 2e-4,
        weight_decay: float = 1e-5,
        adam_eps: float = 1e-8,
        scheduler: Literal["onecycle", "constant"] = "onecycle",
        pct_start: float = 0.05,
        image_log_every_n_epochs: int = 1,
        max_logged_images: int = 4,
        backbone: nn.Module | None = None,
        init_weights: str | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["flow_net", "backbone", "loss"])
        if backbone is not None:
            if flow_net is not None:
                raise ValueError("FlowModule: give flow_net only ('backbone' is its old name)")
            warnings.warn(
                "FlowModule: 'backbone' is now 'flow_net' (in recipes: model.init_args.flow_net)",
                DeprecationWarning,
                stacklevel=2,
            )
            flow_net = backbone
        if flow_net is None:
            raise ValueError("FlowModule: flow_net is required (model.init_args.flow_net in recipes)")
        self.flow_net = flow_net
        if init_weights is not None:
            from evo_toolkit.odometry.checkpoints import default_checkpoint, load_flow_weights

            load_flow_weights(flow_net, default_checkpoint() if init_weights == "shipped" else init_weights)
        if loss is None:
            loss = MultiScaleFlowLoss() if isinstance(flow_net, EVFlowNet) else SequenceLoss(gamma=0.8)
        self.loss = loss
        self.iters = iters
        self.val_iters = val_iters if val_iters is not None else iters
        # One metric instance per stage (never shared across train/val/test); "train"/"val" are not
        # valid ModuleDict keys (they shadow nn.Module methods), hence the "_stage" suffix.
        self.metrics = nn.ModuleDict(
            {
                f"{stage}_stage": nn.ModuleDict(
                    {"epe": EndPointError(), "acc": NPixelAccuracy(thresholds=(1, 3, 5))}
                )
                for stage in ("train", "val", "test")
            }
        )

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        """Rename the ``backbone.*`` weights of checkpoints written before the rename to ``flow_net.*``."""
        from evo_toolkit.odometry.checkpoints import upgrade_flow_module_state

        upgrade_flow_module_state(checkpoint)

    def forward(self, batch: dict[str, Any], iters: int | None = None) -> list[torch.Tensor]:
        """Flow predictions for a batch (list, last = final)."""
        return predict_flow(self.flow_net, batch, iters=iters if iters is not None else self.val_iters)[0]

    # ------------------------------------------------------------------------------------ steps
    def _loss(self, preds: list[torch.Tensor], batch: dict[str, Any]) -> torch.Tensor:
        return self.loss(preds, batch["flow"], batch["flow_valid"])

    def _update_metrics(self, stage: str, pred: torch.Tensor, batch: dict[str, Any]) -> None:
        m = self.metrics[f"{stage}_stage"]
        m["epe"].update(pred.detach().float(), batch["flow"], batch["flow_valid"])
        m["acc"].update(pred.detach().float(), batch["flow"], batch["flow_valid"])

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        """One optimisation step; returns the loss."""
        preds, _ = predict_flow(self.flow_net, batch, iters=self.iters)
        loss = self._loss(preds, batch)
        bs = batch["flow"].shape[0]
        self.log("train/loss", loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=bs)
        self.metrics["train_stage"]["epe"](preds[-1].detach().float(), batch["flow"], batch["flow_valid"])
        self.log("train/epe", self.metrics["train_stage"]["epe"], on_step=True, on_epoch=True, batch_size=bs)
        return loss

    def _eval_step(self, stage: str, batch: dict[str, Any], batch_idx: int) -> None:
        preds, _ = predict_flow(self.flow_net, batch, iters=self.val_iters)
        bs = batch["flow"].shape[0]
        self.log(f"{stage}/loss", self._loss(preds, batch), on_epoch=True, batch_size=bs)
        self._update_metrics(stage, preds[-1], batch)
        self.log(
            f"{stage}/epe", self.metrics[f"{stage}_stage"]["epe"], on_epoch=True, batch_size=bs, prog_bar=True
        )
        if stage == "val" and batch_idx == 0:
            self._maybe_log_images(preds[-1], batch)

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        """Validate one batch."""
        self._eval_step("val", batch, batch_idx)

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        """Test one batch."""
        self._eval_step("test", batch, batch_idx)

    def _epoch_end(self, stage: str) -> None:
        acc = self.metrics[f"{stage}_stage"]["acc"]
        values = acc.compute()
        self.log_dict({f"{stage}/{k}": v for k, v in values.items()})
        acc.reset()

    def on_validation_epoch_end(self) -> None:
        """Log the epoch-level metrics."""
        self._epoch_end("val")

    def on_test_epoch_end(self) -> None:
        """Log the epoch-level metrics (and write outputs where configured)."""
        self._epoch_end("test")

    def predict_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, torch.Tensor]:
        """Predictions for one batch."""
        preds, _ = predict_flow(self.flow_net, batch, iters=self.val_iters)
        return {"flow": preds[-1]}

    # -------------------------------------------------------------------------------- images
    def _maybe_log_images(self, pred: torch.Tensor, batch: dict[str, Any]) -> None:
        every = self.hparams.image_log_every_n_epochs
        if not every or self.current_epoch % every or self.logger is None or self.trainer.sanity_checking:
            return
        k = min(self.hparams.max_logged_images, pred.shape[0])
        gt = batch["flow"][:k].float()
        valid = batch["flow_valid"][:k]
        max_flow = torch.linalg.vector_norm(gt, dim=1)[valid].max() if valid.any() else None
        max_flow_px = float(max_flow) if max_flow is not None and max_flow > 0 else None
        pred_img = flow_to_color(pred[:k].detach().float(), max_flow_px=max_flow_px)
        gt_img = flow_to_color(gt * valid[:, None], max_flow_px=max_flow_px)
        rows = torch.cat([gt_img, pred_img], dim=-1)  # (k, 3, H, 2W): ground truth | prediction
        log_images(self.logger, "val/flow_gt_vs_pred", list(rows), step=self.global_step)

    # ----------------------------------------------------------------------------- optimiser
    def configure_optimizers(self) -> Any:
        """AdamW with the configured schedule."""
        opt = torch.optim.AdamW(
            (p for p in self.parameters() if p.requires_grad),
            lr=self.hparams.lr,
            weight_decay=self.hparams.weight_decay,
            eps=self.hparams.adam_eps,
        )
        if self.hparams.scheduler == "constant":
            return opt
        total = int(self.trainer.estimated_stepping_batches)
        sched = torch.optim.lr_scheduler.OneCycleLR(
            opt,
            max_lr=self.hparams.lr,
            total_steps=max(total, 1) + 100,
            pct_start=self.hparams.pct_start,
            cycle_momentum=False,
            anneal_strategy="linear",
        )
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
