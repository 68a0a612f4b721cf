"""EvoCLI: the datamodule's num_bins comes from the model's flow network (link_arguments)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from evo_toolkit.flow import ERAFT
from evo_toolkit.lit.cli import EvoCLI, flow_net_num_bins
from evo_toolkit.odometry import TartanEVO, save_tartanevo
from evo_toolkit.pose import FlowPoseHead, TartanVOPoseNet

RECIPES = Path(__file__).resolve().parents[2] / "recipes"


@pytest.fixture(autouse=True)
def _argv(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["evo-toolkit"])


def _bins(*args: str) -> int:
    cli = EvoCLI(args=list(args), run=False)
    return int(cli.datamodule.hparams.num_bins)


def test_num_bins_follow_the_flow_network(tmp_path):
    flow = str(RECIPES / "flow" / "pretrain_eraft_small.yaml")
    assert _bins("--config", flow) == 15
    assert _bins("--config", flow, "--model.init_args.flow_net.init_args.in_channels", "5") == 5
    # a recipe cannot set another value beside it: the link decides
    assert _bins("--config", flow, "--model.init_args.flow_net.init_args.in_channels", "5",
                 "--data.init_args.num_bins", "15") == 5  # fmt: skip
    # models without a voxel flow network: the default
    assert _bins("--config", str(RECIPES / "pose" / "stage1_gt_flow.yaml")) == 15
    assert _bins("--config", str(RECIPES / "flow" / "pretrain_evflownet.yaml")) == 15


def test_num_bins_of_an_odometry_module_checkpoint(tmp_path):
    torch.manual_seed(0)
    model = TartanEVO(ERAFT(in_channels=5, preset="small"), FlowPoseHead(TartanVOPoseNet("small")))
    path = save_tartanevo(model, tmp_path / "bins5.pt")
    recipe = str(RECIPES / "pose" / "test_tartanevo.yaml")
    assert _bins("--config", recipe, "--model.init_args.checkpoint", str(path)) == 5
    assert _bins("--config", recipe) == 15  # the shipped checkpoint's


def test_compute_fn_alone():
    assert flow_net_num_bins(None) == 15
