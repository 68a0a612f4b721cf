"""Trajectory metrics on hand-made trajectories whose values are worked out by hand (in the comments).

The reference is a planar square loop of side 2 m sampled every metre (corners and edge midpoints), so
every step is exactly 1 m and the positions are not collinear (Umeyama needs a rank-2 covariance; a
straight line raises :class:`AlignmentError`, tested at the end). The camera yaws with the direction of
travel and carries a fixed roll, so the rotations are not trivial; every hand value below holds for any
rotations as long as estimate and reference share them.
"""

from __future__ import annotations

import math

import pytest
import torch

from evo_toolkit.metrics.functional import (
    absolute_trajectory_error,
    absolute_translation_errors,
    mean_position_error,
    normalized_ape,
    relative_pose_error,
)
from evo_toolkit.trajectory import AlignmentError, Trajectory, integrate, relative_motions

# corners (0,0), (2,0), (2,2), (0,2) with the edge midpoints between them, counter-clockwise
SQUARE = [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (1, 2), (0, 2), (0, 1)]
DT_US = 1_000_000  # one pose per second


def _rot(axis: str, angle_rad: float) -> torch.Tensor:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R = torch.eye(3, dtype=torch.float64)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _square_loop(closed: bool = False) -> Trajectory:
    """The reference: 8 (or 9 with the closing pose) poses 1 s apart, every step 1 m long."""
    pts = SQUARE + ([SQUARE[0]] if closed else [])
    poses = torch.eye(4, dtype=torch.float64).repeat(len(pts), 1, 1)
    for k, (x, y) in enumerate(pts):
        # heading = direction of the next step (of the previous one for the last pose)
        (ax, ay), (bx, by) = (pts[k], pts[k + 1]) if k + 1 < len(pts) else (pts[k - 1], pts[k])
        poses[k, :3, :3] = _rot("z", math.atan2(by - ay, bx - ax)) @ _rot("x", 0.2)
        poses[k, :3, 3] = torch.tensor([x, y, 0.0], dtype=torch.float64)
    return Trajectory(torch.arange(len(pts), dtype=torch.int64) * DT_US, poses)


def _with_positions(traj: Trajectory, positions: torch.Tensor) -> Trajectory:
    poses = traj.poses.clone()
    poses[:, :3, 3] = positions
    return Trajectory(traj.timestamps_us, poses)


class TestConstantOffset:
    """Estimate = reference moved by o = (0.3, -0.4, 1.2) m in the world frame; |o| = 1.3 m."""

    OFFSET = torch.tensor([0.3, -0.4, 1.2], dtype=torch.float64)

    def _pair(self) -> tuple[Trajectory, Trajectory]:
        ref = _square_loop()
        return _with_positions(ref, ref.positions + self.OFFSET), ref

    def test_ate(self) -> None:
        est, ref = self._pair()
        # no alignment: every error is |o| = sqrt(0.09 + 0.16 + 1.44) = 1.3, so rmse = 1.3
        assert absolute_trajectory_error(est, ref, alignment="none") == pytest.approx(1.3, abs=1e-12)
        errors = absolute_translation_errors(est, ref, alignment="none")
        torch.testing.assert_close(errors, torch.full((8,), 1.3, dtype=torch.float64), rtol=0, atol=1e-12)
        # a rigid (or similarity, or first-pose) alignment removes a pure translation exactly
        for alignment in ("se3", "sim3", "origin"):
            assert absolute_trajectory_error(est, ref, alignment=alignment) < 1e-9, alignment

    def test_relative_metrics_are_blind_to_it(self) -> None:
        est, ref = self._pair()
        # P_i = T_o Q_i, so P_i^-1 P_j = Q_i^-1 Q_j: every relative error is exactly zero
        rpe = relative_pose_error(est, ref, delta=1)
        assert rpe["trans"]["max"] < 1e-12 and rpe["rot"]["max"] < 1e-5
        assert rpe["num_pairs"] == 7
        assert mean_position_error(est, ref, delta=1) < 1e-10
        assert normalized_ape(est, ref, alignment="se3") < 1e-8


class TestKnownScale:
    """Estimate = 2 x reference positions (about the world origin), same rotations."""

    def _pair(self) -> tuple[Trajectory, Trajectory]:
        ref = _square_loop()
        return _with_positions(ref, 2.0 * ref.positions), ref

    def test_ate(self) -> None:
        est, ref = self._pair()
        assert absolute_trajectory_error(est, ref, alignment="sim3") < 1e-9
        # SE(3): centred, x_c = 2 y_c, so the covariance is symmetric PSD and R = I, t = -centroid;
        # the residual is -y_c: its RMS is the RMS distance of the square's points from its centre
        # (1, 1): corners sqrt(2), midpoints 1, so ATE = sqrt((4 * 2 + 4 * 1) / 8) = sqrt(1.5)
        assert absolute_trajectory_error(est, ref, alignment="se3") == pytest.approx(math.sqrt(1.5), abs=1e-9)
        # without alignment: |2 q - q| = |q|, distances of the points from (0, 0)
        sq = sum(x * x + y * y for x, y in SQUARE) / len(SQUARE)  # (0+1+4+5+8+5+4+1)/8 = 3.5
        ate_none = absolute_trajectory_error(est, ref, alignment="none")
        assert ate_none == pytest.approx(math.sqrt(sq), abs=1e-12)
        assert sq == 3.5

    def test_rpe_and_mpe(self) -> None:
        est, ref = self._pair()
        # E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j) = [I | R_j^T (c - 1)(q_j - q_i)]: |trans| = (c - 1) x 1 m = 1 m
        rpe = relative_pose_error(est, ref, delta=1)
        for stat in ("rmse", "mean", "min", "max"):
            assert rpe["trans"][stat] == pytest.approx(1.0, abs=1e-12), stat
        assert rpe["rot"]["max"] < 1e-5
        # MPE = 100 * (c - 1) |dq| / |dq| = 100 %
        assert mean_position_error(est, ref, delta=1) == pytest.approx(100.0, abs=1e-10)
        # a Sim(3) alignment first removes the scale, and with it every relative error
        assert relative_pose_error(est, ref, delta=1, alignment="sim3")["trans"]["max"] < 1e-9
        assert mean_position_error(est, ref, delta=1, alignment="sim3") < 1e-7

    def test_normalized_ape(self) -> None:
        est, ref = self._pair()
        assert normalized_ape(est, ref, alignment="sim3") < 1e-8
        # SE(3): mean distance from the centre (4 sqrt(2) + 4 * 1) / 8 over the 7 m path, in percent
        hand = 100.0 * (4 * math.sqrt(2.0) + 4.0) / 8.0 / 7.0
        assert normalized_ape(est, ref, alignment="se3") == pytest.approx(hand, abs=1e-8)


class TestLinearDrift:
    """Estimate drifts d = 0.05 m per step along world x: p_est,k = q_k + k d e_x."""

    D = 0.05

    def _pair(self) -> tuple[Trajectory, Trajectory]:
        ref = _square_loop()
        drift = torch.zeros(len(ref), 3, dtype=torch.float64)
        drift[:, 0] = self.D * torch.arange(len(ref), dtype=torch.float64)
        return _with_positions(ref, ref.positions + drift), ref

    def test_rpe(self) -> None:
        est, ref = self._pair()
        # E = [I | R_i'^T d e_x] for consecutive poses (the rotations are shared): |trans| = d exactly
        rpe = relative_pose_error(est, ref, delta=1)
        for stat in ("rmse", "mean", "median", "min", "max"):
            assert rpe["trans"][stat] == pytest.approx(self.D, abs=1e-12), stat
        assert rpe["trans"]["std"] < 1e-12
        assert rpe["rot"]["max"] < 1e-5
        # delta = 2 frames: consecutive pairs (0,2), (2,4), (4,6), each drifting 2 d
        rpe2 = relative_pose_error(est, ref, delta=2)
        assert rpe2["num_pairs"] == 3
        assert rpe2["trans"]["mean"] == pytest.approx(2 * self.D, abs=1e-12)

    def test_mpe(self) -> None:
        est, ref = self._pair()
        # the thesis' MPE: 100 * d / step length = 100 * 0.05 / 1 m = 5 %
        assert mean_position_error(est, ref, delta=1) == pytest.approx(100.0 * self.D / 1.0, abs=1e-10)
        assert mean_position_error(est, ref, delta=1, all_pairs=True) == pytest.approx(5.0, abs=1e-10)
        # delta = 2: pairs (0,2), (2,4), (4,6) join two corners along one side (2 m): 100 * 2d / 2 m
        assert mean_position_error(est, ref, delta=2) == pytest.approx(100.0 * 2 * self.D / 2.0, abs=1e-10)
        # all pairs at delta = 2 also use the midpoint pairs across a corner (sqrt(2) m apart):
        # (0,2) 2 m, (1,3) sqrt2, (2,4) 2, (3,5) sqrt2, (4,6) 2, (5,7) sqrt2
        hand = 100.0 * 2 * self.D * (3 / 2.0 + 3 / math.sqrt(2.0)) / 6
        assert mean_position_error(est, ref, delta=2, all_pairs=True) == pytest.approx(hand, abs=1e-10)

    def test_ate_no_alignment(self) -> None:
        est, ref = self._pair()
        # error k d for k = 0..7: rmse = d sqrt(sum k^2 / 8) = d sqrt(140 / 8)
        expected = self.D * math.sqrt(sum(k * k for k in range(8)) / 8)
        assert absolute_trajectory_error(est, ref, alignment="none") == pytest.approx(expected, abs=1e-12)

    def test_normalized_ape_first_5s(self) -> None:
        # the HKU protocol: SE(3) fitted on the first 5 s only. The closed loop (9 poses, 8 m) is exact
        # for t <= 5 s (poses 0..5, not collinear) and then drifts d per step: errors 0 x 6, d, 2d, 3d
        ref = _square_loop(closed=True)
        d = 0.3
        k = torch.arange(len(ref), dtype=torch.float64)
        drift = torch.zeros(len(ref), 3, dtype=torch.float64)
        drift[:, 0] = d * (k - 5).clamp(min=0)
        est = _with_positions(ref, ref.positions + drift)
        # mean error 6 d / 9, path length 8 m: 100 * (6 * 0.3 / 9) / 8 = 2.5 %
        assert ref.path_length_m() == pytest.approx(8.0, abs=1e-12)
        assert normalized_ape(est, ref, alignment="se3_first_5s") == pytest.approx(2.5, abs=1e-8)
        # the window is the reference clock's first 5 s: plain poses need the timestamps passed
        value = normalized_ape(
            est.poses, ref.poses, alignment="se3_first_5s", timestamps_us=ref.timestamps_us
        )
        assert value == pytest.approx(2.5, abs=1e-8)


class TestIntegrationRoundTrip:
    def test_square_by_hand(self) -> None:
        # four times "1 m forward (x), then yaw +90 deg" closes a unit square and returns to the start
        step = torch.eye(4, dtype=torch.float64)
        step[:3, :3] = _rot("z", math.pi / 2)
        step[0, 3] = 1.0
        traj = integrate(step.repeat(4, 1, 1), timestamps_us=torch.arange(5) * DT_US)
        expected = torch.tensor([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 0]], dtype=torch.float64)
        torch.testing.assert_close(traj.positions, expected, rtol=0, atol=1e-12)
        torch.testing.assert_close(traj.poses[-1], torch.eye(4, dtype=torch.float64), rtol=0, atol=1e-12)
        assert traj.path_length_m() == pytest.approx(4.0, abs=1e-12)

    def test_relative_motions_integrate_back(self) -> None:
        ref = _square_loop(closed=True)
        # start somewhere else in the world, so the anchor pose matters
        T0 = torch.eye(4, dtype=torch.float64)
        T0[:3, :3] = _rot("y", 0.7) @ _rot("x", -0.3)
        T0[:3, 3] = torch.tensor([5.0, -2.0, 1.5], dtype=torch.float64)
        traj = Trajectory(ref.timestamps_us, T0 @ ref.poses)
        motions = relative_motions(traj)
        assert motions.shape == (len(traj) - 1, 4, 4)
        # every step of the loop is 1 m long, whatever the world frame
        torch.testing.assert_close(
            torch.linalg.vector_norm(motions[:, :3, 3], dim=1), torch.ones(8, dtype=torch.float64)
        )
        back = integrate(motions, traj.poses[0], timestamps_us=traj.timestamps_us)
        assert torch.equal(back.timestamps_us, traj.timestamps_us)
        torch.testing.assert_close(back.poses, traj.poses, rtol=0, atol=1e-12)
        assert absolute_trajectory_error(back, traj, alignment="none") < 1e-12
        # integrated from the identity instead, it is the trajectory seen from its first pose
        local = integrate(motions, timestamps_us=traj.timestamps_us)
        torch.testing.assert_close(traj.poses[0] @ local.poses, traj.poses, rtol=0, atol=1e-12)


def test_straight_line_cannot_be_umeyama_aligned() -> None:
    # collinear positions leave the rotation about the line undetermined: the fit refuses, while the
    # unaligned metrics keep their hand values (estimate = 2 x a 1 m-step line: ATE = RMS of k m)
    poses = torch.eye(4, dtype=torch.float64).repeat(5, 1, 1)
    poses[:, 0, 3] = torch.arange(5, dtype=torch.float64)
    ref = Trajectory(torch.arange(5) * DT_US, poses)
    est = _with_positions(ref, 2.0 * ref.positions)
    for alignment in ("se3", "sim3"):
        with pytest.raises(AlignmentError):
            absolute_trajectory_error(est, ref, alignment=alignment)
    # errors 0, 1, 2, 3, 4 m: rmse = sqrt(30 / 5)
    ate_none = absolute_trajectory_error(est, ref, alignment="none")
    assert ate_none == pytest.approx(math.sqrt(30 / 5), abs=1e-12)
    assert relative_pose_error(est, ref, delta=1)["trans"]["mean"] == pytest.approx(1.0, abs=1e-12)
