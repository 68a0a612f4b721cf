from __future__ import annotations

import numpy as np
import pytest
import torch

from evo_toolkit.trajectory import Trajectory
from evo_toolkit.utils.errors import ShapeError
from trajectory.helpers import make_traj, random_poses


@pytest.fixture
def traj():
    return make_traj(random_poses(np.random.default_rng(0), 20))


class TestTrajectory:
    def test_smoke_inputs(self):
        P = random_poses(np.random.default_rng(1), 5)
        for ts, poses in (
            (np.arange(5), P),
            (torch.arange(5), torch.from_numpy(P)),
            (torch.arange(5, dtype=torch.int32), torch.from_numpy(P).float()),
            ([0, 1, 2, 3, 4], P.tolist()),
        ):
            t = Trajectory(ts, poses)
            assert t.timestamps_us.dtype == torch.int64 and t.poses.dtype == torch.float64
        assert len(Trajectory(np.zeros(0, dtype=np.int64), np.zeros((0, 4, 4)))) == 0

    def test_cardinality(self, traj):
        assert len(traj) == 20
        assert traj.positions.shape == (20, 3) and traj.rotations.shape == (20, 3, 3)
        assert len(traj[2:7]) == 5 and len(traj[-1]) == 1
        assert len(traj[torch.tensor([0, 3, 5])]) == 3
        mask = np.zeros(20, dtype=bool)
        mask[::2] = True
        assert len(traj[mask]) == 10
        ts, poses = traj.to_numpy()
        assert ts.dtype == np.int64 and poses.shape == (20, 4, 4)

    def test_exception(self, traj):
        P = traj.poses
        with pytest.raises(ShapeError, match="one pose per timestamp"):
            Trajectory(traj.timestamps_us[:-1], P)
        with pytest.raises(ShapeError, match="poses"):
            Trajectory(traj.timestamps_us, P[:, :3])
        with pytest.raises(TypeError, match="integer microseconds"):
            Trajectory(traj.timestamps_us.double() / 1e6, P)
        ts = traj.timestamps_us.clone()
        ts[5] = ts[4]
        with pytest.raises(ValueError, match=r"strictly increasing: timestamps_us\[4\]"):
            Trajectory(ts, P)
        bad = P.clone()
        bad[7, :3, :3] *= 1.01
        with pytest.raises(ValueError, match=r"poses\[7\]"):
            Trajectory(traj.timestamps_us, bad)
        bad = P.clone()
        bad[2, 3, 0] = 1.0
        with pytest.raises(ValueError, match=r"poses\[2\]"):
            Trajectory(traj.timestamps_us, bad)
        bad = P.clone()
        bad[3, 0, 0] = -bad[3, 0, 0]  # reflection-like, det wrong
        bad[3, :3, :3] = -P[3, :3, :3]
        with pytest.raises(ValueError, match=r"poses\[3\]"):
            Trajectory(traj.timestamps_us, bad)
        with pytest.raises(IndexError):
            traj[20]
        with pytest.raises(ValueError, match="scale"):
            traj.scale(-1.0)
        with pytest.raises(ValueError, match="SE"):
            traj.transform(2 * torch.eye(4, dtype=torch.float64))

    def test_feature_path_length(self):
        P = np.tile(np.eye(4), (4, 1, 1))
        P[:, :3, 3] = [[0, 0, 0], [3, 4, 0], [3, 4, 2], [3, 4, 2]]
        t = make_traj(P)
        assert t.path_length_m() == pytest.approx(7.0)
        assert t.duration_us == 150_000
        assert t[:1].path_length_m() == 0.0

    def test_feature_transform_returns_new(self, traj):
        before = traj.poses.clone()
        T = torch.from_numpy(random_poses(np.random.default_rng(9), 1)[0])
        T[:3, 3] = torch.tensor([1.0, -2.0, 3.0], dtype=torch.float64)
        moved = traj.transform(T)
        assert torch.equal(traj.poses, before)
        torch.testing.assert_close(moved.poses, T @ before)
        torch.testing.assert_close(traj.transform(T, right=True).poses, before @ T)
        scaled = traj.scale(2.0)
        torch.testing.assert_close(scaled.positions, 2 * traj.positions)
        torch.testing.assert_close(scaled.rotations, traj.rotations)
        assert "N=20" in repr(traj)

    def test_frozen(self, traj):
        with pytest.raises(AttributeError):
            traj.poses = traj.poses  # type: ignore[misc]

    def test_device(self, traj, device):
        t = traj.to(device)
        assert t.poses.device.type == device.type and t.timestamps_us.device.type == device.type
        assert t.poses.dtype == torch.float64
        assert t.path_length_m() == pytest.approx(traj.path_length_m())
