from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from evo.core import metrics as evo_metrics
from evo.core.trajectory import PoseTrajectory3D

from evo_toolkit.metrics.functional.trajectory import (
    absolute_trajectory_error,
    error_statistics,
    mean_position_error,
    normalized_ape,
    relative_pose_error,
    relative_pose_errors,
    rpe_pairs,
)
from evo_toolkit.trajectory import AlignmentError, Trajectory
from evo_toolkit.utils.errors import ShapeError
from trajectory.helpers import make_traj, noisy_copy, random_poses, sim3_copy

STAT_KEYS = ("rmse", "mean", "median", "std", "min", "max")
EVO_STATS = {
    "rmse": evo_metrics.StatisticsType.rmse,
    "mean": evo_metrics.StatisticsType.mean,
    "median": evo_metrics.StatisticsType.median,
    "std": evo_metrics.StatisticsType.std,
    "min": evo_metrics.StatisticsType.min,
    "max": evo_metrics.StatisticsType.max,
}


def _evo_traj(poses: np.ndarray, ts_s: np.ndarray | None = None) -> PoseTrajectory3D:
    ts = np.arange(len(poses), dtype=float) if ts_s is None else ts_s
    return PoseTrajectory3D(poses_se3=list(poses), timestamps=ts)


def _evo_align(est: PoseTrajectory3D, ref: PoseTrajectory3D, alignment: str, n: int = -1) -> PoseTrajectory3D:
    est = copy.deepcopy(est)
    if alignment == "se3":
        est.align(ref, correct_scale=False, n=n)
    elif alignment == "sim3":
        est.align(ref, correct_scale=True, n=n)
    elif alignment == "scale":
        est.align(ref, correct_only_scale=True, n=n)
    elif alignment == "origin":
        est.align_origin(ref)
    return est


@pytest.fixture
def pair():
    rng = np.random.default_rng(7)
    Q = random_poses(rng, 120)
    P, _ = sim3_copy(rng, noisy_copy(rng, Q), scale=0.7)
    return P, Q


class TestATE:
    @pytest.mark.parametrize("alignment", ["none", "se3", "sim3", "scale", "origin"])
    def test_evo_agreement(self, pair, alignment):
        P, Q = pair
        ref, est = _evo_traj(Q), _evo_traj(P)
        est_al = _evo_align(est, ref, alignment)
        ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        ape.process_data((ref, est_al))
        expected = ape.get_statistic(evo_metrics.StatisticsType.rmse)
        ours = absolute_trajectory_error(P, Q, alignment=alignment)
        assert ours == pytest.approx(expected, abs=1e-9, rel=1e-9)

    def test_align_first_n(self, pair):
        P, Q = pair
        ref, est = _evo_traj(Q), _evo_traj(P)
        est_al = _evo_align(est, ref, "sim3", n=30)
        ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        ape.process_data((ref, est_al))
        ours = absolute_trajectory_error(P, Q, alignment="sim3", align_first_n=30)
        assert ours == pytest.approx(ape.get_statistic(evo_metrics.StatisticsType.rmse), abs=1e-9)

    def test_feature_exact_sim3_copy(self):
        rng = np.random.default_rng(3)
        Q = random_poses(rng, 80)
        P, _ = sim3_copy(rng, Q, scale=2.5)
        assert absolute_trajectory_error(P, Q, alignment="sim3") < 1e-9
        assert absolute_trajectory_error(P, Q, alignment="se3") > 1e-2
        rigid, _ = sim3_copy(rng, Q, scale=1.0)
        assert absolute_trajectory_error(rigid, Q, alignment="se3") < 1e-9

    def test_torch_numpy_trajectory_inputs_agree(self, pair):
        P, Q = pair
        a = absolute_trajectory_error(P, Q)
        b = absolute_trajectory_error(torch.from_numpy(P), torch.from_numpy(Q))
        c = absolute_trajectory_error(make_traj(P), make_traj(Q))
        assert a == b == c

    def test_exception(self, pair):
        P, Q = pair
        with pytest.raises(ShapeError, match="associate"):
            absolute_trajectory_error(P[:-1], Q)
        with pytest.raises(ValueError, match="alignment mode"):
            absolute_trajectory_error(P, Q, alignment="bogus")
        line = np.tile(np.eye(4), (5, 1, 1))
        line[:, 0, 3] = np.arange(5.0)
        with pytest.raises(AlignmentError, match="degenerate"):
            absolute_trajectory_error(line, line, alignment="se3")
        bad = P.copy()
        bad[3, :3, :3] *= 2
        with pytest.raises(ValueError, match=r"estimate\[3\]"):
            absolute_trajectory_error(bad, Q)


class TestRPE:
    @pytest.mark.parametrize(
        ("delta", "unit", "all_pairs", "alignment"),
        [
            (1, "frames", False, "none"),
            (10, "frames", False, "none"),
            (7, "frames", True, "none"),
            (10, "frames", False, "sim3"),
            (1.0, "meters", False, "none"),
            (0.5, "meters", True, "none"),
            (2.0, "meters", True, "sim3"),
        ],
    )
    def test_evo_agreement(self, pair, delta, unit, all_pairs, alignment):
        P, Q = pair
        ref, est = _evo_traj(Q), _evo_align(_evo_traj(P), _evo_traj(Q), alignment)
        evo_unit = evo_metrics.Unit.frames if unit == "frames" else evo_metrics.Unit.meters
        ours = relative_pose_error(P, Q, delta=delta, unit=unit, all_pairs=all_pairs, alignment=alignment)
        for rel, prefix in (
            (evo_metrics.PoseRelation.translation_part, "trans"),
            (evo_metrics.PoseRelation.rotation_angle_deg, "rot"),
        ):
            rpe = evo_metrics.RPE(rel, delta=delta, delta_unit=evo_unit, all_pairs=all_pairs)
            rpe.process_data((ref, est))
            assert ours["num_pairs"] == len(rpe.error)
            for k in STAT_KEYS:
                assert ours[prefix][k] == pytest.approx(rpe.get_statistic(EVO_STATS[k]), abs=1e-9), k

    def test_pairs_frames_cardinality(self):
        P = random_poses(np.random.default_rng(0), 500)
        assert rpe_pairs(P, 10, "frames").shape == (49, 2)
        assert rpe_pairs(P, 10, "frames", all_pairs=True).shape == (490, 2)
        assert rpe_pairs(P[:5], 10, "frames", all_pairs=True).shape == (0, 2)

    def test_pairs_meters_plateaus(self):
        # standing still for several frames: the earliest index of a plateau is chosen, as evo's argmin
        from evo.core.filters import filter_pairs_by_path

        P = np.tile(np.eye(4), (12, 1, 1))
        P[:, 0, 3] = [0, 0, 1, 1, 1, 2, 3, 3, 3, 3, 4, 5]
        for all_pairs in (False, True):
            ours = rpe_pairs(P, 1.0, "meters", all_pairs=all_pairs).tolist()
            ref = filter_pairs_by_path(list(P), 1.0, tol=0.1, all_pairs=all_pairs)
            assert ours == [list(p) for p in ref]

    def test_pairs_from_reference(self, pair):
        P, Q = pair
        a = relative_pose_errors(P, Q, 1.0, "meters", pairs_from_reference=True)[2]
        assert torch.equal(a, rpe_pairs(Q, 1.0, "meters"))
        with pytest.raises(TypeError, match="pairs_from_ref"):
            relative_pose_errors(P, Q, 1.0, "meters", pairs_from_ref=True)  # a misspelt option is named

    def test_feature_rigid_invariance(self, pair):
        P, Q = pair
        rng = np.random.default_rng(1)
        moved, _ = sim3_copy(rng, P, scale=1.0)
        a = relative_pose_error(P, Q, delta=5)
        b = relative_pose_error(moved, Q, delta=5)
        for part in ("trans", "rot"):
            for k in STAT_KEYS:
                assert a[part][k] == pytest.approx(b[part][k], abs=1e-9)

    def test_exception(self, pair):
        P, Q = pair
        with pytest.raises(ValueError, match="no RPE pairs"):
            relative_pose_error(P, Q, delta=1000)
        with pytest.raises(ValueError, match="integer"):
            relative_pose_error(P, Q, delta=1.5, unit="frames")
        with pytest.raises(ValueError, match="unit"):
            relative_pose_error(P, Q, delta=1, unit="seconds")


def _mpe_reference(P, Q, delta, all_pairs):
    """Plain-numpy loop over the seed formula (eq. 2.3-2.5)."""
    starts = range(0, len(P) - delta) if all_pairs else range(0, len(P) - delta, delta)
    ratios = []
    for i in starts:
        j = i + delta
        if not all_pairs and j >= len(P):
            break
        Qij = np.linalg.inv(Q[i]) @ Q[j]
        Pij = np.linalg.inv(P[i]) @ P[j]
        E = np.linalg.inv(Qij) @ Pij
        ratios.append(np.linalg.norm(E[:3, 3]) / np.linalg.norm(Qij[:3, 3]))
    return 100 * np.mean(ratios)


class TestMPE:
    @pytest.mark.parametrize(("delta", "all_pairs"), [(1, False), (1, True), (10, False), (10, True)])
    def test_reference_loop(self, delta, all_pairs):
        rng = np.random.default_rng(5)
        Q = random_poses(rng, 101)
        P = noisy_copy(rng, Q, sigma_t=0.01)
        ours = mean_position_error(P, Q, delta=delta, all_pairs=all_pairs)
        assert ours == pytest.approx(_mpe_reference(P, Q, delta, all_pairs), rel=1e-12)

    def test_feature(self):
        rng = np.random.default_rng(2)
        Q = random_poses(rng, 60)
        P, _ = sim3_copy(rng, Q, scale=0.3)
        assert mean_position_error(P, Q, delta=3, alignment="sim3") < 1e-9
        assert mean_position_error(P, Q, delta=3, alignment="none") == pytest.approx(70.0, rel=1e-9)
        noisy = noisy_copy(rng, Q, sigma_t=0.02)
        # larger delta -> smaller relative error for white position noise
        assert mean_position_error(noisy, Q, delta=10, all_pairs=True) < mean_position_error(
            noisy, Q, delta=1
        )

    def test_zero_motion_guard(self):
        Q = np.tile(np.eye(4), (4, 1, 1))
        with pytest.raises(ValueError, match="reference motion"):
            mean_position_error(Q, Q, delta=1)


class TestNormalizedAPE:
    def test_sim3_matches_definition(self, pair):
        P, Q = pair
        ref, est = _evo_traj(Q), _evo_align(_evo_traj(P), _evo_traj(Q), "sim3")
        ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        ape.process_data((ref, est))
        expected = 100 * ape.get_statistic(evo_metrics.StatisticsType.mean) / ref.path_length
        assert normalized_ape(P, Q, alignment="sim3") == pytest.approx(expected, rel=1e-9)

    def test_first_5s(self):
        rng = np.random.default_rng(4)
        Q = random_poses(rng, 200)  # 50 ms apart: 10 s
        P = noisy_copy(rng, Q, sigma_t=0.03)
        est, ref = make_traj(P), make_traj(Q)
        n = 101  # poses with t - t0 <= 5 s
        evo_ref = _evo_traj(Q)
        evo_est = _evo_align(_evo_traj(P), evo_ref, "se3", n=n)
        ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        ape.process_data((evo_ref, evo_est))
        expected = 100 * ape.get_statistic(evo_metrics.StatisticsType.mean) / evo_ref.path_length
        assert normalized_ape(est, ref, alignment="se3_first_5s") == pytest.approx(expected, rel=1e-9)
        got = normalized_ape(P, Q, alignment="se3_first_5s", timestamps_us=ref.timestamps_us)
        assert got == pytest.approx(expected, rel=1e-9)
        with pytest.raises(ValueError, match="timestamps"):
            normalized_ape(P, Q, alignment="se3_first_5s")


def test_error_statistics_numpy():
    e = torch.tensor([3.0, 1.0, 4.0, 1.5], dtype=torch.float64)
    s = error_statistics(e)
    a = e.numpy()
    assert s["median"] == np.median(a) and s["std"] == pytest.approx(np.std(a), rel=1e-15)
    assert s["rmse"] == pytest.approx(np.sqrt(np.mean(a**2)), rel=1e-15)
    with pytest.raises(ValueError):
        error_statistics(torch.zeros(0))


def test_trajectory_on_device(device, pair):
    P, Q = pair
    est = make_traj(P).to(device)
    ref = make_traj(Q).to(device)
    assert absolute_trajectory_error(est, ref, "sim3") == pytest.approx(
        absolute_trajectory_error(P, Q, "sim3")
    )
    assert isinstance(est, Trajectory)
