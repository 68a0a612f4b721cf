"""Evaluation recipes end to end: ``evo-toolkit evaluate recipes/eval/<r>.yaml --set ...`` on format-exact
fixtures (``tests/data/fixtures.py``), with the numbers in the written tables recomputed here.

Each test runs the committed recipe through the real command line, pointed at a fixture and a
checkpoint made in the test, then predicts again outside the evaluation code (same network, same
samples) and recomputes the metrics with :mod:`evo_toolkit.metrics.functional` (and, for the EPE, a
plain NumPy formula), so a table that is well-formed but wrong fails.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml

from data.fixtures import write_dsec_sequence, write_mvsec_sequence, write_vector_sequence
from evo_toolkit.data.collate import collate_samples
from evo_toolkit.data.datasets.dsec import DSECFlow
from evo_toolkit.data.datasets.mvsec import MVSECFlow
from evo_toolkit.data.datasets.vector import VECtorOdometry
from evo_toolkit.evaluation import apply_overrides, load_recipe
from evo_toolkit.flow import ERAFT
from evo_toolkit.flow.predict import predict_flow
from evo_toolkit.metrics.functional import (
    absolute_trajectory_error,
    angular_error,
    end_point_error,
    mean_position_error,
    mvsec_outlier_percentage,
    mvsec_valid_mask,
    n_pixel_accuracy,
    normalized_ape,
    outlier_percentage,
    relative_pose_error,
)
from evo_toolkit.odometry import load_tartanevo, run_odometry
from evo_toolkit.trajectory.io import read_tum
from helpers_cli import make_tartanevo_checkpoint, run_cli

REPO = Path(__file__).resolve().parents[1]
EVAL = REPO / "recipes" / "eval"
ITERS = 2


def _ok(result: tuple[int, str, str]) -> str:
    code, out, err = result
    assert code == 0, f"exit {code}\nstdout:\n{out}\nstderr:\n{err}"
    return out


def _eraft_file(path: Path, seed: int = 0) -> tuple[Path, ERAFT]:
    """An official-format E-RAFT file (``{"model": state_dict}``) with random small weights."""
    torch.manual_seed(seed)
    net = ERAFT(preset="small")
    torch.save({"model": net.state_dict()}, path)
    return path, net.eval()


@torch.no_grad()
def _predict(net: ERAFT, sample: dict) -> dict[str, torch.Tensor]:
    batch = collate_samples([sample])
    return {"pred": predict_flow(net, batch, iters=ITERS)[0][-1].float(), **batch}


def _read_tables(out_dir: Path, method: str) -> tuple[dict, dict[tuple[str, str], float], str]:
    doc = json.loads((out_dir / "results.json").read_text())
    with open(out_dir / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["method"] for r in rows} == {method}
    flat = {(r["sequence"], r["metric"]): float(r["value"]) for r in rows}
    return doc, flat, (out_dir / "results.md").read_text()


def _check_table_files(out_dir: Path, method: str, table: dict[str, dict[str, float]]) -> None:
    """results.csv and results.md say the same as results.json, and recipe.yaml is the resolved recipe."""
    _, flat, md = _read_tables(out_dir, method)
    for seq, row in table.items():
        for metric, value in row.items():
            assert flat[(seq, metric)] == pytest.approx(value, rel=1e-12, abs=1e-12)
    assert f"## {method}" in md
    cols = list(next(iter(table.values())))
    for seq, row in table.items():
        label = f"**{seq}**" if seq == "mean" else seq
        (line,) = [ln for ln in md.splitlines() if ln.startswith(f"| {label} |")]
        cells = [c.strip() for c in line.strip().strip("|").split("|")][1:]
        assert cells == [f"{row[c]:.4f}" if c in row else "" for c in cols]


# ============================================================================================ DSEC
DSEC_SEQS = ("zurich_city_01_a", "thun_00_a")


@pytest.fixture(scope="module")
def dsec_train(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("dsec")
    for k, name in enumerate(DSEC_SEQS):  # 128x128: the smallest size E-RAFT takes (4 corr levels)
        write_dsec_sequence(root, name=name, split="train", height=128, width=128, num_flows=1, seed=k)
    return root


def test_flow_dsec_train_split(dsec_train, tmp_path):
    ckpt, net = _eraft_file(tmp_path / "dsec_official.tar")
    out_dir = tmp_path / "eval"
    method = "E-RAFT (official DSEC checkpoint)"
    out = _ok(run_cli(["evaluate", str(EVAL / "flow_dsec.yaml"),
                       "--set", f"dataset.init_args.root={dsec_train}",
                       "--set", f"methods.0.checkpoint={ckpt}", "--set", f"methods.0.iters={ITERS}",
                       "--output-dir", str(out_dir)]))
    assert method in out
    doc, _, md = _read_tables(out_dir, method)
    assert doc["protocol"]["name"] == "dsec_flow" and "dsec_flow" in md
    table = doc["results"][method]
    assert sorted(table) == sorted([*DSEC_SEQS, "mean"])
    _check_table_files(out_dir, method, table)
    recipe = yaml.safe_load((out_dir / "recipe.yaml").read_text())
    assert recipe["dataset"]["init_args"]["root"] == str(dsec_train)
    assert recipe["methods"][0]["checkpoint"] == str(ckpt) and recipe["output_dir"] == str(out_dir)

    # the same predictions, scored here: DSEC pools all valid GT pixels of a sequence
    ds = DSECFlow(dsec_train, split="train", num_bins=15, window_us=100_000)
    per_seq: dict[str, list[dict]] = {}
    for i in range(len(ds)):
        r = _predict(net, ds[i])
        per_seq.setdefault(r["sequence"][0], []).append(r)
    assert sorted(per_seq) == sorted(DSEC_SEQS)
    for seq, rs in per_seq.items():
        p = torch.cat([r["pred"] for r in rs])
        g = torch.cat([r["flow"] for r in rs])
        v = torch.cat([r["flow_valid"] for r in rs])
        row = table[seq]
        assert row["num_samples"] == len(rs)
        epe_np = np.linalg.norm((p - g).numpy(), axis=1)[v.numpy()].mean()
        assert row["epe"] == pytest.approx(float(epe_np), rel=1e-5)
        assert row["epe"] == pytest.approx(float(end_point_error(p, g, v)), rel=1e-6)
        assert row["ae_deg"] == pytest.approx(float(angular_error(p, g, v)), rel=1e-5)
        for t in (1, 2, 3):
            assert row[f"npe{t}"] == pytest.approx(float(outlier_percentage(p, g, v, t)), rel=1e-6)
        for t in (1, 3, 5):
            assert row[f"acc_{t}px"] == pytest.approx(float(n_pixel_accuracy(p, g, v, t)), rel=1e-6)
        assert row["epe"] > 0  # a random network is not accidentally exact
    mean = table["mean"]
    for k in ("epe", "npe3", "ae_deg"):  # mean over sequences, not over pixels of all sequences
        assert mean[k] == pytest.approx(sum(table[s][k] for s in DSEC_SEQS) / len(DSEC_SEQS), rel=1e-12)
    assert mean["num_samples"] == len(ds)


@pytest.fixture(scope="module")
def dsec_test(tmp_path_factory) -> Path:
    # the benchmark size (480x640): submission files of any other size are refused
    root = tmp_path_factory.mktemp("dsec_test")
    write_dsec_sequence(root, name="thun_01_a", split="test", height=480, width=640, num_flows=1)
    return root


@pytest.mark.slow  # E-RAFT at the full 480x640 benchmark size (~5 s on one core)
def test_flow_dsec_submission(dsec_test, tmp_path):
    ckpt, net = _eraft_file(tmp_path / "dsec_official.tar", seed=1)
    out_dir = tmp_path / "eval"
    method = "E-RAFT (official DSEC checkpoint)"
    out = _ok(run_cli(["evaluate", str(EVAL / "flow_dsec.yaml"),
                       "--set", f"dataset.init_args.root={dsec_test}",
                       "--set", "dataset.init_args.split=test",
                       "--set", "submission=true",
                       "--set", f"methods.0.checkpoint={ckpt}", "--set", f"methods.0.iters={ITERS}",
                       "--output-dir", str(out_dir)]))
    assert "1 submission files" in out
    sub = out_dir / "submission" / method.replace(" ", "_").replace("/", "_")
    files = sorted(p.relative_to(sub).as_posix() for p in sub.rglob("*.png"))
    assert files == ["thun_01_a/000002.png"]  # <sequence>/<file_index:06d>.png, as the server wants
    assert (out_dir / "recipe.yaml").is_file()
    assert not (out_dir / "results.json").exists()  # test GT is withheld: no table to write
    # decoded by hand (the benchmark's rule: (v - 2^15) / 128, RGB order; channel 3 is 0 here, so a GT
    # reader would mask every pixel)
    raw = cv2.imread(str(sub / files[0]), cv2.IMREAD_UNCHANGED)[..., ::-1]
    assert raw.dtype == np.uint16 and raw.shape == (480, 640, 3)
    flow = (raw[..., :2].astype(np.float64) - 2**15).transpose(2, 0, 1) / 128.0
    ds = DSECFlow(dsec_test, split="test", num_bins=15, window_us=100_000)
    (sample,) = [ds[i] for i in range(len(ds))]
    assert int(sample["file_index"]) == 2
    pred = _predict(net, sample)["pred"][0].numpy()
    assert flow.shape == (2, 480, 640)
    np.testing.assert_allclose(flow, pred, atol=0.5 / 128 + 1e-6)  # the PNG's 1/128 px grid


# ============================================================================================ MVSEC
@pytest.fixture(scope="module")
def mvsec_root(tmp_path_factory) -> Path:
    # 256x256 is the protocol's centre crop, so the fixture is at least that large
    root = tmp_path_factory.mktemp("mvsec")
    write_mvsec_sequence(root, name="indoor_flying1", num_images=4, height=256, width=256, events_per_ms=40)
    return root


def _mvsec_protocol(num_images: int) -> str:
    """mvsec_dt1 over the frames a few-frame test recording has (registered under a new name).

    The registered protocol restricts the sequences to the Valid_Time_Index frames (314-2199), which
    a test recording does not have; a recipe cannot override the protocol's frame range, so the test
    names a protocol whose range is the recording's.
    """
    import dataclasses

    from evo_toolkit.data.protocols import get_protocol, register_protocol

    name = f"mvsec_dt1_frames{num_images}"
    ranges = (("indoor_flying1", 0, num_images - 1),)
    register_protocol(dataclasses.replace(get_protocol("mvsec_dt1"), name=name, frame_ranges=ranges), True)
    return name


def test_flow_mvsec_dt1(mvsec_root, tmp_path):
    ckpt, net = _eraft_file(tmp_path / "mvsec_20.tar", seed=2)
    out_dir = tmp_path / "eval"
    method = "E-RAFT (official MVSEC checkpoint)"
    _ok(run_cli(["evaluate", str(EVAL / "flow_mvsec.yaml"),
                 "--set", f"dataset.init_args.root={mvsec_root}", "--set", "sequences=[indoor_flying1]",
                 "--set", f"protocol={_mvsec_protocol(4)}",
                 "--set", f"methods.0.checkpoint={ckpt}", "--set", f"methods.0.iters={ITERS}",
                 "--output-dir", str(out_dir)]))
    doc, _, _ = _read_tables(out_dir, method)
    assert doc["protocol"]["name"] == "mvsec_dt1_frames4" and doc["protocol"]["crop"] == [256, 256]
    table = doc["results"][method]
    _check_table_files(out_dir, method, table)
    ds = MVSECFlow(mvsec_root, "indoor_flying1", dt_frames=1, num_bins=15, frame_range="all",
                   voxel_mode="mvsec")
    assert len(ds) >= 2
    # EV-FlowNet's rule: pixels with GT (non-zero) and an event; AEE per sample, then the mean
    epes, outs = [], []
    for i in range(len(ds)):
        r = _predict(net, ds[i])
        events = r["event_mask"].bool()
        mask = mvsec_valid_mask(r["flow"], r["flow_valid"] & events, events)
        if not mask.any():
            continue
        p, g = r["pred"], r["flow"]
        epe_np = np.linalg.norm((p - g).numpy(), axis=1)[mask.numpy()].mean()
        assert float(end_point_error(p, g, mask)) == pytest.approx(float(epe_np), rel=1e-5)
        epes.append(float(epe_np))
        outs.append(float(mvsec_outlier_percentage(p, g, mask)))
    assert len(epes) >= 2
    row = table["indoor_flying1"]
    assert row["num_samples"] == len(epes)
    assert row["epe"] == pytest.approx(sum(epes) / len(epes), rel=1e-5)
    assert row["outlier_pct"] == pytest.approx(sum(outs) / len(outs), rel=1e-5, abs=1e-9)
    assert table["mean"]["epe"] == pytest.approx(row["epe"], rel=1e-12)


def test_flow_recipe_crop_larger_than_data(tmp_path_factory, tmp_path):
    root = tmp_path_factory.mktemp("mvsec_small")
    write_mvsec_sequence(root, name="indoor_flying1", num_images=3, height=128, width=128)
    ckpt, _ = _eraft_file(tmp_path / "m.tar")
    code, _, err = run_cli(["evaluate", str(EVAL / "flow_mvsec.yaml"),
                            "--set", f"dataset.init_args.root={root}", "--set", "sequences=[indoor_flying1]",
                            "--set", f"protocol={_mvsec_protocol(3)}",
                            "--set", f"methods.0.checkpoint={ckpt}", "--set", f"methods.0.iters={ITERS}",
                            "--output-dir", str(tmp_path / "eval")])
    assert code == 2 and "crop" in err and "Traceback" not in err


# ========================================================================================== VECtor
@pytest.fixture(scope="module")
def vector_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("vector")
    write_vector_sequence(root, name="corner_slow", num_frames=8, height=128, width=128, events_per_ms=20)
    return root


def test_odometry_vector(vector_root, tmp_path):
    ckpt = make_tartanevo_checkpoint(tmp_path / "tartanevo.pt", seed=3)
    out_dir = tmp_path / "eval"
    method = "TartanEVO (shipped eraft-small, learned TartanVO head)"
    _ok(run_cli(["evaluate", str(EVAL / "vo_vector.yaml"),
                 "--set", f"dataset.init_args.root={vector_root}", "--set", "sequences=[corner_slow]",
                 "--set",
                 f"methods=[{{name: '{method}', kind: odometry, checkpoint: '{ckpt}', pose_head: stage2}}]",
                 "--output-dir", str(out_dir)]))
    doc, _, _ = _read_tables(out_dir, method)
    assert doc["protocol"]["name"] == "vector_vo" and doc["protocol"]["alignment"] == "sim3"
    table = doc["results"][method]
    _check_table_files(out_dir, method, table)
    traj_dir = out_dir / method.replace(" ", "_").replace("/", "_")
    est = read_tum(traj_dir / "corner_slow_estimate.tum")
    ref = read_tum(traj_dir / "corner_slow_reference.tum")
    assert (traj_dir / "corner_slow_trajectory.png").is_file()
    assert json.loads((traj_dir / "metrics.json").read_text())["sequences"]["corner_slow"] == pytest.approx(
        table["corner_slow"], rel=1e-12)

    # the same run outside the evaluation code gives the trajectories in the TUM files
    model, _ = load_tartanevo(ckpt)
    ds = VECtorOdometry(vector_root, "corner_slow", dt_frames=2, num_bins=15, undistort=True)
    res = run_odometry(model, [ds[i] for i in range(len(ds))], scale_from_gt=True, progress=False)
    assert len(ds) >= 3
    assert torch.equal(res.estimate.timestamps_us, est.timestamps_us)
    torch.testing.assert_close(res.estimate.poses, est.poses, rtol=0, atol=1e-6)
    torch.testing.assert_close(res.reference.poses, ref.poses, rtol=0, atol=1e-6)
    # and the table's numbers are the metrics of those trajectories
    e, g = res.estimate.poses, res.reference.poses
    row = table["corner_slow"]
    direct = {
        "ate_sim3_m": absolute_trajectory_error(e, g, alignment="sim3"),
        "ate_se3_m": absolute_trajectory_error(e, g, alignment="se3"),
        # scale from GT (vector_vo): the steps are metric, so relative metrics use no alignment
        "mpe_pct": mean_position_error(e, g, delta=1, alignment="none"),
        "normalized_ape_pct": normalized_ape(e, g, alignment="sim3"),
    }
    for k, v in direct.items():
        assert row[k] == pytest.approx(float(v), rel=1e-6), k
    rpe = relative_pose_error(e, g, delta=1, unit="frames", alignment="none")
    assert row["rpe_trans_m"] == pytest.approx(float(rpe["trans"]["rmse"]), rel=1e-6)
    assert row["rpe_rot_deg"] == pytest.approx(float(rpe["rot"]["rmse"]), rel=1e-6)
    assert row["ate_sim3_m"] > 0


def test_odometry_tartanair_with_ground_truth_flow(tmp_path_factory, tmp_path):
    """vo_tartanair: TartanEVO and the stage-1 head on ground-truth flow, side by side."""
    from evo_toolkit.data.datasets.tartanair import TartanAirV2
    from helpers_cli import tiny_sim_root

    root = tiny_sim_root(tmp_path_factory) / "val"
    ckpt = make_tartanevo_checkpoint(tmp_path / "two_heads.pt", seed=4, stage1=True)
    out_dir = tmp_path / "eval"
    _ok(run_cli(["evaluate", str(EVAL / "vo_tartanair.yaml"), "--set", f"dataset.init_args.root={root}",
                 *[a for i in range(4) for a in ("--set", f"methods.{i}.checkpoint={ckpt}")],
                 "--output-dir", str(out_dir)]))
    doc = json.loads((out_dir / "results.json").read_text())
    geo = "TartanEVO (shipped eraft-small, geometric pose head)"
    evo = "TartanEVO (shipped eraft-small, learned TartanVO head)"
    gt_geo, gt = "geometric pose head on GT flow", "stage-1 pose head on GT flow"
    assert set(doc["results"]) == {geo, evo, gt_geo, gt}
    (seq,) = [p.name for p in root.iterdir() if p.is_dir()]
    for method, source, head in ((geo, "network", "geometric"), (evo, "network", "stage2"),
                                 (gt_geo, "ground_truth", "geometric"), (gt, "ground_truth", "stage1")):
        meta = json.loads((out_dir / method.replace(" ", "_") / "metrics.json").read_text())
        assert (meta["flow_source"], meta["pose_head"]) == (source, head)
    # the ground-truth-flow row is the stage-1 head's trajectory on the dataset's flow
    model, _ = load_tartanevo(ckpt, pose_head="stage1")
    ds = TartanAirV2(root, num_bins=15, require_flow=False)
    res = run_odometry(model, [ds[i] for i in range(len(ds))], progress=False, flow_source="ground_truth")
    ate = absolute_trajectory_error(res.estimate.poses, res.reference.poses, alignment="sim3")
    assert doc["results"][gt][seq]["ate_sim3_m"] == pytest.approx(float(ate), rel=1e-6)
    assert doc["results"][gt][seq]["rpe_rot_deg"] != pytest.approx(doc["results"][evo][seq]["rpe_rot_deg"])
    # the geometric head on exact ground-truth flow: (nearly) exact steps
    assert doc["results"][gt_geo][seq]["rpe_rot_deg"] < 0.05


# ========================================================================================= recipes
def test_overrides_index_lists():
    r = load_recipe(EVAL / "flow_dsec.yaml", ["methods.0.checkpoint=/ckpt/a.tar", "methods.0.iters=3"])
    assert r["methods"][0]["checkpoint"] == "/ckpt/a.tar" and r["methods"][0]["iters"] == 3
    assert r["methods"][0]["kind"] == "flow"  # the rest of the entry is kept
    with pytest.raises(ValueError, match="not an index"):
        apply_overrides(r, ["methods.5.checkpoint=x"])
    with pytest.raises(ValueError, match="KEY=VALUE"):
        apply_overrides(r, ["methods"])


def test_flow_source_fields_are_checked():
    with pytest.raises(ValueError, match=r"methods\[1\].flow_source"):
        load_recipe(EVAL / "vo_tartanair.yaml", ["methods.1.flow_source=gt"])
    with pytest.raises(ValueError, match=r"methods\[0\].pose_head"):
        load_recipe(EVAL / "vo_tartanair.yaml", ["methods.0.pose_head=stage3"])
    with pytest.raises(ValueError, match="kind 'odometry' only"):
        load_recipe(EVAL / "flow_dsec.yaml", ["methods.0.flow_source=ground_truth"])


def test_evaluate_errors(tmp_path):
    code, _, err = run_cli(["evaluate", str(tmp_path / "nope.yaml")])
    assert code == 2 and "nope.yaml" in err and "Traceback" not in err
    code, _, err = run_cli(["evaluate", str(EVAL / "flow_dsec.yaml"), "--set", "protocol=mvsec_dt9"])
    assert code == 2 and "mvsec_dt9" in err and "dsec_flow" in err  # lists the registered ones
    code, _, err = run_cli(["evaluate", str(EVAL / "flow_dsec.yaml"),
                            "--set", f"dataset.init_args.root={tmp_path / 'no_dsec'}",
                            "--output-dir", str(tmp_path / "o")])
    assert code == 2 and "no_dsec" in err and "Traceback" not in err


# ====================================================================================== protocols
def test_the_protocol_sets_the_dataset_window():
    from evo_toolkit.evaluation.recipes import protocol_dataset_args

    r = load_recipe(EVAL / "flow_mvsec.yaml", ["protocol=mvsec_dt4"])  # no dt to set beside it
    assert protocol_dataset_args(r, "indoor_flying2") == {"dt_frames": 4, "frame_range": (314, 2199)}
    assert protocol_dataset_args(load_recipe(EVAL / "flow_dsec.yaml"), None) == {"window_us": 100_000}
    assert protocol_dataset_args(load_recipe(EVAL / "vo_vector.yaml"), "corner_slow1") == {"dt_frames": 2}
    assert protocol_dataset_args(load_recipe(EVAL / "vo_tartanair.yaml"), None) == {}  # 1 frame: implied
    # a recipe that disagrees with its protocol, or uses an old name, is refused with the key named
    with pytest.raises(ValueError, match=r"dt_frames=1 disagrees with protocol mvsec_dt4, which sets dt_fr"):
        load_recipe(EVAL / "flow_mvsec.yaml", ["protocol=mvsec_dt4", "dataset.init_args.dt_frames=1"])
    with pytest.raises(ValueError, match=r"dataset.init_args.dt is now 'dt_frames'"):
        load_recipe(EVAL / "flow_mvsec.yaml", ["dataset.init_args.dt=4"])
    with pytest.raises(ValueError, match=r"delta_t_us is now 'window_us'"):
        load_recipe(EVAL / "flow_dsec.yaml", ["dataset.init_args.delta_t_us=50000"])
    with pytest.raises(ValueError, match="frame_range"):
        load_recipe(EVAL / "flow_mvsec.yaml", ["dataset.init_args.frame_range=all"])
    with pytest.raises(ValueError, match=r"backbone is now 'flow_net'"):
        load_recipe(EVAL / "flow_dsec.yaml", ["methods.0.backbone={class_path: x}"])
    # equal values are not a disagreement
    load_recipe(EVAL / "flow_mvsec.yaml", ["dataset.init_args.dt_frames=1"])


def test_num_bins_checked_against_the_flow_network():
    from types import SimpleNamespace

    from evo_toolkit.evaluation import check_num_bins
    from evo_toolkit.flow import EVFlowNet

    net = ERAFT(in_channels=15, preset="small")
    check_num_bins([SimpleNamespace(num_bins=15)], net, "m")
    with pytest.raises(ValueError, match=r"5-bin voxel grids but the flow network takes 15.*num_bins=15"):
        check_num_bins([SimpleNamespace(num_bins=5)], net, "method 'x'")
    check_num_bins([SimpleNamespace(num_bins=5)], EVFlowNet(), "m")  # histograms: not checked


def test_old_dataset_argument_names_still_work(dsec_train, mvsec_root):
    with pytest.warns(DeprecationWarning, match="'delta_t_us' is now 'window_us'"):
        assert DSECFlow(dsec_train, split="train", delta_t_us=50_000).window_us == 50_000
    with pytest.warns(DeprecationWarning, match="'dt' is now 'dt_frames'"):
        MVSECFlow(mvsec_root, "indoor_flying1", dt=1, num_bins=2, frame_range="all")
