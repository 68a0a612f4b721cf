"""EvoCLI: the datamodule's num_bins follow the model's flow network (link_arguments); recipe presets."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest
import torch
import yaml

from evo_toolkit.flow import ERAFT
from evo_toolkit.lit.cli import EvoCLI, expand_presets, flow_net_num_bins
from evo_toolkit.odometry import TartanEVO, save_tartanevo
from evo_toolkit.pose import FlowPoseHead, TartanVOPoseNet
from evo_toolkit.utils.errors import DataFormatError, EvoToolkitError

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


def _write(path: Path, text: str) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return str(path)


def test_expand_presets_puts_a_recipes_presets_before_it(tmp_path):
    cpu = _write(tmp_path / "base" / "cpu.yaml", "trainer: {accelerator: cpu}\n")
    log = _write(tmp_path / "base" / "log.yaml", "presets: [cpu.yaml]\ntrainer: {logger: false}\n")
    recipe = _write(tmp_path / "flow" / "r.yaml", "presets: [../base/log.yaml]\ntrainer: {max_epochs: 2}\n")
    plain = _write(tmp_path / "flow" / "plain.yaml", "trainer: {max_epochs: 3}\n")
    # presets in order, a preset's own presets before it, the recipe last; other arguments untouched
    assert expand_presets(["fit", "--config", recipe, "--trainer.max_epochs", "4"]) == [
        "fit", "--config", cpu, "--config", log, "--config", recipe, "--trainer.max_epochs", "4"
    ]  # fmt: skip
    assert expand_presets(["-c", recipe]) == expand_presets([f"--config={recipe}"]) == [
        "--config", cpu, "--config", log, "--config", recipe
    ]  # fmt: skip
    # a file without presets, config strings (one longer than a file name may be) and a missing file are
    # jsonargparse's to read
    long_string = "trainer: {max_epochs: 1}  # " + "x" * 300
    for args in (["--config", plain], ["--config", "trainer: {max_epochs: 1}"], ["--config", long_string],
                 ["--config", "no/such.yaml"]):  # fmt: skip
        assert expand_presets(args) == args


def test_expand_presets_errors_name_the_recipe(tmp_path):
    missing = _write(tmp_path / "r.yaml", "presets: [../base/nothing.yaml]\n")
    with pytest.raises(FileNotFoundError, match=r"r\.yaml: preset '../base/nothing.yaml' not found"):
        expand_presets(["--config", missing])
    not_a_list = _write(tmp_path / "s.yaml", "presets: ../base/cpu.yaml\n")
    with pytest.raises(DataFormatError, match=r"s\.yaml: 'presets' must be a list"):
        expand_presets(["--config", not_a_list])
    _write(tmp_path / "a.yaml", "presets: [b.yaml]\n")
    _write(tmp_path / "b.yaml", "presets: [a.yaml]\n")
    with pytest.raises(DataFormatError, match="cycle"):
        expand_presets(["--config", str(tmp_path / "a.yaml")])
    with pytest.raises(EvoToolkitError, match="recipe key"):
        expand_presets(["fit", "--presets", "x.yaml"])


def test_presets_compose_through_the_cli(tmp_path):
    """A recipe's presets reach the Trainer; the recipe and the command line win over them."""
    recipes = tmp_path / "recipes"
    for folder in ("base", "data"):
        shutil.copytree(RECIPES / folder, recipes / folder)
    text = (RECIPES / "flow" / "pretrain_eraft_small.yaml").read_text()
    text = text.replace("max_epochs: 6", "max_epochs: 6\n  log_every_n_steps: 3")
    recipe = _write(recipes / "flow" / "r.yaml", text)
    cli = EvoCLI(args=["--config", recipe, "--trainer.max_epochs", "2"], run=False)
    assert cli.trainer.max_epochs == 2  # the command line
    assert cli.trainer.log_every_n_steps == 3  # the recipe, over its preset's 5
    assert cli.trainer.gradient_clip_val == 1.0  # trainer_cpu.yaml
    assert type(cli.trainer.logger).__name__ == "WandbLogger"  # logger_wandb.yaml ...
    logger = cli.config.trainer.logger.init_args
    assert (logger.offline, logger.name) == (True, "pretrain_eraft_small")  # ... offline, the recipe's name
    saved = yaml.safe_load(cli.parser.dump(cli.config))  # what SaveConfigCallback writes
    assert "presets" not in saved and saved["trainer"]["gradient_clip_val"] == 1.0  # the values instead
