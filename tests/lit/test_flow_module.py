"""FlowModule: training/validation steps, metrics, image logging, optimiser, checkpoint reload."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from lightning.pytorch.loggers import CSVLogger

from evo_toolkit.flow import ERAFT, EVFlowNet
from evo_toolkit.flow.losses import MultiScaleFlowLoss, SequenceLoss
from evo_toolkit.lit import FlowModule

from .helpers import loader


def _trainer(tmp_path, **kw) -> L.Trainer:
    args = dict(
        accelerator="cpu",
        devices=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
    )
    args.update(kw)
    return L.Trainer(**args)


class TestFlowModule:
    def test_default_losses(self):
        assert isinstance(FlowModule(ERAFT(preset="small")).loss, SequenceLoss)
        assert isinstance(FlowModule(EVFlowNet()).loss, MultiScaleFlowLoss)

    def test_fit_eraft_logs_metrics_and_images(self, tmp_path):
        module = FlowModule(ERAFT(preset="small"), iters=2, val_iters=2, lr=1e-3)
        logger = CSVLogger(tmp_path, name="flow")
        trainer = _trainer(
            tmp_path,
            max_steps=2,
            limit_val_batches=1,
            logger=logger,
            log_every_n_steps=1,
            num_sanity_val_steps=0,
        )
        before = [p.detach().clone() for p in module.flow_net.parameters()]
        trainer.fit(module, loader(4), loader(2))
        metrics = trainer.callback_metrics
        for key in ("train/loss", "val/epe", "val/acc_1px", "val/acc_3px", "val/acc_5px"):
            assert key in metrics and torch.isfinite(metrics[key])
        assert 0.0 <= float(metrics["val/acc_5px"]) <= 1.0
        changed = any(not torch.equal(a, b) for a, b in zip(before, module.flow_net.parameters()))
        assert changed, "parameters did not move"
        images = list((tmp_path / "flow").rglob("images/val/flow_gt_vs_pred/*.png"))
        assert images, "no flow colour images logged"

    def test_val_epe_matches_functional(self, tmp_path):
        from evo_toolkit.metrics.functional import end_point_error

        module = FlowModule(ERAFT(preset="small"), iters=2, val_iters=2, image_log_every_n_epochs=0)
        val = loader(2, batch_size=2)
        out = _trainer(tmp_path).validate(module, val, verbose=False)[0]
        batch = next(iter(val))
        module.eval()  # validate() restores train mode afterwards; BN must use running statistics
        with torch.no_grad():
            pred = module(batch, iters=2)[-1]
        expected = end_point_error(pred, batch["flow"], batch["flow_valid"])
        assert out["val/epe"] == pytest.approx(float(expected), rel=1e-4)

    def test_evflownet_step(self, tmp_path):
        module = FlowModule(EVFlowNet(), lr=1e-4)
        _trainer(tmp_path, fast_dev_run=True).fit(module, loader(2), loader(2))

    def test_scheduler_and_checkpoint_reload(self, tmp_path):
        module = FlowModule(ERAFT(preset="small"), iters=1, val_iters=1, lr=3e-4, image_log_every_n_epochs=0)
        trainer = _trainer(tmp_path, max_steps=2, limit_val_batches=1, num_sanity_val_steps=0)
        trainer.fit(module, loader(4), loader(2))
        sched = trainer.lr_scheduler_configs[0].scheduler
        assert isinstance(sched, torch.optim.lr_scheduler.OneCycleLR)
        path = tmp_path / "m.ckpt"
        trainer.save_checkpoint(path)
        reloaded = FlowModule.load_from_checkpoint(path, flow_net=ERAFT(preset="small"), map_location="cpu")
        for a, b in zip(module.state_dict().values(), reloaded.state_dict().values()):
            torch.testing.assert_close(a, b)
        assert reloaded.hparams.lr == 3e-4


def test_init_weights_from_the_shipped_checkpoint(tmp_path):
    import torch

    from evo_toolkit.flow import ERAFT
    from evo_toolkit.lit import FlowModule
    from evo_toolkit.odometry import default_checkpoint, load_tartanevo
    from evo_toolkit.utils.errors import CheckpointError

    shipped, _ = load_tartanevo(default_checkpoint())
    module = FlowModule(flow_net=ERAFT(in_channels=15, preset="small"), init_weights="shipped")
    for k, v in shipped.flow_net.state_dict().items():
        assert torch.equal(module.flow_net.state_dict()[k], v), k
    torch.save({"state_dict": {"pose_head.x": torch.zeros(1)}}, tmp_path / "no_flow.ckpt")
    with pytest.raises(CheckpointError, match="no_flow.ckpt"):
        FlowModule(flow_net=ERAFT(in_channels=15, preset="small"),
                   init_weights=str(tmp_path / "no_flow.ckpt"))
