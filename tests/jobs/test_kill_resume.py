"""Jobs that survive ``kill -9``: ``evo-toolkit fit`` and ``evo-toolkit simulate`` killed mid-run and run
again end where an uninterrupted run ends (bit for bit).

The commands run as real subprocesses (``python -m evo_toolkit.cli``) and are killed with ``SIGKILL``,
either by the test (at an arbitrary moment once a checkpoint exists) or by :mod:`kill_callback` at a
chosen training step (mid-epoch, deterministic). ``fit`` resumes with ``--ckpt_path .../last.ckpt``
(see ``evo_toolkit.data.resumable`` for what makes that exact); ``simulate`` is simply run again (the
writer resumes unfinished sequences from their ``_sim/state.pt``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml

from helpers_cli import run_cli

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", WANDB_MODE="disabled")
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(REPO / "src"), env.get("PYTHONPATH", "")])
    return env


def _cli(args: list[str], **kw) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "evo_toolkit.cli", *args]
    out = {"stdout": subprocess.PIPE, "stderr": subprocess.STDOUT, "text": True}
    return subprocess.Popen(cmd, env=_env(), **out, **kw)


def _finish(p: subprocess.Popen, timeout: float = 600) -> tuple[int, str]:
    out, _ = p.communicate(timeout=timeout)
    return p.returncode, out


def _kill_when(p: subprocess.Popen, ready, timeout: float = 600) -> None:
    """SIGKILL ``p`` as soon as ``ready()`` is true (polled every 50 ms)."""
    t0 = time.monotonic()
    while not ready():
        assert p.poll() is None, f"the run ended before it could be killed:\n{p.communicate()[0][-3000:]}"
        assert time.monotonic() - t0 < timeout, "timed out waiting for the kill point"
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=60)
    assert p.returncode == -signal.SIGKILL


def _tree(root: Path) -> dict[str, bytes]:
    return {str(f.relative_to(root)): f.read_bytes() for f in sorted(root.rglob("*")) if f.is_file()}


# =============================================================================================== simulate
# 0.4 s at 200 Hz: 80 rendered frames, two resumable segments of 50 (the writer's default)
_SIM = (
    "--num-sequences 1 --duration-s 0.4 --height 16 --width 24 --render-rate-hz 200 --gt-rate-hz 20 --seed 3"
)
_SIM = [*_SIM.split(), "--no-compression"]


def _simulate_in(cwd: Path) -> None:
    """``evo-toolkit simulate --output data ...`` in-process from ``cwd`` (index.json records the path)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(cwd)
        code, out, err = run_cli(["simulate", "--output", "data", *_SIM])
    assert code == 0, err


@pytest.fixture(scope="module")
def sim_reference(tmp_path_factory) -> dict[str, bytes]:
    cwd = tmp_path_factory.mktemp("sim_ref")
    _simulate_in(cwd)
    return _tree(cwd / "data")


def test_simulate_kill9_then_rerun_is_byte_identical(sim_reference, tmp_path):
    root = tmp_path / "data"
    p = _cli(["simulate", "--output", "data", *_SIM], cwd=tmp_path)
    # the first resumable segment is on disk: the sequence is half simulated
    _kill_when(p, lambda: any(root.glob(".*.partial/_sim/state.pt")))
    assert not [d for d in root.iterdir() if d.is_dir() and not d.name.startswith(".")], (
        "no finished sequence yet"
    )
    _simulate_in(tmp_path)  # the same command again
    got = _tree(root)
    assert sorted(got) == sorted(sim_reference), "different files (or a partial one left behind)"
    for name, data in sim_reference.items():
        assert got[name] == data, name


# ==================================================================================================== fit
def _fit_config(root: Path, data_root: Path, every_n_train_steps: int = 1) -> Path:
    """A stage-1 pose run (small TartanVO head on ground-truth flow): 64x80 px, 9 batches per epoch."""
    cfg = {
        "seed_everything": 0,
        "trainer": {
            "accelerator": "cpu", "devices": 1, "max_epochs": 3, "logger": False,
            "enable_progress_bar": False, "enable_model_summary": False, "num_sanity_val_steps": 0,
            "limit_val_batches": 0,
            "default_root_dir": str(root),
            "callbacks": [{"class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                           "init_args": {"dirpath": str(root / "checkpoints"), "filename": "last",
                                         "every_n_train_steps": every_n_train_steps}}],
        },
        "model": {
            "class_path": "evo_toolkit.lit.PoseModule",
            "init_args": {
                "pose_head": {"class_path": "evo_toolkit.pose.FlowPoseHead", "init_args": {"pose_net": {
                    "class_path": "evo_toolkit.pose.TartanVOPoseNet", "init_args": {"preset": "small"}}}},
                "flow_source": "ground_truth", "lr": 1.0e-3, "scheduler": "cosine",
            },
        },
        "data": {
            "class_path": "evo_toolkit.data.SimulatedDataModule",
            "init_args": {
                "root": str(data_root), "simulate_events": False, "train_sequences": 2, "val_sequences": 1,
                "test_sequences": 0, "duration_s": 0.5, "height": 64, "width": 80, "gt_rate_hz": 20.0,
                "render_rate_hz": 100.0, "batch_size": 2, "num_workers": 0, "crop_size": None, "flip": False,
                "progress": False,
            },
        },
    }  # fmt: skip
    root.mkdir(parents=True, exist_ok=True)
    path = root / "fit.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.fixture(scope="module")
def fit_data(tmp_path_factory) -> Path:
    from evo_toolkit.data.datamodules import SimulatedDataModule

    root = tmp_path_factory.mktemp("fit_data")
    init = yaml.safe_load(_fit_config(root / "cfg", root).read_text())["data"]["init_args"]
    SimulatedDataModule(**init).prepare_data()
    return root


@pytest.fixture(scope="module")
def uninterrupted(fit_data, tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("fit_ref")
    code, out = _finish(_cli(["fit", "--config", str(_fit_config(root, fit_data))]))
    assert code == 0, out[-3000:]
    return torch.load(root / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)


def _assert_same_run(resumed: dict, reference: dict) -> None:
    assert resumed["global_step"] == reference["global_step"] == 27 and resumed["epoch"] == reference["epoch"]
    for k, v in reference["state_dict"].items():
        assert torch.equal(resumed["state_dict"][k], v), f"weights differ: {k}"
    for a, b in zip(resumed["optimizer_states"][0]["state"].values(),
                    reference["optimizer_states"][0]["state"].values(), strict=True):  # fmt: skip
        for key in a:
            assert torch.equal(torch.as_tensor(a[key]), torch.as_tensor(b[key])), (
                f"optimizer state differs: {key}"
            )
    assert resumed["lr_schedulers"] == reference["lr_schedulers"]


@pytest.mark.slow
def test_fit_kill9_mid_epoch_resumes_to_the_same_weights(fit_data, uninterrupted, tmp_path):
    """Killed by the callback right after step 13 (epoch 1, batch 4 of 9; last.ckpt holds step 12)."""
    cfg = _fit_config(tmp_path, fit_data)
    ckpt = tmp_path / "checkpoints" / "last.ckpt"
    code, out = _finish(_cli(["fit", "--config", str(cfg), "--trainer.callbacks+=kill_callback.KillAtStep",
                              "--trainer.callbacks.step", "13"]))  # fmt: skip
    assert code == -signal.SIGKILL, out[-3000:]
    saved = torch.load(ckpt, map_location="cpu", weights_only=False)
    assert (saved["global_step"], saved["epoch"]) == (12, 1)  # mid-epoch: 3 of epoch 1's 9 batches done
    code, out = _finish(_cli(["fit", "--config", str(cfg), "--ckpt_path", str(ckpt)]))
    assert code == 0, out[-3000:]
    assert "not resumable" not in out
    _assert_same_run(torch.load(ckpt, map_location="cpu", weights_only=False), uninterrupted)


@pytest.mark.slow
def test_fit_kill9_at_any_moment_resumes_to_the_same_weights(fit_data, uninterrupted, tmp_path):
    """``kill -9`` from outside as soon as a checkpoint past step 5 exists (wherever the run then is)."""
    cfg = _fit_config(tmp_path, fit_data)
    ckpt = tmp_path / "checkpoints" / "last.ckpt"

    def past_step_5() -> bool:
        try:
            return torch.load(ckpt, map_location="cpu", weights_only=False)["global_step"] >= 5
        except (FileNotFoundError, RuntimeError, EOFError):
            return False

    _kill_when(_cli(["fit", "--config", str(cfg)]), past_step_5)
    code, out = _finish(_cli(["fit", "--config", str(cfg), "--ckpt_path", str(ckpt)]))
    assert code == 0, out[-3000:]
    _assert_same_run(torch.load(ckpt, map_location="cpu", weights_only=False), uninterrupted)
