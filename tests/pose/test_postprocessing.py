from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from evo_toolkit.geometry.frames import ned_to_cam
from evo_toolkit.pose import (
    POSE_STD,
    denormalize_motion,
    matrix_to_motion,
    motion_to_matrix,
    normalize_motion,
    postprocess_pose,
    scale_translation,
)
from evo_toolkit.utils.errors import ShapeError


def _ned_pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3) * 0.7).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 3.0
    return T


class TestMotionToMatrix:
    def test_forward_translation_is_plus_z(self) -> None:
        T = motion_to_matrix(torch.tensor([[0.5, 0.0, 0.0, 0.0, 0.0, 0.0]], dtype=torch.float64))
        expected = torch.eye(4, dtype=torch.float64)
        expected[2, 3] = 0.5
        torch.testing.assert_close(T[0], expected)

    @pytest.mark.parametrize(("ned_axis", "cam_axis"), [(0, 2), (1, 0), (2, 1)])
    def test_axes(self, ned_axis: int, cam_axis: int) -> None:
        # NED forward/right/down = camera z/x/y.
        m = torch.zeros(1, 6, dtype=torch.float64)
        m[0, ned_axis] = 1.0
        t = motion_to_matrix(m)[0, :3, 3]
        assert t.tolist() == [1.0 if i == cam_axis else 0.0 for i in range(3)]

    def test_yaw_right(self) -> None:
        # NED yaw +theta about z (down) turns forward towards right; in the camera frame that is a
        # rotation about +y (down) by theta, which maps the optical axis z to (sin, 0, cos).
        theta = 0.3
        T = motion_to_matrix(torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, theta]], dtype=torch.float64))[0]
        c, s = math.cos(theta), math.sin(theta)
        R = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=torch.float64)
        torch.testing.assert_close(T[:3, :3], R)
        torch.testing.assert_close(
            T[:3, :3] @ torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64),
            torch.tensor([s, 0.0, c], dtype=torch.float64),
        )

    def test_consistent_with_dataset_convention(self) -> None:
        # TartanVO's target: SE2se(inv(T_i) T_j) of NED poses. Our samples: T_prev_curr =
        # inv(T_world_cam_i) @ T_world_cam_j of poses converted once with ned_to_cam.
        rng = np.random.default_rng(3)
        for _ in range(5):
            Ti, Tj = _ned_pose(rng), _ned_pose(rng)
            M = np.linalg.inv(Ti) @ Tj
            motion = np.concatenate((M[:3, 3], Rotation.from_matrix(M[:3, :3]).as_rotvec()))
            T_prev_curr = motion_to_matrix(torch.tensor(motion[None]))
            Ti_c, Tj_c = ned_to_cam(torch.tensor(Ti)), ned_to_cam(torch.tensor(Tj))
            torch.testing.assert_close(T_prev_curr[0], torch.linalg.inv(Ti_c) @ Tj_c)

    def test_rotation_vs_scipy(self, rng: torch.Generator) -> None:
        m = torch.randn(8, 6, generator=rng, dtype=torch.float64)
        T = motion_to_matrix(m)
        R_ned = Rotation.from_rotvec(m[:, 3:].numpy()).as_matrix()
        C = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        np.testing.assert_allclose(T[:, :3, :3].numpy(), C.T @ R_ned @ C, atol=1e-12)
        np.testing.assert_allclose(T[:, :3, 3].numpy(), (C.T @ m[:, :3].numpy().T).T, atol=1e-12)
        np.testing.assert_array_equal(T[:, 3].numpy(), np.tile([0.0, 0.0, 0.0, 1.0], (8, 1)))

    def test_round_trip(self, rng: torch.Generator, dtype: torch.dtype) -> None:
        m = torch.randn(16, 6, generator=rng).to(dtype)
        m[:, 3:] *= 0.5  # angles below pi, where the rotation vector is unique
        tol = {"atol": 1e-5, "rtol": 1e-5} if dtype == torch.float32 else {"atol": 1e-10, "rtol": 1e-10}
        torch.testing.assert_close(matrix_to_motion(motion_to_matrix(m)), m, **tol)
        assert motion_to_matrix(m).dtype == dtype

    def test_identity(self) -> None:
        T = motion_to_matrix(torch.zeros(2, 6))
        torch.testing.assert_close(T, torch.eye(4).expand(2, 4, 4))
        torch.testing.assert_close(matrix_to_motion(torch.eye(4).expand(3, 4, 4)), torch.zeros(3, 6))

    def test_exception(self) -> None:
        with pytest.raises(ShapeError, match="motion"):
            motion_to_matrix(torch.zeros(2, 7))
        with pytest.raises(ShapeError, match="T_prev_curr"):
            matrix_to_motion(torch.zeros(2, 3, 4))

    def test_gradcheck(self, rng: torch.Generator) -> None:
        m = torch.randn(3, 6, generator=rng, dtype=torch.float64).requires_grad_()
        assert torch.autograd.gradcheck(motion_to_matrix, (m,), fast_mode=True)

    def test_device(self, device: torch.device) -> None:
        assert motion_to_matrix(torch.zeros(1, 6, device=device)).device.type == device.type


class TestPostprocess:
    def test_pose_std(self) -> None:
        raw = torch.ones(2, 6)
        expected = torch.tensor(POSE_STD).expand(2, 6)
        torch.testing.assert_close(postprocess_pose(raw), expected)
        torch.testing.assert_close(denormalize_motion(raw), expected)
        torch.testing.assert_close(normalize_motion(expected), raw)

    def test_scale(self, dtype: torch.dtype) -> None:
        raw = torch.tensor([[3.0, 0.0, 4.0, 1.0, 2.0, 3.0], [0.0, -2.0, 0.0, 0.0, 0.0, 1.0]], dtype=dtype)
        out = postprocess_pose(raw, scale=torch.tensor([10.0, 0.5], dtype=dtype))
        torch.testing.assert_close(out[0, :3], torch.tensor([6.0, 0.0, 8.0], dtype=dtype))
        torch.testing.assert_close(out[1, :3], torch.tensor([0.0, -0.5, 0.0], dtype=dtype))
        torch.testing.assert_close(out[:, 3:], raw[:, 3:] * 0.013)
        assert out.dtype == dtype

    def test_scale_translation_properties(self, rng: torch.Generator) -> None:
        m = torch.randn(5, 6, generator=rng)
        out = scale_translation(m, 2.5)
        torch.testing.assert_close(torch.linalg.vector_norm(out[:, :3], dim=1), torch.full((5,), 2.5))
        cos = torch.nn.functional.cosine_similarity(out[:, :3], m[:, :3], dim=1)
        torch.testing.assert_close(cos, torch.ones(5))
        assert torch.equal(out[:, 3:], m[:, 3:])

    def test_zero_translation_stays_finite(self) -> None:
        out = scale_translation(torch.zeros(1, 6), 1.0)
        assert torch.equal(out, torch.zeros(1, 6))

    def test_exception(self) -> None:
        with pytest.raises(ShapeError, match="scale"):
            scale_translation(torch.zeros(2, 6), torch.ones(3))
        with pytest.raises(ShapeError, match="pose_std"):
            postprocess_pose(torch.zeros(2, 6), pose_std=(1.0, 2.0))
        with pytest.raises(ShapeError, match="raw"):
            postprocess_pose(torch.zeros(2, 5))
