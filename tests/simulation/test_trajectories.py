from __future__ import annotations

import math

import pytest
import torch

from evo_toolkit.geometry.se3 import so3_exp, so3_log
from evo_toolkit.simulation.trajectories import SPEED_PRESETS, SinusoidTrajectory, random_trajectory
from evo_toolkit.utils.errors import ShapeError

LO = torch.tensor([-1.0, -0.6, -1.5])
HI = torch.tensor([1.2, 1.0, 1.5])


class TestTrajectories:
    @pytest.mark.parametrize("speed", list(SPEED_PRESETS))
    def test_smoke(self, speed: str) -> None:
        tr = random_trajectory(1, LO, HI, speed)  # type: ignore[arg-type]
        assert isinstance(tr, SinusoidTrajectory)
        T = tr.pose(0)
        assert T.shape == (4, 4) and T.dtype == torch.float64
        assert set(tr.to_dict()) >= {"center", "amp", "freq"}

    def test_cardinality(self) -> None:
        tr = random_trajectory(2, LO, HI)
        ts = torch.arange(0, 1_000_000, 100_000)
        assert tr.pose(ts).shape == (10, 4, 4)
        assert tr.position(ts).shape == tr.velocity(ts).shape == tr.angular_velocity(ts).shape == (10, 3)
        assert tr.rotation(ts).shape == (10, 3, 3) and tr.velocity(5).shape == (3,)

    def test_exception(self) -> None:
        with pytest.raises(ValueError, match="speed"):
            random_trajectory(0, LO, HI, "warp")  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="exceed"):
            random_trajectory(0, HI, LO)
        with pytest.raises(ShapeError):
            random_trajectory(0, LO[:2], HI)

    @pytest.mark.parametrize("speed", list(SPEED_PRESETS))
    def test_feature_inside_speed_smooth(self, speed: str) -> None:
        tr = random_trajectory(3, LO, HI, speed)  # type: ignore[arg-type]
        # RMS speeds over a long window (the slowest components have periods of tens of seconds)
        t_long = torch.arange(0, 600_000_000, 20_000)
        p_long = tr.position(t_long)
        assert (p_long >= LO.double()).all() and (p_long <= HI.double()).all()
        v_target, w_target = SPEED_PRESETS[speed]
        v_rms = float(tr.velocity(t_long).norm(dim=-1).pow(2).mean().sqrt())
        w_rms = math.degrees(float(tr.angular_velocity(t_long).norm(dim=-1).pow(2).mean().sqrt()))
        assert 0.9 * v_target < v_rms < 1.1 * v_target
        assert 0.9 * w_target < w_rms < 1.1 * w_target
        # bounded acceleration (finite differences against the analytic bound), no jumps
        ts = torch.arange(0, 10_000_000, 2000)
        p = tr.position(ts)
        dt = 2e-3
        acc = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt**2
        assert acc.norm(dim=-1).max() <= tr.max_acceleration() * 1.01
        # rotation: camera stays roughly level (pitch and roll limits) and R is orthonormal
        R = tr.rotation(ts[::50])
        torch.testing.assert_close(R.transpose(-1, -2) @ R, torch.eye(3, dtype=torch.float64).expand_as(R))
        down = R[:, :, 1]  # camera y axis in the world (world y = down)
        assert (down[:, 1] > math.cos(math.radians(55))).all()

    def test_feature_derivatives(self) -> None:
        tr = random_trajectory(4, LO, HI, "fast")
        ts = torch.arange(0, 2_000_000, 1000)
        p = tr.position(ts)
        v_fd = (p[2:] - p[:-2]) / 2e-3
        torch.testing.assert_close(v_fd, tr.velocity(ts)[1:-1], atol=1e-3, rtol=0)
        R = tr.rotation(ts)
        w_fd = so3_log(R[:-1].transpose(-1, -2) @ R[1:]) / 1e-3
        w_mid = 0.5 * (tr.angular_velocity(ts)[:-1] + tr.angular_velocity(ts)[1:])
        torch.testing.assert_close(w_fd, w_mid, atol=1e-4, rtol=0)
        torch.testing.assert_close(tr.pose(ts)[:, :3, 3], p)

    def test_feature_scalar_time_is_a_batch_row(self) -> None:
        # every accessor evaluates one sinusoid sum: a scalar time gives exactly that row of a batch
        tr = random_trajectory(5, LO, HI, "fast")
        ts = torch.tensor([0, 123_457, 2_000_001])
        accessors = ("position", "velocity", "acceleration", "rotvec", "rotation", "angular_velocity", "pose")
        for name in accessors:
            batch = getattr(tr, name)(ts)
            for i, t in enumerate(ts.tolist()):
                torch.testing.assert_close(getattr(tr, name)(t), batch[i], atol=0, rtol=0, msg=name)
        torch.testing.assert_close(tr.rotation(ts), tr.rot_base @ so3_exp(tr.rotvec(ts)), atol=0, rtol=0)
        torch.testing.assert_close(tr.position(ts), tr.pose(ts)[:, :3, 3], atol=0, rtol=0)

    def test_feature_deterministic(self) -> None:
        a, b = random_trajectory(9, LO, HI), random_trajectory(9, LO, HI)
        torch.testing.assert_close(a.pose(123_456), b.pose(123_456), atol=0, rtol=0)
        assert (random_trajectory(10, LO, HI).pose(0) - a.pose(0)).abs().max() > 1e-3
