from __future__ import annotations

import numpy as np
import pytest
import torch

from evo_toolkit.trajectory import integrate, relative_motions
from evo_toolkit.utils.errors import ShapeError
from trajectory.helpers import make_traj, random_poses


class TestIntegrate:
    def test_cardinality(self):
        M = torch.eye(4, dtype=torch.float64).repeat(7, 1, 1)
        t = integrate(M, timestamps_us=torch.arange(8) * 10)
        assert len(t) == 8
        assert len(integrate(M[:0], timestamps_us=torch.tensor([5]))) == 1

    def test_feature_matches_sequential_chain(self):
        rng = np.random.default_rng(0)
        P = random_poses(rng, 301)
        M = np.stack([np.linalg.inv(P[k]) @ P[k + 1] for k in range(300)])
        T0 = P[0]
        chain = [T0]
        for k in range(300):
            chain.append(chain[-1] @ M[k])
        out = integrate(torch.from_numpy(M), torch.from_numpy(T0), timestamps_us=np.arange(301) * 50_000)
        np.testing.assert_allclose(out.poses.numpy(), np.stack(chain), atol=1e-10)
        np.testing.assert_allclose(out.poses.numpy(), P, atol=1e-9)

    def test_roundtrip_relative_motions(self):
        traj = make_traj(random_poses(np.random.default_rng(1), 50))
        M = relative_motions(traj)
        assert M.shape == (49, 4, 4)
        again = integrate(M, traj.poses[0], timestamps_us=traj.timestamps_us)
        torch.testing.assert_close(again.poses, traj.poses, atol=1e-10, rtol=0)
        assert relative_motions(traj[:1]).shape == (0, 4, 4)

    def test_float32_input_computes_in_float64(self):
        M = torch.eye(4).repeat(3, 1, 1)
        M[:, 0, 3] = 0.1
        t = integrate(M, timestamps_us=torch.arange(4))
        assert t.poses.dtype == torch.float64
        assert float(t.positions[-1, 0]) == pytest.approx(3 * float(torch.tensor(0.1, dtype=torch.float32)))

    def test_exception(self):
        M = torch.eye(4, dtype=torch.float64).repeat(3, 1, 1)
        with pytest.raises(ShapeError, match=r"\(4,\)"):
            integrate(M, timestamps_us=torch.arange(3))
        with pytest.raises(ShapeError):
            integrate(M[:, :3], timestamps_us=torch.arange(4))
        bad = M.clone()
        bad[1, :3, :3] *= 3
        with pytest.raises(ValueError, match=r"T_prev_curr\[1\]"):
            integrate(bad, timestamps_us=torch.arange(4))

    def test_device(self, device):
        M = torch.eye(4, dtype=torch.float64).repeat(3, 1, 1).to(device)
        M[:, 2, 3] = 1.0
        t = integrate(M, timestamps_us=torch.arange(4))
        assert t.poses.device.type == device.type
        assert t.positions[-1].cpu().tolist() == [0.0, 0.0, 3.0]
