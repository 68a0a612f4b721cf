"""The fast trajectory-metric paths (numba kernels, torch component path) vs the 4x4 reference and evo."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from evo.core import metrics as evo_metrics
from evo.core.trajectory import PoseTrajectory3D

from evo_toolkit.geometry.se3 import relative_pose, rotation_angle
from evo_toolkit.metrics.functional import _trajectory_kernels
from evo_toolkit.metrics.functional import trajectory as traj_mod
from evo_toolkit.metrics.functional.trajectory import (
    absolute_trajectory_error,
    mean_position_error,
    normalized_ape,
    relative_pose_error,
    relative_pose_errors,
)
from trajectory.helpers import noisy_copy, random_poses, sim3_copy

N = 2000


@pytest.fixture(scope="module")
def pair():
    rng = np.random.default_rng(3)
    Q = random_poses(rng, N)
    P, _ = sim3_copy(rng, noisy_copy(rng, Q), scale=0.6)
    return torch.from_numpy(P), torch.from_numpy(Q)


def _reference_pair_errors(P, Q, pairs):
    """The former implementation: E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j) with 4x4 products."""
    i, j = pairs[:, 0], pairs[:, 1]
    Q_ij = relative_pose(Q[i], Q[j])
    E = relative_pose(Q_ij, relative_pose(P[i], P[j]))
    return (
        torch.linalg.vector_norm(E[:, :3, 3], dim=-1),
        torch.rad2deg(rotation_angle(E[:, :3, :3])),
        torch.linalg.vector_norm(Q_ij[:, :3, 3], dim=-1),
    )


@pytest.mark.parametrize("numba", [True, False])
@pytest.mark.parametrize(
    "delta,unit,all_pairs",
    [(1, "frames", False), (7, "frames", True), (2.0, "meters", False), (2.0, "meters", True)],
)
def test_pair_errors_equal_the_4x4_reference(pair, numba, delta, unit, all_pairs, monkeypatch):
    if not numba:
        monkeypatch.setenv("EVO_TOOLKIT_NUMBA", "0")
    elif not _trajectory_kernels.available():
        pytest.skip("numba not installed")
    P, Q = pair
    trans, rot, pairs = relative_pose_errors(P, Q, delta, unit, all_pairs=all_pairs)
    ref_t, ref_r, _ = _reference_pair_errors(P, Q, pairs)
    torch.testing.assert_close(trans, ref_t, rtol=0, atol=1e-9)
    torch.testing.assert_close(rot, ref_r, rtol=0, atol=1e-9)


@pytest.mark.parametrize("numba", [True, False])
def test_values_equal_evo(pair, numba, monkeypatch):
    if not numba:
        monkeypatch.setenv("EVO_TOOLKIT_NUMBA", "0")
    P, Q = pair
    ts = np.arange(N, dtype=float) * 0.05
    ref = PoseTrajectory3D(poses_se3=list(Q.numpy()), timestamps=ts)
    est = PoseTrajectory3D(poses_se3=list(P.numpy()), timestamps=ts)
    aligned = copy.deepcopy(est)
    aligned.align(ref, correct_scale=True)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, aligned))
    assert (
        abs(absolute_trajectory_error(P, Q, "sim3") - ape.get_statistic(evo_metrics.StatisticsType.rmse))
        < 1e-9
    )
    for delta, unit, all_pairs in ((1, "frames", False), (5.0, "meters", True)):
        ours = relative_pose_error(P, Q, delta, unit, all_pairs)
        for relation, key in (
            (evo_metrics.PoseRelation.translation_part, "trans"),
            (evo_metrics.PoseRelation.rotation_angle_deg, "rot"),
        ):
            evo_unit = evo_metrics.Unit.frames if unit == "frames" else evo_metrics.Unit.meters
            rpe = evo_metrics.RPE(relation, delta=delta, delta_unit=evo_unit, all_pairs=all_pairs)
            rpe.process_data((ref, est))
            for stat in ("rmse", "mean", "median", "max"):
                assert abs(ours[key][stat] - rpe.get_statistic(evo_metrics.StatisticsType(stat))) < 1e-9


def test_kernels_and_torch_path_agree(pair, monkeypatch):
    P, Q = pair
    values = []
    for flag in ("1", "0"):
        monkeypatch.setenv("EVO_TOOLKIT_NUMBA", flag)
        values.append(
            [
                absolute_trajectory_error(P, Q, "se3"),
                absolute_trajectory_error(P, Q, "sim3"),
                absolute_trajectory_error(P, Q, "sim3", align_first_n=40),
                relative_pose_error(P, Q, 0.8, "meters")["trans"]["max"],
                mean_position_error(P, Q, 5, all_pairs=True),
                normalized_ape(P, Q, "sim3"),
                relative_pose_error(P, Q, 3, all_pairs=True)["rot"]["rmse"],
            ]
        )
    np.testing.assert_allclose(values[0], values[1], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("flag", ["1", "0"])
def test_fast_se3_check_rejects_like_check_se3(pair, flag, monkeypatch):
    monkeypatch.setenv("EVO_TOOLKIT_NUMBA", flag)
    P, Q = pair
    bad = P.clone()
    bad[17, :3, :3] *= 1.01  # not orthonormal
    with pytest.raises(ValueError, match=r"estimate\[17\]: not a valid SE\(3\) pose"):
        absolute_trajectory_error(bad, Q)
    nan = Q.clone()
    nan[5, 0, 3] = float("nan")
    with pytest.raises(ValueError, match=r"reference\[5\]: pose contains NaN"):
        absolute_trajectory_error(P, nan)
    traj_mod._check_se3_fast(P, "estimate")  # valid poses pass


def test_path_ids_kernel_equals_the_loop(pair, monkeypatch):
    P, _ = pair
    pairs = [traj_mod.rpe_pairs(P, d, "meters") for d in (0.35, 2.0, 7.5)]
    monkeypatch.setenv("EVO_TOOLKIT_NUMBA", "0")
    for d, got in zip((0.35, 2.0, 7.5), pairs):
        assert torch.equal(got, traj_mod.rpe_pairs(P, d, "meters"))


def test_one_thread_and_many_give_the_same_values(monkeypatch):
    """The kernels' parallel drivers (blocks of poses, reduced in block order) equal the serial ones."""
    if not _trajectory_kernels.available():
        pytest.skip("numba not installed")
    rng = np.random.default_rng(11)
    Q = random_poses(rng, 3 * _trajectory_kernels.PER_THREAD + 123)
    P = torch.from_numpy(sim3_copy(rng, noisy_copy(rng, Q), scale=1.3)[0])
    Q = torch.from_numpy(Q)

    def values() -> list[float]:
        return [
            absolute_trajectory_error(P, Q, "se3"),
            absolute_trajectory_error(P, Q, "sim3", align_first_n=9000),
            relative_pose_error(P, Q, 1)["rot"]["rmse"],
            relative_pose_error(P, Q, 3.0, "meters", all_pairs=True)["trans"]["rmse"],
            mean_position_error(P, Q, 4, all_pairs=True),
        ]

    monkeypatch.setattr(_trajectory_kernels, "PER_THREAD_STREAMING", _trajectory_kernels.PER_THREAD)
    monkeypatch.setattr(torch, "get_num_threads", lambda: 1)
    serial = values()
    monkeypatch.setattr(torch, "get_num_threads", lambda: 3)
    impl, calls = _trajectory_kernels._impl(), []
    for name in ("se3_max_error", "position_sums", "aligned_errors", "pair_errors", "step_lengths"):
        kernel = getattr(impl, f"{name}_parallel")
        monkeypatch.setattr(
            impl, f"{name}_parallel", lambda *a, _k=kernel, _n=name: calls.append(_n) or _k(*a)
        )
    assert values() == serial  # bit-identical
    assert {"se3_max_error", "position_sums", "aligned_errors", "pair_errors", "step_lengths"} <= set(calls)
    bad = P.clone()
    bad[2 * _trajectory_kernels.PER_THREAD + 5, 0, 0] = float("inf")  # in a later thread's blocks
    with pytest.raises(ValueError, match=rf"estimate\[{2 * _trajectory_kernels.PER_THREAD + 5}\]"):
        absolute_trajectory_error(bad, Q)
