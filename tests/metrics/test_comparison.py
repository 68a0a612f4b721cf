"""Trajectory comparisons: the functions and the multi-device OdometrySequenceMetrics."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from evo_toolkit.geometry.se3 import relative_pose
from evo_toolkit.metrics.comparison import (
    TRAJECTORY_METRIC_KEYS,
    OdometrySequenceMetrics,
    baseline_metrics,
    compare_trajectories,
    relative_alignment,
    trajectory_metrics,
)
from evo_toolkit.odometry import OdometryResult
from evo_toolkit.trajectory import Trajectory, integrate
from trajectory.helpers import noisy_copy, random_poses

DT_US = 50_000


def _sequence(seed: int, n: int, name: str) -> list[dict]:
    """``n`` samples of one sequence: GT motions and world poses, and a noisy estimated motion each."""
    rng = np.random.default_rng(seed)
    Q = torch.as_tensor(random_poses(rng, n + 1))
    P = torch.as_tensor(noisy_copy(rng, Q.numpy(), sigma_t=0.01, sigma_r_deg=0.5))
    gt, est = relative_pose(Q[:-1], Q[1:]), relative_pose(P[:-1], P[1:])
    return [
        {
            "sequence": name,
            "index": k,
            "timestamp_us": 1_000_000 + (k + 1) * DT_US,
            "dt_us": DT_US,
            "T_prev_curr": gt[k],
            "T_world_cam": Q[k + 1],
            "est": est[k],
        }
        for k in range(n)
    ]


def _batch(rows: list[dict]) -> tuple[torch.Tensor, dict]:
    est = torch.stack([r["est"] for r in rows])
    batch = {
        "sequence": [r["sequence"] for r in rows],
        "index": torch.tensor([r["index"] for r in rows]),
        "timestamp_us": torch.tensor([r["timestamp_us"] for r in rows]),
        "dt_us": torch.tensor([r["dt_us"] for r in rows]),
        "T_prev_curr": torch.stack([r["T_prev_curr"] for r in rows]),
        "T_world_cam": torch.stack([r["T_world_cam"] for r in rows]),
    }
    return est, batch


def _direct(rows: list[dict]) -> dict[str, float]:
    """The metrics of one sequence computed without the torchmetrics class."""
    T0 = rows[0]["T_world_cam"] @ torch.linalg.inv(rows[0]["T_prev_curr"])
    ts = torch.tensor([rows[0]["timestamp_us"] - DT_US] + [r["timestamp_us"] for r in rows])
    ref = Trajectory(ts, torch.stack([T0] + [r["T_world_cam"] for r in rows]))
    est = integrate(torch.stack([r["est"] for r in rows]), T0, timestamps_us=ts)
    return compare_trajectories(est, ref, mpe_delta=2, alignment="none")


def _same_per_sequence(got: dict[str, dict[str, float]], want: dict[str, dict[str, float]]) -> None:
    assert set(got) == set(want)
    for name in want:
        assert got[name] == pytest.approx(want[name], rel=1e-12), name


@pytest.fixture(scope="module")
def rows():
    return _sequence(0, 30, "seq_a") + _sequence(1, 21, "seq_b")


class TestFunctions:
    def test_keys_and_alignment(self, rows):
        seq = [r for r in rows if r["sequence"] == "seq_a"]
        m = _direct(seq)
        assert tuple(m) == TRAJECTORY_METRIC_KEYS
        assert relative_alignment("ground_truth") == "none" and relative_alignment("network") == "sim3"
        base = baseline_metrics(
            Trajectory(
                torch.arange(31) * DT_US,
                torch.stack([seq[0]["T_world_cam"]] + [r["T_world_cam"] for r in seq]),
            )
        )
        assert set(base) == {"zero_motion", "constant_velocity"}
        # the zero-motion baseline: closed-form ATE = RMS distance from the centroid
        assert base["zero_motion"]["ate_sim3_m"] == base["zero_motion"]["ate_se3_m"] > 0

    def test_trajectory_metrics_of_a_result(self, rows):
        seq = [r for r in rows if r["sequence"] == "seq_a"]
        T0 = seq[0]["T_world_cam"] @ torch.linalg.inv(seq[0]["T_prev_curr"])
        ts = torch.tensor([seq[0]["timestamp_us"] - DT_US] + [r["timestamp_us"] for r in seq])
        ref = Trajectory(ts, torch.stack([T0] + [r["T_world_cam"] for r in seq]))
        est = integrate(torch.stack([r["est"] for r in seq]), T0, timestamps_us=ts)
        res = OdometryResult(est, ref, torch.stack([r["est"] for r in seq]), "network", "seq_a")
        assert trajectory_metrics(res) == compare_trajectories(est, ref, alignment="sim3")
        with pytest.raises(ValueError, match="no ground truth"):
            trajectory_metrics(OdometryResult(est, None, res.T_prev_curr, "network", "seq_a"))


class TestOdometrySequenceMetrics:
    def test_shuffled_batches_and_padding_give_the_direct_values(self, rows):
        m = OdometrySequenceMetrics(mpe_delta=2)
        order = np.random.default_rng(3).permutation(len(rows)).tolist()
        shuffled = [rows[i] for i in order] + rows[:3]  # + repeated samples (sampler padding)
        for k in range(0, len(shuffled), 4):
            m.update(*_batch(shuffled[k : k + 4]))
        per = m.compute_per_sequence()
        for name in ("seq_a", "seq_b"):
            want = _direct([r for r in rows if r["sequence"] == name])
            assert per[name] == pytest.approx(want, rel=1e-9)
        mean = m.compute()
        assert set(mean) == set(TRAJECTORY_METRIC_KEYS) - {"path_length_m"}
        assert float(mean["ate_sim3_m"]) == pytest.approx(
            (per["seq_a"]["ate_sim3_m"] + per["seq_b"]["ate_sim3_m"]) / 2, rel=1e-12
        )
        results = m.results()
        assert [r.sequence for r in results] == ["seq_a", "seq_b"]
        assert len(results[0].estimate) == 31 and results[0].scale_source == "ground_truth"

    def test_two_processes_merged_equal_one(self, rows):
        # what the DDP sync does, in one process: rank r gets rows r::2 (the distributed sampler's
        # interleaving, last row repeated as padding); rank 1 alone sees some sequence names
        one, r0, r1 = (OdometrySequenceMetrics(mpe_delta=2) for _ in range(3))
        one.update(*_batch(rows))
        padded = rows + rows[-1:]
        r0.update(*_batch(padded[0::2]))
        r1.update(*_batch(padded[1::2]))
        r0.merge_state(r1)
        _same_per_sequence(r0.compute_per_sequence(), one.compute_per_sequence())

    def test_without_ground_truth_and_errors(self, rows):
        m = OdometrySequenceMetrics()
        est, batch = _batch(rows[:5])
        m.update(est, {k: v for k, v in batch.items() if k not in ("T_prev_curr", "T_world_cam")})
        assert m.compute() == {} and m.results()[0].reference is None
        with pytest.raises(KeyError, match="index"):
            m.update(est, {"sequence": batch["sequence"], "timestamp_us": batch["timestamp_us"], "dt_us": 1})
        with pytest.raises(ValueError, match="mpe_delta"):
            OdometrySequenceMetrics(mpe_delta=0)
        short = OdometrySequenceMetrics(skip_failed=True)
        short.update(*_batch(rows[:1]))  # two poses: no unique alignment
        with pytest.warns(UserWarning, match="skipped for 'seq_a'"):
            assert short.compute() == {}


def _ddp_worker(rank: int, world: int, port: int, path: str) -> None:
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    rows = _sequence(0, 30, "seq_a") + _sequence(1, 21, "seq_b") + _sequence(2, 9, "only_rank1")
    mine = [r for r in rows if r["sequence"] != "only_rank1"]
    padded = mine + mine[-1:]
    m = OdometrySequenceMetrics(mpe_delta=2)
    m.update(*_batch(padded[rank::world]))
    if rank == 1:
        m.update(*_batch([r for r in rows if r["sequence"] == "only_rank1"]))
    mean = {k: float(v) for k, v in m.compute().items()}
    per = m.compute_per_sequence()
    if rank == 0:
        one = OdometrySequenceMetrics(mpe_delta=2, sync_on_compute=False)  # rank 0 alone
        one.update(*_batch(rows))
        torch.save(
            {
                "ddp": mean,
                "ddp_per": per,
                "one": {k: float(v) for k, v in one.compute().items()},
                "one_per": one.compute_per_sequence(),
            },
            path,
        )
    dist.destroy_process_group()


@pytest.mark.slow
def test_ddp_gloo_two_processes(tmp_path):
    import socket

    import torch.multiprocessing as mp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = tmp_path / "out.pt"
    mp.spawn(_ddp_worker, args=(2, port, str(path)), nprocs=2, join=True)
    out = torch.load(path, map_location="cpu", weights_only=False)
    assert set(out["ddp_per"]) == {"seq_a", "seq_b", "only_rank1"}  # names gathered from both ranks
    _same_per_sequence(out["ddp_per"], out["one_per"])
    assert out["ddp"] == pytest.approx(out["one"], rel=1e-12)
