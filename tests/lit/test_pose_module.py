"""PoseModule (two-stage fine-tuning); OdometryModule is tested in test_odometry_module.py."""

from __future__ import annotations

import lightning as L
import pytest
import torch

from evo_toolkit.flow import ERAFT
from evo_toolkit.lit import PoseModule, load_flow_weights
from evo_toolkit.pose import FlowPoseHead, TartanVOPoseNet
from evo_toolkit.utils.errors import CheckpointError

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
        num_sanity_val_steps=0,
    )
    args.update(kw)
    return L.Trainer(**args)


def _head() -> FlowPoseHead:
    return FlowPoseHead(TartanVOPoseNet("small"))


class TestPoseModule:
    def test_stage1_fit_and_trajectory_metrics(self, tmp_path):
        module = PoseModule(_head(), flow_source="ground_truth", lr=1e-3)
        trainer = _trainer(tmp_path, max_steps=2, limit_val_batches=2)
        trainer.fit(module, loader(4, batch_size=2), loader(4, batch_size=2))
        m = trainer.callback_metrics
        for key in (
            "train/loss",
            "val/loss",
            "val/trans_dir_err_deg",
            "val/rot_err_deg",
            "val/ate_sim3_m",
            "val/mpe_pct",
        ):
            assert key in m and torch.isfinite(m[key]), key
        trainer.save_checkpoint(tmp_path / "stage1.ckpt")

    def test_stage2_freezes_flow_and_loads_weights(self, tmp_path):
        flow = ERAFT(preset="small")
        torch.save({"model": flow.state_dict()}, tmp_path / "eraft.tar")  # official E-RAFT file format
        stage1 = PoseModule(_head(), flow_source="ground_truth")
        _trainer(tmp_path, max_steps=1, limit_val_batches=0).fit(stage1, loader(2))
        ckpt = tmp_path / "stage1.ckpt"
        torch.save({"state_dict": stage1.state_dict()}, ckpt)

        module = PoseModule(
            _head(),
            flow_net=ERAFT(preset="small"),
            flow_source="network",
            flow_checkpoint=str(tmp_path / "eraft.tar"),
            pose_checkpoint=str(ckpt),
            flow_iters=1,
        )
        for a, b in zip(flow.state_dict().values(), module.flow_net.state_dict().values()):
            torch.testing.assert_close(a, b)
        for a, b in zip(stage1.pose_head.state_dict().values(), module.pose_head.state_dict().values()):
            torch.testing.assert_close(a, b)
        flow_before = {k: v.clone() for k, v in module.flow_net.state_dict().items()}
        pose_before = [p.detach().clone() for p in module.pose_head.parameters()]

        class CheckFrozen(L.Callback):
            def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
                assert not pl_module.flow_net.training, "frozen flow net must stay in eval mode"
                assert all(not p.requires_grad for p in pl_module.flow_net.parameters())

        _trainer(tmp_path, max_steps=2, limit_val_batches=0, callbacks=[CheckFrozen()]).fit(module, loader(4))
        for k, v in module.flow_net.state_dict().items():
            torch.testing.assert_close(v, flow_before[k])  # BN running stats included
        assert any(not torch.equal(a, b) for a, b in zip(pose_before, module.pose_head.parameters()))

    def test_exception(self, tmp_path):
        with pytest.raises(ValueError, match="needs a flow_net"):
            PoseModule(_head(), flow_source="network")
        with pytest.raises(ValueError, match="flow_source"):
            PoseModule(_head(), flow_source="gt")
        torch.save({"state_dict": {"backbone.x": torch.zeros(1)}}, tmp_path / "bad.ckpt")
        with pytest.raises(CheckpointError, match="does not match"):
            load_flow_weights(ERAFT(preset="small"), tmp_path / "bad.ckpt")
        with pytest.raises(FileNotFoundError):
            PoseModule(_head(), pose_checkpoint=str(tmp_path / "missing.ckpt"))
