"""The ``evo-toolkit`` command line end to end: tools (simulate, stats, check-data, odometry) and training.

Everything goes through :func:`evo_toolkit.cli.main` in-process (:func:`helpers_cli.run_cli`), with the
exit status and the printed text checked as a user would see them. Training runs are real but short
(two optimiser steps on the tiny simulated dataset of :mod:`helpers_cli`): a flow pretraining run with a
checkpoint, its resumption with ``--ckpt_path``, ``FlowModule.load_from_checkpoint`` outside the CLI, and
the thesis' stage 1 -> stage 2 hand-over with a frozen flow network.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import h5py
import pytest
import torch
import yaml

from evo_toolkit.flow import ERAFT
from evo_toolkit.jobs.demo import demo_summary
from evo_toolkit.jobs.odometry import METRIC_COLUMNS
from evo_toolkit.lit import FlowModule, PoseModule
from evo_toolkit.metrics.functional import absolute_trajectory_error, relative_pose_error
from evo_toolkit.odometry import load_tartanevo
from evo_toolkit.trajectory.io import read_tum
from helpers_cli import FlowFrozenProbe, make_tartanevo_checkpoint, run_cli, sim_data_args, tiny_sim_root

REPO = Path(__file__).resolve().parents[1]
FLOW_RECIPE = str(REPO / "recipes" / "flow" / "pretrain_eraft_small.yaml")
STAGE1_RECIPE = str(REPO / "recipes" / "pose" / "stage1_gt_flow.yaml")
STAGE2_RECIPE = str(REPO / "recipes" / "pose" / "stage2_frozen_flow.yaml")
CSV_LOGGER = str(REPO / "recipes" / "base" / "logger_csv.yaml")


def _ok(result: tuple[int, str, str]) -> str:
    code, out, err = result
    assert code == 0, f"exit {code}\nstdout:\n{out}\nstderr:\n{err}"
    return out


def _clear_failure(result: tuple[int, str, str], *needles: str) -> str:
    """A non-zero exit with a one-line message naming ``needles``, and no traceback."""
    code, out, err = result
    assert code not in (0, -1), f"exit {code}\nstderr:\n{err}"
    assert "Traceback" not in err, err
    for n in needles:
        assert n in err, f"{n!r} not in the error message:\n{err}"
    return err


# =============================================================================================== help
def test_help_lists_every_command():
    code, out, _ = run_cli(["--help"])
    assert code == 0
    for cmd in ("simulate", "stats", "check-data", "odometry", "demo", "evaluate", "fit", "validate", "test",
                "predict"):
        assert cmd in out
    code, out, _ = run_cli([])  # no command: the help, and a usage error status
    assert code == 2 and "simulate" in out
    code, _, err = run_cli(["no-such-command"])
    assert code == 2 and "invalid choice" in err


def test_lightning_subcommand_help():
    out = _ok(run_cli(["fit", "--help"]))
    assert "--config" in out and "--trainer" in out and "--ckpt_path" in out


# ======================================================================================== simulate
SIM_ARGS = ["--num-sequences", "1", "--duration-s", "0.15", "--height", "32", "--width", "48",
            "--render-rate-hz", "200", "--gt-rate-hz", "20", "--speeds", "fast", "--lightings", "bright",
            "--seed", "3"]


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> tuple[Path, str]:
    root = tmp_path_factory.mktemp("cli_sim") / "data"
    out = _ok(run_cli(["simulate", "--output", str(root), *SIM_ARGS]))
    return root, out


class TestSimulate:
    def test_writes_a_dataset(self, simulated):
        root, out = simulated
        index = json.loads((root / "index.json").read_text())
        assert [s["name"] for s in index["sequences"]] == ["seq_000_fast_bright"]
        seq = root / "seq_000_fast_bright"
        meta = json.loads((seq / "meta.json").read_text())
        assert meta["complete"] is True
        assert (meta["height"], meta["width"]) == (32, 48)
        assert meta["spec"]["speed"] == "fast" and meta["spec"]["lighting"] == "bright"
        with h5py.File(seq / "events_lcam_front" / "events.h5", "r") as f:
            n = f["events/t"].shape[0]
        assert n == meta["num_events"] == index["sequences"][0]["num_events"] > 0
        assert f"{n:,} events" in out and "(written)" in out
        assert meta["num_frames"] == 4  # 0.15 s at 20 Hz: frames at 0, 50, 100, 150 ms
        assert len(list((seq / "flow_lcam_front").glob("*.png"))) == 3
        assert len((seq / "pose_lcam_front.txt").read_text().split("\n")) >= 4

    def test_adaptive_sampling(self, tmp_path):
        args = ["simulate", "--output", str(tmp_path), *SIM_ARGS, "--speeds", "slow",
                "--sampling", "adaptive"]
        _ok(run_cli(args))
        (seq,) = [p for p in tmp_path.iterdir() if p.is_dir()]
        meta = json.loads((seq / "meta.json").read_text())
        assert meta["settings"]["sampling"] == "adaptive" and meta["simulator"]["sampling"] == "adaptive"
        assert 4 <= meta["num_rendered_frames"] < 31  # fewer than the 200 Hz grid of 0.15 s, GT frames kept
        assert meta["num_events"] > 0

    def test_rerun_reuses(self, simulated):
        root, _ = simulated
        seq = root / "seq_000_fast_bright"
        before = {p: p.stat().st_mtime_ns for p in seq.rglob("*") if p.is_file()}
        out = _ok(run_cli(["simulate", "--output", str(root), *SIM_ARGS]))
        assert "(reused)" in out and "(written)" not in out
        assert {p: p.stat().st_mtime_ns for p in seq.rglob("*") if p.is_file()} == before

    def test_other_settings_refuse_to_overwrite(self, simulated):
        root, _ = simulated
        args = [a if a != "3" else "4" for a in SIM_ARGS]  # same names, other seed: another sequence
        err = _clear_failure(run_cli(["simulate", "--output", str(root), *args]), "seq_000_fast_bright")
        assert "another spec" in err

    def test_bad_arguments(self, tmp_path):
        code, _, err = run_cli(["simulate", "--output", str(tmp_path), "--speeds", "warp"])
        assert code == 2 and "invalid choice" in err
        _clear_failure(run_cli(["simulate", "--output", str(tmp_path), "--num-sequences", "0"]),
                       "num_sequences")


# =========================================================================================== stats
def test_stats_writes_json_and_plots(simulated, tmp_path):
    root, _ = simulated
    out_dir = tmp_path / "stats"
    out = _ok(run_cli(["stats", str(root), "--output", str(out_dir)]))
    doc = json.loads((out_dir / "stats.json").read_text())
    meta = json.loads((root / "seq_000_fast_bright" / "meta.json").read_text())
    (seq,) = doc["sequences"]
    assert seq["num_events"] == meta["num_events"]
    assert "seq_000_fast_bright" in out
    pngs = sorted(p.name for p in out_dir.glob("stats_*.png"))
    assert {"stats_dataset.png", "stats_seq_000_fast_bright.png"} <= set(pngs)
    assert all((out_dir / p).stat().st_size > 1000 for p in pngs)
    _clear_failure(run_cli(["stats", str(tmp_path / "nothing_here")]), "nothing_here")


# ====================================================================================== check-data
def test_check_data(simulated, tmp_path):
    root, _ = simulated
    out = _ok(run_cli(["check-data", str(root)]))
    assert "seq_000_fast_bright" in out and "OK" in out
    empty = tmp_path / "empty"
    empty.mkdir()
    code, out, err = run_cli(["check-data", str(empty)])
    assert code != 0 and "Traceback" not in err
    # a sequence with its events removed is reported, by name, as not usable
    broken = tmp_path / "broken"
    import shutil

    shutil.copytree(root / "seq_000_fast_bright", broken / "seq_000_fast_bright")
    (broken / "seq_000_fast_bright" / "events_lcam_front" / "events.h5").unlink()
    code, out, err = run_cli(["check-data", str(broken)])
    assert code != 0
    assert "events.h5" in out and "MISSING" in out and "NOT OK" in out


# ======================================================================================== odometry
@pytest.fixture(scope="module")
def sim128(tmp_path_factory) -> Path:
    return tiny_sim_root(tmp_path_factory)


@pytest.fixture(scope="module")
def tartanevo_ckpt(tmp_path_factory) -> Path:
    return make_tartanevo_checkpoint(tmp_path_factory.mktemp("ckpt") / "tartanevo_test.pt")


def _check_odometry_outputs(out_dir: Path, sequence: str) -> dict:
    metrics = json.loads((out_dir / "metrics.json").read_text())
    m = metrics["sequences"][sequence]
    est = read_tum(out_dir / f"{sequence}_estimate.tum")
    ref = read_tum(out_dir / f"{sequence}_reference.tum")
    assert len(est.timestamps_us) == len(ref.timestamps_us) == 4  # t0 of the first sample + 3 samples
    assert torch.equal(est.timestamps_us, ref.timestamps_us)
    # the numbers in metrics.json are the metrics of the written trajectories (TUM keeps ~1e-9 m)
    ate = float(absolute_trajectory_error(est.poses, ref.poses, alignment="sim3"))
    assert m["ate_sim3_m"] == pytest.approx(ate, rel=1e-5, abs=1e-7)
    # GT scale: the steps are metric, so no alignment before relative metrics
    rpe = relative_pose_error(est.poses, ref.poses, delta=1, unit="frames", alignment="none")
    assert m["rpe_trans_m"] == pytest.approx(float(rpe["trans"]["rmse"]), rel=1e-5, abs=1e-7)
    assert m["path_length_m"] == pytest.approx(float(ref.path_length_m()), rel=1e-6)
    # scale from ground truth (TartanVO's protocol): every estimated step has the GT step length
    step_est = torch.linalg.vector_norm(est.positions.diff(dim=0), dim=1)
    step_ref = torch.linalg.vector_norm(ref.positions.diff(dim=0), dim=1)
    torch.testing.assert_close(step_est, step_ref, rtol=1e-5, atol=1e-7)
    assert (out_dir / f"{sequence}_trajectory.png").stat().st_size > 1000
    return metrics


class TestOdometry:
    def test_writes_tum_metrics_and_plot(self, sim128, tartanevo_ckpt, tmp_path):
        data = sim128 / "val"
        (seq,) = [p.name for p in data.iterdir() if p.is_dir()]
        out_dir = tmp_path / "odo"
        out = _ok(run_cli(["odometry", "--data", str(data), "--checkpoint", str(tartanevo_ckpt),
                           "--output", str(out_dir), "--flow-iters", "2"]))
        metrics = _check_odometry_outputs(out_dir, seq)
        assert metrics["scale_source"] == "ground_truth"
        assert metrics["checkpoint"] == str(tartanevo_ckpt)
        assert seq in out and "ate_sim3_m" in out

    def test_lightning_test_recipe_gives_the_command_s_numbers(self, sim128, tartanevo_ckpt, tmp_path):
        # the OdometryModule path (Trainer.test, batches of 2, metrics gathered by the torchmetrics
        # class) and the odometry command (run_odometry over the sequence) report the same metrics
        data = sim128 / "val"
        (seq,) = [p.name for p in data.iterdir() if p.is_dir()]
        _ok(run_cli(["odometry", "--data", str(data), "--checkpoint", str(tartanevo_ckpt),
                     "--output", str(tmp_path / "cmd"), "--pose-head", "auto"]))  # the recipe's learned head
        _ok(run_cli(["test", "--config", str(REPO / "recipes" / "pose" / "test_tartanevo.yaml"),
                     "--model.init_args.checkpoint", str(tartanevo_ckpt),
                     "--model.init_args.output_dir", str(tmp_path / "lit"),
                     "--trainer.default_root_dir", str(tmp_path / "runs"),
                     "--data", "evo_toolkit.data.FolderDataModule", "--data.init_args.test_root", str(data)]))
        cmd = json.loads((tmp_path / "cmd" / "metrics.json").read_text())["sequences"][seq]
        lit = _check_odometry_outputs(tmp_path / "lit", seq)["sequences"][seq]
        for key, value in lit.items():
            assert value == pytest.approx(cmd[key], rel=1e-4, abs=1e-7), key

    @pytest.mark.slow
    def test_network_scale(self, sim128, tartanevo_ckpt, tmp_path):
        out_dir = tmp_path / "odo"
        _ok(run_cli(["odometry", "--data", str(sim128 / "val"), "--checkpoint", str(tartanevo_ckpt),
                     "--output", str(out_dir), "--flow-iters", "2", "--scale", "network"]))
        assert json.loads((out_dir / "metrics.json").read_text())["scale_source"] == "network"

    def test_num_bins_come_from_the_checkpoint(self, sim128, tartanevo_ckpt, tmp_path):
        args = ["odometry", "--data", str(sim128 / "val"), "--checkpoint", str(tartanevo_ckpt),
                "--output", str(tmp_path / "o"), "--num-bins", "5"]
        err = _clear_failure(run_cli(args), "tartanevo_test.pt", "15-bin")
        assert "not 5" in err and "--num-bins" in err

    def test_missing_data_folder(self, tartanevo_ckpt, tmp_path):
        _clear_failure(run_cli(["odometry", "--data", str(tmp_path / "no_such_data"), "--checkpoint",
                                str(tartanevo_ckpt), "--output", str(tmp_path / "o")]), "no_such_data")

    def test_missing_checkpoint(self, sim128, tmp_path):
        _clear_failure(run_cli(["odometry", "--data", str(sim128 / "val"), "--checkpoint",
                                str(tmp_path / "nope.pt"), "--output", str(tmp_path / "o")]), "nope.pt")

    def test_corrupt_checkpoint(self, sim128, tartanevo_ckpt, tmp_path):
        bad = tmp_path / "corrupt.pt"
        bad.write_bytes(tartanevo_ckpt.read_bytes()[:5000])  # a truncated download
        err = _clear_failure(run_cli(["odometry", "--data", str(sim128 / "val"), "--checkpoint", str(bad),
                                      "--output", str(tmp_path / "o")]), "corrupt.pt")
        assert "checkpoint" in err
        assert not (tmp_path / "o" / "metrics.json").exists()

    def test_wrong_kind_of_checkpoint(self, sim128, tmp_path):
        other = tmp_path / "flow_only.pt"
        torch.save({"model": ERAFT(preset="small").state_dict()}, other)  # an E-RAFT file, no pose head
        _clear_failure(run_cli(["odometry", "--data", str(sim128 / "val"), "--checkpoint", str(other),
                                "--output", str(tmp_path / "o")]), "flow_only.pt")


    def test_ground_truth_flow_with_the_stage1_head(self, sim128, tmp_path):
        ckpt = make_tartanevo_checkpoint(tmp_path / "two_heads.pt", stage1=True)
        (seq,) = [p.name for p in (sim128 / "val").iterdir() if p.is_dir()]
        runs = {}
        for source in ("network", "ground_truth"):
            out_dir = tmp_path / source
            out = _ok(run_cli(["odometry", "--data", str(sim128 / "val"), "--checkpoint", str(ckpt),
                               "--output", str(out_dir), "--flow-iters", "2", "--flow-source", source,
                               "--pose-head", "auto"]))
            runs[source] = _check_odometry_outputs(out_dir, seq)
            assert runs[source]["flow_source"] == source
        assert runs["network"]["pose_head"] == "stage2" and runs["ground_truth"]["pose_head"] == "stage1"
        assert "gt_flow_stage1" in out and "flow: ground truth; pose head: stage1" in out
        # another head on other inputs: other motions
        a, b = (runs[s]["sequences"][seq]["rpe_rot_deg"] for s in runs)
        assert a != pytest.approx(b, rel=1e-6)

    def test_stage1_head_missing(self, sim128, tartanevo_ckpt, tmp_path):
        out_dir = tmp_path / "gt"
        _ok(run_cli(["odometry", "--data", str(sim128 / "val"), "--checkpoint", str(tartanevo_ckpt),
                     "--output", str(out_dir), "--flow-source", "ground_truth", "--pose-head", "auto"]))
        # auto: the file's only head
        assert json.loads((out_dir / "metrics.json").read_text())["pose_head"] == "stage2"
        args = ["odometry", "--data", str(sim128 / "val"), "--checkpoint", str(tartanevo_ckpt),
                "--output", str(tmp_path / "o"), "--pose-head", "stage1"]
        _clear_failure(run_cli(args), "tartanevo_test.pt", "stage-1")


def test_parser_imports_neither_torch_nor_lightning():
    # `evo-toolkit --help` and argument errors answer without loading the heavy stack: the parser,
    # every subcommand's --help and a bad argument leave torch / lightning out of sys.modules
    import subprocess
    import sys

    code = """
import contextlib, io, sys
import evo_toolkit.cli as cli
parser = cli.build_parser()
for argv in (["--help"], ["odometry", "--help"], ["demo", "--speed", "bogus"], ["odometry"], []):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            cli.main(argv)
        except SystemExit:
            pass
print(sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "lightning", "numpy", "jsonargparse")))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


def test_moved_names_still_importable_from_cli():
    import evo_toolkit.cli as cli
    from evo_toolkit.jobs import demo, odometry
    from evo_toolkit.lit.cli import EvoCLI

    assert cli.EvoCLI is EvoCLI and cli.run_demo is demo.run_demo and cli.demo_summary is demo.demo_summary
    assert cli.run_odometry_command is odometry.run_odometry_command
    with pytest.raises(AttributeError, match="no_such_name"):
        cli.no_such_name  # noqa: B018


def test_every_tool_names_a_job_that_takes_its_arguments():
    # the TOOLS table names each job as a string: a misspelt one would fail only when the tool runs
    import importlib
    import inspect

    import evo_toolkit.cli as cli

    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert set(cli.TOOLS) | set(cli.LIGHTNING_COMMANDS) == set(sub.choices)
    for name in cli.TOOLS:
        module, function = sub.choices[name].get_default("job")
        params = inspect.signature(getattr(importlib.import_module(module), function)).parameters
        dests = {a.dest for a in sub.choices[name]._actions if a.dest != "help"}
        if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
            assert dests <= set(params), f"{name}: {function} takes no {sorted(dests - set(params))}"


def test_parser_choices_match_the_library():
    import evo_toolkit.cli as cli
    import evo_toolkit.odometry as odometry

    assert cli.FLOW_SOURCES == odometry.FLOW_SOURCES
    assert cli.POSE_HEAD_CHOICES == odometry.POSE_HEAD_CHOICES


# ========================================================================================== export
def test_export_with_a_stage1_head(tmp_path):
    from evo_toolkit.pose import FlowPoseHead, TartanVOPoseNet

    torch.manual_seed(0)
    flow, head2, head1 = ERAFT(preset="small"), FlowPoseHead(TartanVOPoseNet("small")), FlowPoseHead(
        TartanVOPoseNet("small"))
    sd = {f"flow_net.{k}": v for k, v in flow.state_dict().items()}
    sd |= {f"pose_head.{k}": v for k, v in head2.state_dict().items()}
    torch.save({"state_dict": sd, "epoch": 2, "global_step": 20, "hyper_parameters": {"flow_iters": 3}},
               tmp_path / "stage2.ckpt")
    torch.save({"state_dict": {f"pose_head.{k}": v for k, v in head1.state_dict().items()}},
               tmp_path / "stage1.ckpt")
    (tmp_path / "meta.json").write_text(json.dumps({"trained": "in a test"}))
    out = _ok(run_cli(["export", str(tmp_path / "stage2.ckpt"), "--stage1", str(tmp_path / "stage1.ckpt"),
                       "--output", str(tmp_path / "m.pt"), "--metadata", str(tmp_path / "meta.json")]))
    assert "stage-1 pose head" in out and "float32" in out
    for choice, head in (("stage2", head2), ("stage1", head1)):
        model, meta = load_tartanevo(tmp_path / "m.pt", pose_head=choice)
        assert model.flow_iters == 3
        for k, v in head.state_dict().items():
            assert torch.equal(model.pose_head.state_dict()[k], v), k
    assert meta["trained"] == "in a test" and meta["epoch"] == 2
    assert meta["source_checkpoint"] == "stage2.ckpt" and meta["stage1_checkpoint"] == "stage1.ckpt"
    # re-exporting the file (e.g. to float16) keeps the stage-1 head
    _ok(run_cli(["export", str(tmp_path / "m.pt"), "--output", str(tmp_path / "h.pt"), "--half"]))
    assert load_tartanevo(tmp_path / "h.pt")[1]["pose_heads"] == ["stage2", "stage1"]
    assert (tmp_path / "h.pt").stat().st_size < 0.6 * (tmp_path / "m.pt").stat().st_size
    # a flow checkpoint passed as the stage-1 one: a clear error, nothing written
    flow_sd = {f"backbone.{k}": v for k, v in flow.state_dict().items()}
    torch.save({"state_dict": flow_sd}, tmp_path / "flow.ckpt")
    _clear_failure(run_cli(["export", str(tmp_path / "stage2.ckpt"), "--stage1", str(tmp_path / "flow.ckpt"),
                            "--output", str(tmp_path / "x.pt")]), "flow.ckpt", "pose_head")
    assert not (tmp_path / "x.pt").exists()


# ============================================================================================ demo
def _row(ate: float, mpe: float) -> dict[str, float]:
    return {c: 0.0 for c in METRIC_COLUMNS} | {"ate_sim3_m": ate, "mpe_pct": mpe, "rpe_rot_deg": ate + 1}


def test_demo_summary_means_and_ratios():
    def seq(evo, zero, cv):
        return _row(*evo) | {"baselines": {"zero_motion": _row(*zero), "constant_velocity": _row(*cv)}}

    metrics = {"a": seq((0.1, 40.0), (0.4, 100.0), (0.2, 50.0)),
               "b": seq((0.3, 60.0), (0.8, 100.0), (0.6, 150.0))}
    s = demo_summary(metrics)
    assert s["TartanEVO"]["ate_sim3_m"] == pytest.approx(0.2)
    assert s["TartanEVO"]["rpe_rot_deg"] == pytest.approx(1.2)
    assert s["constant_velocity"]["mpe_pct"] == pytest.approx(100.0)
    assert s["ratio"]["ate_sim3_m/zero_motion"] == pytest.approx(0.2 / 0.6)
    assert s["ratio"]["mpe_pct/constant_velocity"] == pytest.approx(0.5)
    assert set(s["ratio"]) == {f"{c}/{b}" for c in ("ate_sim3_m", "mpe_pct")
                               for b in ("zero_motion", "constant_velocity")}
    with pytest.raises(ValueError, match="no sequence"):
        demo_summary({})
    # the stage-1 head on ground-truth flow: its own means, no ratios
    s = demo_summary(metrics, {"a": _row(0.05, 20.0), "b": _row(0.15, 40.0)})
    assert s["gt_flow_stage1"]["ate_sim3_m"] == pytest.approx(0.1)
    assert s["gt_flow_stage1"]["mpe_pct"] == pytest.approx(30.0)
    assert set(s["ratio"]) == {f"{c}/{b}" for c in ("ate_sim3_m", "mpe_pct")
                               for b in ("zero_motion", "constant_velocity")}
    with pytest.raises(ValueError, match="gt_flow_metrics"):
        demo_summary(metrics, {"a": _row(0.05, 20.0)})
    # other methods: their own means; TartanEVO variants get their own ratios
    learned = {"a": _row(0.2, 80.0), "b": _row(0.4, 100.0)}
    s = demo_summary(metrics, others={"TartanEVO_learned": learned, "gt_flow_geometric": learned})
    assert s["TartanEVO_learned"]["ate_sim3_m"] == pytest.approx(0.3)
    assert s["ratio_TartanEVO_learned"]["mpe_pct/zero_motion"] == pytest.approx(0.9)
    assert s["ratio"]["mpe_pct/zero_motion"] == pytest.approx(0.5)
    assert "ratio_gt_flow_geometric" not in s
    with pytest.raises(ValueError, match="TartanEVO_learned"):
        demo_summary(metrics, others={"TartanEVO_learned": {"a": _row(0.2, 80.0)}})


def test_demo_end_to_end_on_two_held_out_sequences(tmp_path):
    """``evo-toolkit demo`` (tiny size): one sequence per speed, stats, previews, odometry, summary."""
    out_dir = tmp_path / "demo"
    args = ["demo", "--output", str(out_dir), "--height", "128", "--width", "128", "--duration-s", "0.4",
            "--speed", "slow", "fast"]
    out = _ok(run_cli(args))
    seqs = ["demo_room_slow_bright", "demo_room_fast_bright"]
    summary = json.loads((out_dir / "summary.json").read_text())
    assert sorted(summary["sequences"]) == sorted(seqs)
    for name in ("TartanEVO", "zero_motion", "constant_velocity"):
        rows = [m if name == "TartanEVO" else m["baselines"][name] for m in summary["sequences"].values()]
        for c in METRIC_COLUMNS:
            assert summary["summary"][name][c] == pytest.approx(sum(r[c] for r in rows) / 2)
    assert "mean over 2 held-out sequences" in out
    assert "TartanEVO (geometric head, the default) / baseline" in out
    assert "TartanEVO (learned head, the thesis') / baseline" in out
    assert summary["pose_head"] == {"TartanEVO": "geometric"}
    assert set(summary["summary"]["ratio"]) == {f"{m}/{b}" for m in ("ate_sim3_m", "mpe_pct")
                                                 for b in ("zero_motion", "constant_velocity")}
    assert set(summary["summary"]["ratio_TartanEVO_learned"]) == set(summary["summary"]["ratio"])
    for method in ("TartanEVO_learned", "gt_flow_geometric"):
        assert sorted(summary[f"sequences_{method}"]) == sorted(seqs)
    geo = json.loads((out_dir / "odometry" / "metrics.json").read_text())
    assert geo["pose_head"] == "geometric" and geo["flow_source"] == "network"
    learned = json.loads((out_dir / "odometry_learned" / "metrics.json").read_text())
    assert learned["pose_head"] == "stage2"
    # the flow network's held-out error per sequence (pooled over the valid pixels)
    assert sorted(summary["flow_error"]) == sorted(seqs)
    assert all(fe["aee_px"] > 0 and fe["mean_flow_px"] > 0 for fe in summary["flow_error"].values())
    assert "flow network on demo_room_slow_bright: AEE" in out
    # the flow network's held-out error per sequence (pooled over the valid pixels)
    assert sorted(summary["flow_error"]) == sorted(seqs)
    assert all(fe["aee_px"] > 0 and fe["mean_flow_px"] > 0 for fe in summary["flow_error"].values())
    assert "flow network on demo_room_slow_bright: AEE" in out
    # the geometric head on ground-truth flow: the pose step alone is (nearly) exact
    assert summary["summary"]["gt_flow_geometric"]["rpe_rot_deg"] < 0.1
    # the shipped checkpoint carries the stage-1 head: it also runs on the ground-truth flow
    assert sorted(summary["sequences_gt_flow_stage1"]) == sorted(seqs)
    assert summary["summary"]["gt_flow_stage1"]["mpe_pct"] == pytest.approx(
        sum(m["mpe_pct"] for m in summary["sequences_gt_flow_stage1"].values()) / 2)
    gt_flow = json.loads((out_dir / "odometry_gt_flow" / "metrics.json").read_text())
    assert gt_flow["flow_source"] == "ground_truth" and gt_flow["pose_head"] == "stage1"
    for seq in seqs:
        assert (out_dir / "odometry" / f"{seq}_vs_baselines.png").is_file()
        assert (out_dir / "odometry_gt_flow" / f"{seq}_vs_baselines.png").is_file()
        assert list((out_dir / "previews").glob(f"{seq}_*.png"))
    assert (out_dir / "stats" / "stats.json").is_file()
    # a rerun reuses the simulated sequences; sequences of earlier runs stay out of the summary
    slow_only = args[: args.index("--speed")] + ["--speed", "slow"]
    out = _ok(run_cli(slow_only))
    assert "(reused)" in out and "mean over 1 held-out sequences" in out
    assert list(json.loads((out_dir / "summary.json").read_text())["sequences"]) == [seqs[0]]
    # the same sequence name with other settings: a clear error that names the way out
    other = [a if a != "0.4" else "0.6" for a in slow_only]
    _clear_failure(run_cli(other), "demo_room_slow_bright", "--overwrite")


# ============================================================================================= fit
def _trainer_args(root: Path, val_batches: int = 1) -> list[str]:
    """Two optimiser steps and ``val_batches`` validation batches, CSV logs under ``root``.

    The recipes' ModelCheckpoint writes to ``runs/<recipe>/checkpoints`` relative to the working
    directory, so the runs below are made from inside a temporary folder (:func:`_fit`).
    """
    return [
        "--config", CSV_LOGGER,
        "--trainer.logger.init_args.save_dir", str(root),
        "--trainer.default_root_dir", str(root),
        "--trainer.max_epochs", "1",
        "--trainer.limit_train_batches", "2",
        "--trainer.limit_val_batches", str(val_batches),
        "--trainer.num_sanity_val_steps", "0",
        "--trainer.enable_progress_bar", "false",
        "--trainer.enable_model_summary", "false",
        "--trainer.log_every_n_steps", "1",
    ]


def _fit(root: Path, args: list[str]) -> tuple[int, str, str]:
    """``evo-toolkit fit ARGS`` run from inside ``root`` (relative recipe paths land there)."""
    root.mkdir(parents=True, exist_ok=True)
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(root)
        return run_cli(["fit", *args])


def _last_ckpt(root: Path) -> Path:
    found = sorted(root.rglob("last.ckpt"))
    assert len(found) == 1, found
    return found[0]


FLOW_FAST = ["--model.init_args.iters", "2", "--model.init_args.val_iters", "2"]


@pytest.fixture(scope="module")
def flow_run(sim128, tmp_path_factory) -> Path:
    """A real flow pretraining run (2 steps) with the recipe's ModelCheckpoint; returns last.ckpt."""
    root = tmp_path_factory.mktemp("flow_run")
    _ok(_fit(root, ["--config", FLOW_RECIPE, *sim_data_args(sim128), *_trainer_args(root), *FLOW_FAST]))
    return _last_ckpt(root)


class TestFit:
    def test_fast_dev_run(self, sim128, tmp_path):
        # fast_dev_run swaps the recipe's (offline) WandbLogger for a dummy one
        _ok(_fit(tmp_path, ["--config", FLOW_RECIPE, *sim_data_args(sim128), *FLOW_FAST,
                            "--trainer.fast_dev_run", "true", "--trainer.default_root_dir", str(tmp_path),
                            "--trainer.logger.init_args.save_dir", str(tmp_path)]))
        assert not list(tmp_path.rglob("metrics.csv")) and not list(tmp_path.rglob("wandb"))

    def test_debug_preset_smoke_run(self, sim128, tmp_path):
        debug = str(REPO / "recipes" / "base" / "debug.yaml")
        _ok(_fit(tmp_path, ["--config", FLOW_RECIPE, "--config", debug, *sim_data_args(sim128), *FLOW_FAST]))

    def test_checkpoint_and_logs(self, flow_run):
        ckpt = torch.load(flow_run, map_location="cpu", weights_only=False)
        assert ckpt["global_step"] == 2 and ckpt["epoch"] == 0
        assert any(k.startswith("flow_net.") for k in ckpt["state_dict"])
        assert ckpt["hyper_parameters"]["lr"] == 4.0e-4  # the recipe's value
        # the monitored-metric checkpoint of the recipe, named from val/epe
        assert flow_run.parent.parts[-3:] == ("runs", "pretrain_eraft_small", "checkpoints")
        others = [p.name for p in flow_run.parent.glob("*.ckpt") if p.name != "last.ckpt"]
        assert others == ["best.ckpt"]  # the best val/epe epoch (the recipe's monitor)
        root = flow_run.parents[3]
        (metrics_csv,) = root.rglob("metrics.csv")
        metrics = metrics_csv.read_text().splitlines()[0].split(",")
        assert {"train/loss_step", "val/epe", "val/acc_1px"} <= set(metrics)
        (config_yaml,) = root.rglob("config.yaml")
        config = yaml.safe_load(config_yaml.read_text())  # the resolved config, saved beside the logs
        assert config["model"]["class_path"] == "evo_toolkit.lit.FlowModule"
        assert config["data"]["init_args"]["height"] == 128

    def test_load_from_checkpoint_outside_cli(self, flow_run):
        # py4cast #163: a checkpoint must rebuild outside the CLI from hparams + the injected flow network
        module = FlowModule.load_from_checkpoint(flow_run, flow_net=ERAFT(preset="small"), map_location="cpu")
        sd = torch.load(flow_run, map_location="cpu", weights_only=False)["state_dict"]
        own = module.state_dict()
        assert set(own) == set(sd)
        for k, v in sd.items():
            assert torch.equal(own[k], v), k
        assert module.iters == 2 and module.val_iters == 2 and module.hparams.scheduler == "onecycle"
        x = torch.randn(1, 15, 128, 128)
        preds = module.eval()({"voxel_t0": x, "voxel_t1": x})
        assert preds[-1].shape == (1, 2, 128, 128) and torch.isfinite(preds[-1]).all()
        # the flow network is not in hparams (an injected module): leaving it out fails loudly
        with pytest.raises((ValueError, argparse.ArgumentError), match="flow_net"):
            FlowModule.load_from_checkpoint(flow_run, map_location="cpu")

    def test_resume_with_ckpt_path(self, flow_run, sim128, tmp_path):
        _ok(_fit(tmp_path, ["--config", FLOW_RECIPE, *sim_data_args(sim128), *_trainer_args(tmp_path),
                            *FLOW_FAST, "--trainer.max_epochs", "2", "--ckpt_path", str(flow_run)]))
        resumed = torch.load(_last_ckpt(tmp_path), map_location="cpu", weights_only=False)
        assert resumed["epoch"] == 1 and resumed["global_step"] == 4  # continued, not restarted
        first = torch.load(flow_run, map_location="cpu", weights_only=False)
        sched0, sched1 = first["lr_schedulers"][0], resumed["lr_schedulers"][0]
        assert sched1["last_epoch"] == sched0["last_epoch"] + 2  # one-cycle schedule carried on
        assert sched1["total_steps"] == sched0["total_steps"]


# ============================================================================= stage 1 -> stage 2
@pytest.fixture(scope="module")
def stage1_run(sim128, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("stage1")
    _ok(_fit(root, ["--config", STAGE1_RECIPE, *sim_data_args(sim128), *_trainer_args(root, val_batches=3)]))
    return _last_ckpt(root)


class TestTwoStage:
    def test_stage1_checkpoint(self, stage1_run):
        sd = torch.load(stage1_run, map_location="cpu", weights_only=False)["state_dict"]
        assert any(k.startswith("pose_head.") for k in sd)
        assert not any(k.startswith("flow_net.") for k in sd)  # stage 1 has no flow network

    def test_stage2_frozen_flow(self, flow_run, stage1_run, sim128, tmp_path):
        FlowFrozenProbe.records.clear()
        _ok(_fit(tmp_path, ["--config", STAGE2_RECIPE, *sim_data_args(sim128),
                            *_trainer_args(tmp_path, val_batches=3),
                     "--model.init_args.flow_checkpoint", str(flow_run),
                     "--model.init_args.pose_checkpoint", str(stage1_run),
                     "--model.init_args.flow_iters", "2",
                     "--trainer.callbacks+=helpers_cli.FlowFrozenProbe"]))
        records = FlowFrozenProbe.records
        assert len(records) == 2  # two training batches
        for r in records:
            assert r == {"flow_training": False, "bn_training": False, "flow_requires_grad": False,
                         "pose_requires_grad": True, "optimizer_has_flow": False}
        stage2 = torch.load(_last_ckpt(tmp_path), map_location="cpu", weights_only=False)["state_dict"]
        flow = torch.load(flow_run, map_location="cpu", weights_only=False)["state_dict"]
        flow_sd = {k.removeprefix("flow_net."): v for k, v in flow.items() if k.startswith("flow_net.")}
        got = {k.removeprefix("flow_net."): v for k, v in stage2.items() if k.startswith("flow_net.")}
        assert set(got) == set(flow_sd)
        for k, v in flow_sd.items():  # weights *and* BatchNorm statistics untouched by training
            assert torch.equal(got[k], v), k
        assert any(k.endswith("running_mean") for k in flow_sd)
        # the pose head started from stage 1 and was trained on
        pose1 = torch.load(stage1_run, map_location="cpu", weights_only=False)["state_dict"]
        keys = [k for k in pose1 if k.startswith("pose_head.") and pose1[k].is_floating_point()]
        assert set(keys) <= set(stage2)
        assert any(not torch.equal(stage2[k], pose1[k]) for k in keys)
        assert max(float((stage2[k] - pose1[k]).abs().max()) for k in keys) < 1e-2  # 2 small steps
        # the stage-2 checkpoint is a TartanEVO checkpoint the odometry tool takes
        model, meta = load_tartanevo(_last_ckpt(tmp_path))
        assert meta["global_step"] == 2 and model.flow_iters == 2
        out_dir = tmp_path / "odo"
        _ok(run_cli(["odometry", "--data", str(sim128 / "val"), "--checkpoint", str(_last_ckpt(tmp_path)),
                     "--output", str(out_dir)]))
        (seq,) = [p.name for p in (sim128 / "val").iterdir() if p.is_dir()]
        _check_odometry_outputs(out_dir, seq)

    def test_stage2_initial_weights_are_the_checkpoints(self, flow_run, stage1_run):
        # strict loading at construction (what the CLI does before training)
        m = PoseModule(
            pose_head=_small_pose_head(), flow_net=ERAFT(preset="small"), flow_source="network",
            flow_checkpoint=str(flow_run), pose_checkpoint=str(stage1_run), flow_iters=2,
        )
        pose1 = torch.load(stage1_run, map_location="cpu", weights_only=False)["state_dict"]
        for k, v in m.pose_head.state_dict().items():
            assert torch.equal(v, pose1[f"pose_head.{k}"]), k
        assert not m.flow_net.training and not any(p.requires_grad for p in m.flow_net.parameters())
        m.train()  # a notebook's model.train() must not unfreeze BatchNorm of the flow network
        m.on_train_epoch_start()
        assert not any(x.training for x in m.flow_net.modules() if isinstance(x, torch.nn.BatchNorm2d))

    def test_stage2_rejects_mismatched_checkpoints(self, flow_run, stage1_run, sim128, tmp_path):
        # the stage-1 checkpoint is not a flow checkpoint: strict loading names the problem
        err = _clear_failure(_fit(tmp_path,
            ["--config", STAGE2_RECIPE, *sim_data_args(sim128), *_trainer_args(tmp_path),
             "--model.init_args.flow_checkpoint", str(stage1_run)]), "last.ckpt")
        assert "flow_net" in err or "backbone" in err
        _clear_failure(_fit(tmp_path,
            ["--config", STAGE2_RECIPE, *sim_data_args(sim128), *_trainer_args(tmp_path),
             "--model.init_args.flow_checkpoint", str(tmp_path / "missing.ckpt")]), "missing.ckpt")


def _small_pose_head():
    from evo_toolkit.pose import FlowPoseHead, TartanVOPoseNet

    return FlowPoseHead(TartanVOPoseNet("small"))


def test_simulate_folder_writes_events(tmp_path):
    import numpy as np

    from evo_toolkit.events.h5 import read_events
    from evo_toolkit.formats import tartanair as ta

    folder = tmp_path / "P000"
    for i, v in enumerate([60, 120, 200]):
        ta.write_image(folder / ta.image_dir() / ta.image_name(i), np.full((8, 12), v, np.uint8))
    code, out, err = run_cli(["simulate-folder", str(folder), "--refractory-us", "0", "--seed", "3"])
    assert code == 0, err
    ev = read_events(folder / "events_lcam_front" / "events.h5")
    assert (ev.height, ev.width) == (8, 12) and len(ev) > 0 and bool((ev.p == 1).all())  # brightening only
    settings = json.loads((folder / "events_lcam_front" / "simulator.json").read_text())
    assert settings["num_events"] == len(ev) and 0.15 <= settings["cp"] <= 1.0
    code, _, err = run_cli(["simulate-folder", str(tmp_path / "missing")])
    assert code == 2 and "not found" in err
