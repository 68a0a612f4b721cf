from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from evo.core import geometry as evo_geometry
from evo.core.trajectory import PoseTrajectory3D

from evo_toolkit.trajectory import AlignmentError, align_trajectory, umeyama_alignment
from evo_toolkit.utils.errors import ShapeError
from trajectory.helpers import make_traj, noisy_copy, random_poses, sim3_copy


class TestUmeyama:
    @pytest.mark.parametrize("with_scale", [False, True])
    def test_evo_agreement(self, with_scale):
        rng = np.random.default_rng(0)
        x = rng.normal(size=(50, 3))
        y = 1.7 * x @ np.linalg.qr(rng.normal(size=(3, 3)))[0].T + 0.1 * rng.normal(size=(50, 3))
        R, t, s = umeyama_alignment(x, y, with_scale)
        r_e, t_e, s_e = evo_geometry.umeyama_alignment(x.T, y.T, with_scale)
        np.testing.assert_allclose(R.numpy(), r_e, atol=1e-12)
        np.testing.assert_allclose(t.numpy(), t_e, atol=1e-12)
        assert s == pytest.approx(s_e, abs=1e-12)
        assert float(torch.linalg.det(R)) == pytest.approx(1.0)

    def test_feature_exact_recovery(self):
        rng = np.random.default_rng(1)
        x = rng.normal(size=(10, 3))
        Rt = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        Rt *= np.sign(np.linalg.det(Rt))
        y = 0.4 * x @ Rt.T + np.array([1.0, 2.0, 3.0])
        R, t, s = umeyama_alignment(torch.from_numpy(x), torch.from_numpy(y), with_scale=True)
        np.testing.assert_allclose(R.numpy(), Rt, atol=1e-12)
        assert s == pytest.approx(0.4, abs=1e-12)

    def test_exception(self):
        with pytest.raises(ShapeError):
            umeyama_alignment(np.zeros((5, 3)), np.zeros((4, 3)))
        with pytest.raises(ShapeError):
            umeyama_alignment(np.zeros((5, 2)), np.zeros((5, 2)))
        with pytest.raises(AlignmentError, match="at least 2"):
            umeyama_alignment(np.zeros((1, 3)), np.zeros((1, 3)))
        with pytest.raises(AlignmentError, match="degenerate"):
            umeyama_alignment(np.zeros((5, 3)), np.ones((5, 3)))


class TestAlignTrajectory:
    @pytest.mark.parametrize("mode", ["se3", "sim3", "scale", "origin", "none"])
    def test_evo_agreement_and_no_mutation(self, mode):
        rng = np.random.default_rng(2)
        Q = random_poses(rng, 40)
        P, _ = sim3_copy(rng, noisy_copy(rng, Q), scale=1.3)
        est, ref = make_traj(P), make_traj(Q)
        before = est.poses.clone()
        out, tf = align_trajectory(est, ref, mode)
        assert torch.equal(est.poses, before)
        e = PoseTrajectory3D(poses_se3=list(P), timestamps=np.arange(40.0))
        r = PoseTrajectory3D(poses_se3=list(Q), timestamps=np.arange(40.0))
        e = copy.deepcopy(e)
        if mode == "se3":
            e.align(r)
        elif mode == "sim3":
            e.align(r, correct_scale=True)
        elif mode == "scale":
            e.align(r, correct_only_scale=True)
        elif mode == "origin":
            e.align_origin(r)
        np.testing.assert_allclose(out.poses.numpy(), np.stack(e.poses_se3), atol=1e-10)
        M = tf.matrix()
        np.testing.assert_allclose((M[:3, :3] @ est.positions.T).T + M[:3, 3], out.positions, atol=1e-10)

    def test_exception(self):
        t = make_traj(random_poses(np.random.default_rng(3), 10))
        with pytest.raises(AlignmentError, match="same length"):
            align_trajectory(t, t[:5], "se3")
        with pytest.raises(ValueError, match="mode"):
            align_trajectory(t, t, "bogus")  # type: ignore[arg-type]
        with pytest.raises(AlignmentError, match="align_first_n"):
            align_trajectory(t, t, "se3", align_first_n=1)
