"""Helpers for the command-line, recipe and evaluation tests (``tests/test_cli.py`` & co.).

Import as ``from helpers_cli import ...`` (``tests/`` is on ``sys.path`` under pytest's default import
mode). Everything runs the real ``evo-toolkit`` entry point in-process (:func:`run_cli`), so a test sees
the exit status and the printed output exactly as a user would, without paying for a new interpreter.

The tiny simulated dataset (:data:`SIM_KWARGS`) is the smallest one every model accepts: E-RAFT needs at
least 128x128 px (four correlation levels), so frames are 128x128, sequences 0.2 s long, rendered at
200 Hz with 20 Hz ground truth (3 samples per sequence). :func:`tiny_sim_root` writes it once per test
session under pytest's base temporary folder; the dataset writer reuses finished sequences, so every
module asking for it after the first costs only a directory check.
"""

from __future__ import annotations

import contextlib
import io
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning as L
import pytest
import torch

from evo_toolkit.cli import main

# SimulatedDataModule arguments of the tiny dataset (one train and one val sequence, no test split)
SIM_KWARGS: dict[str, Any] = {
    "train_sequences": 1,
    "val_sequences": 1,
    "test_sequences": 0,
    "duration_s": 0.2,
    "height": 128,
    "width": 128,
    "render_rate_hz": 200.0,
    "gt_rate_hz": 20.0,
    "batch_size": 1,
    "num_workers": 0,
    "crop_size": None,
    "flip": False,
    "simulate_events": True,  # the stage-1 recipe writes ground truth only; the shared data has events
    "progress": False,
}


def sim_data_args(root: str | Path) -> list[str]:
    """LightningCLI overrides that point any recipe's ``data`` at the tiny simulated dataset."""
    out = ["--data", "evo_toolkit.data.SimulatedDataModule", "--data.init_args.root", str(root)]
    for k, v in SIM_KWARGS.items():
        value = "null" if v is None else str(v).lower() if isinstance(v, bool) else str(v)
        out += [f"--data.init_args.{k}", value]
    return out


def tiny_sim_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Root of the tiny simulated dataset (``train/``, ``val/``), written on first use in the session."""
    from evo_toolkit.data.datamodules import SimulatedDataModule

    root = tmp_path_factory.getbasetemp() / "tiny_sim"
    SimulatedDataModule(root=str(root), **SIM_KWARGS).prepare_data()
    return root


def run_cli(args: Sequence[str]) -> tuple[int, str, str]:
    """Run ``evo-toolkit ARGS`` in-process; returns ``(exit status, stdout, stderr)``.

    ``SystemExit`` (argparse, LightningCLI) becomes its code. Any other exception is a failure of the
    command line's error handling (the user would see a traceback), so it is returned as status
    ``-1`` with the traceback in stderr, which the error tests check against.
    """
    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    sys.argv = ["evo-toolkit"]  # args come from the list only (LightningCLI warns about both)
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except Exception:  # noqa: BLE001 - reported to the test, which fails on it
            traceback.print_exc(file=err)
            code = -1
        finally:
            sys.argv = argv
    return int(code), out.getvalue(), err.getvalue()


def make_tartanevo_checkpoint(path: Path, seed: int = 0, flow_iters: int = 2, stage1: bool = False) -> Path:
    """A random small TartanEVO (``eraft-small`` + small TartanVO pose net) saved with ``save_tartanevo``.

    ``stage1`` also stores a second (differently initialised) small pose head as the stage-1 head.
    """
    from evo_toolkit.flow import ERAFT
    from evo_toolkit.odometry import TartanEVO, save_tartanevo
    from evo_toolkit.pose import FlowPoseHead, TartanVOPoseNet

    torch.manual_seed(seed)
    model = TartanEVO(ERAFT(preset="small"), FlowPoseHead(TartanVOPoseNet("small")), flow_iters=flow_iters)
    head1 = FlowPoseHead(TartanVOPoseNet("small")) if stage1 else None
    return save_tartanevo(model, path, metadata={"made_by": "tests/helpers_cli.py"}, stage1_head=head1)


class FlowFrozenProbe(L.Callback):
    """Records, at every training batch of a stage-2 fit, whether the flow network is really frozen.

    ``records`` (a class attribute, so the test can read it after the CLI built and dropped the
    callback) gets one dict per batch: ``flow_training`` (any flow submodule in train mode),
    ``bn_training`` (any BatchNorm in train mode), ``flow_requires_grad`` (any flow parameter
    requiring grad), ``pose_requires_grad`` (all pose-head parameters requiring grad) and
    ``optimizer_has_flow`` (a flow parameter in the optimiser).
    """

    records: list[dict[str, bool]] = []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        """Record the state the flow network is in while the batch is trained on."""
        flow = pl_module.flow_net
        flow_ids = {id(p) for p in flow.parameters()}
        opt_ids = {id(p) for opt in trainer.optimizers for g in opt.param_groups for p in g["params"]}
        type(self).records.append(
            {
                "flow_training": any(m.training for m in flow.modules()),
                "bn_training": any(
                    m.training for m in flow.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)
                ),
                "flow_requires_grad": any(p.requires_grad for p in flow.parameters()),
                "pose_requires_grad": all(p.requires_grad for p in pl_module.pose_head.parameters()),
                "optimizer_has_flow": bool(flow_ids & opt_ids),
            }
        )
