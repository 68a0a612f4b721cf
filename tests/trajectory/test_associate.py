from __future__ import annotations

import numpy as np
import pytest
from evo.core import sync
from evo.core.trajectory import PoseTrajectory3D

from evo_toolkit.trajectory import AssociationError, Trajectory, associate, matching_time_indices
from trajectory.helpers import random_poses


def _traj(ts_us: np.ndarray, seed: int = 0) -> Trajectory:
    return Trajectory(ts_us.astype(np.int64), random_poses(np.random.default_rng(seed), len(ts_us)))


def _evo(t: Trajectory) -> PoseTrajectory3D:
    ts, P = t.to_numpy()
    return PoseTrajectory3D(poses_se3=list(P), timestamps=ts / 1e6)


class TestAssociate:
    def test_exact(self):
        t = _traj(np.arange(10) * 50_000)
        a, b = associate(t, t)
        assert len(a) == len(b) == 10

    @pytest.mark.parametrize("offset_us", [0, 3_000, -7_000, 120_000])
    def test_evo_agreement_with_offsets(self, offset_us):
        # evo test_sync idea: fake stamps with jitter and a constant offset; the estimate is denser
        rng = np.random.default_rng(abs(offset_us) + 1)
        ref_ts = np.arange(40) * 50_000 + 1_000_000
        est_ts = np.sort(np.unique(np.arange(0, 2_400_000, 20_000) + rng.integers(0, 5_000, 120)))
        ref, est = _traj(ref_ts, 1), _traj(est_ts, 2)
        max_diff = 8_000
        a, b = associate(est, ref, max_diff_us=max_diff, offset_us=offset_us)
        evo_ref, evo_est = sync.associate_trajectories(
            _evo(ref), _evo(est), max_diff=max_diff / 1e6, offset_2=offset_us / 1e6
        )
        np.testing.assert_array_equal(
            a.timestamps_us.numpy(), np.round(evo_est.timestamps * 1e6).astype(np.int64)
        )
        np.testing.assert_array_equal(
            b.timestamps_us.numpy(), np.round(evo_ref.timestamps * 1e6).astype(np.int64)
        )
        np.testing.assert_allclose(a.poses.numpy(), np.stack(evo_est.poses_se3))
        assert np.all(np.abs(a.timestamps_us.numpy() + offset_us - b.timestamps_us.numpy()) <= max_diff)

    def test_reference_denser(self):
        est = _traj(np.arange(5) * 100_000 + 2_000, 3)
        ref = _traj(np.arange(50) * 10_000, 4)
        a, b = associate(est, ref, max_diff_us=5_000)
        assert len(a) == 5
        np.testing.assert_array_equal(b.timestamps_us.numpy(), np.arange(5) * 100_000)

    def test_tie_takes_earlier(self):
        i1, i2 = matching_time_indices(np.array([15]), np.array([10, 20]), max_diff_us=5)
        assert i1.tolist() == [0] and i2.tolist() == [0]

    def test_collision_keeps_nearest(self):
        # two estimate stamps both nearest to ref stamp 100: keep only the closer one (documented deviation)
        est = _traj(np.array([90, 99, 300]), 5)
        ref = _traj(np.array([100, 300, 500, 700]), 6)
        a, b = associate(est, ref, max_diff_us=20)
        assert a.timestamps_us.tolist() == [99, 300] and b.timestamps_us.tolist() == [100, 300]

    def test_exception(self):
        est = _traj(np.arange(5) * 10)
        ref = _traj(np.arange(5) * 10 + 1_000_000)
        with pytest.raises(AssociationError, match="no matching timestamps"):
            associate(est, ref, max_diff_us=10)
        with pytest.raises(ValueError, match="max_diff_us"):
            associate(est, ref, max_diff_us=-1)
