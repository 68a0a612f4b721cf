from __future__ import annotations

import math

import pytest
import torch
from kornia.geometry.liegroup import Se3

from evo_toolkit.geometry.se3 import (
    SE3_ATOL,
    as_float64,
    check_se3,
    interpolate_pose,
    matrix_to_quaternion_wxyz,
    pose_from_translation_quaternion,
    pose_from_translation_rotvec,
    pose_inverse,
    pose_to_translation_quaternion,
    pose_to_translation_rotvec,
    quaternion_wxyz_to_matrix,
    relative_pose,
    rotation_angle,
    se3_exp,
    se3_log,
    so3_exp,
    so3_log,
    transform_points,
)
from evo_toolkit.utils.errors import ShapeError

F64 = torch.float64


def _random_xi(n: int, rng: torch.Generator, rot_scale: float = 1.0) -> torch.Tensor:
    xi = torch.randn(n, 6, generator=rng, dtype=F64)
    xi[:, 3:] *= rot_scale
    return xi


class TestSe3:
    def test_smoke(self) -> None:
        T = se3_exp(torch.zeros(6, dtype=F64))
        torch.testing.assert_close(T, torch.eye(4, dtype=F64))
        torch.testing.assert_close(se3_log(torch.eye(4, dtype=F64)), torch.zeros(6, dtype=F64))

    def test_cardinality(self, rng: torch.Generator) -> None:
        xi = _random_xi(6, rng).reshape(2, 3, 6)
        assert se3_exp(xi).shape == (2, 3, 4, 4)
        assert se3_log(se3_exp(xi)).shape == (2, 3, 6)
        assert so3_exp(xi[..., 3:]).shape == (2, 3, 3, 3)
        assert transform_points(se3_exp(xi[:, 0]), torch.zeros(2, 7, 3, dtype=F64)).shape == (2, 7, 3)

    def test_exception(self) -> None:
        with pytest.raises(ShapeError):
            se3_exp(torch.zeros(5))
        with pytest.raises(ShapeError):
            se3_log(torch.eye(3))
        with pytest.raises(ShapeError):
            pose_inverse(torch.eye(3))
        with pytest.raises(ShapeError):
            quaternion_wxyz_to_matrix(torch.zeros(3))

    def test_feature_round_trip_and_order(self, rng: torch.Generator) -> None:
        xi = _random_xi(64, rng, rot_scale=0.8)  # |omega| < pi with overwhelming probability
        keep = xi[:, 3:].norm(dim=-1) < math.pi - 1e-3
        xi = xi[keep]
        T = se3_exp(xi)
        torch.testing.assert_close(se3_log(T), xi, atol=1e-10, rtol=0)
        # same as kornia's Se3 (tangent order pinned: translation part first, rotation last)
        torch.testing.assert_close(T, Se3.exp(xi).matrix().detach())
        # pure translation: upsilon == t; pure rotation: omega == rotation vector
        v = torch.tensor([[0.1, -0.2, 0.3, 0.0, 0.0, 0.0]], dtype=F64)
        torch.testing.assert_close(se3_exp(v)[0, :3, 3], v[0, :3])
        w = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 0.5]], dtype=F64)
        Rz = torch.tensor(
            [[math.cos(0.5), -math.sin(0.5), 0], [math.sin(0.5), math.cos(0.5), 0], [0, 0, 1]], dtype=F64
        )
        torch.testing.assert_close(se3_exp(w)[0, :3, :3], Rz)
        # plain inputs do not carry kornia's Parameter graph
        assert not se3_exp(xi).requires_grad and not se3_log(T).requires_grad

    def test_feature_inverse_relative_transform(self, rng: torch.Generator) -> None:
        Ta = se3_exp(_random_xi(8, rng))
        Tb = se3_exp(_random_xi(8, rng))
        torch.testing.assert_close(pose_inverse(Ta) @ Ta, torch.eye(4, dtype=F64).expand(8, 4, 4))
        T_a_b = relative_pose(Ta, Tb)
        torch.testing.assert_close(Ta @ T_a_b, Tb)
        pts = torch.randn(8, 5, 3, generator=rng, dtype=F64)
        hom = torch.cat((pts, torch.ones(8, 5, 1, dtype=F64)), -1)
        torch.testing.assert_close(transform_points(Ta, pts), (hom @ Ta.transpose(-1, -2))[..., :3])

    def test_feature_quaternion(self, rng: torch.Generator) -> None:
        T = se3_exp(_random_xi(16, rng))
        t, q = pose_to_translation_quaternion(T)
        assert (q[:, 0] >= 0).all()
        torch.testing.assert_close(q.norm(dim=-1), torch.ones(16, dtype=F64))
        torch.testing.assert_close(pose_from_translation_quaternion(t, q), T)
        # 90 deg about z, wxyz
        q90 = torch.tensor([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)], dtype=F64)
        R = quaternion_wxyz_to_matrix(q90)
        torch.testing.assert_close(
            R @ torch.tensor([1.0, 0, 0], dtype=F64), torch.tensor([0.0, 1, 0], dtype=F64)
        )
        torch.testing.assert_close(matrix_to_quaternion_wxyz(R), q90)
        # half-turn keeps w >= 0 after canonicalisation
        q180 = matrix_to_quaternion_wxyz(quaternion_wxyz_to_matrix(torch.tensor([0.0, 1, 0, 0], dtype=F64)))
        assert q180[0] >= 0
        torch.testing.assert_close(q180.abs(), torch.tensor([0.0, 1, 0, 0], dtype=F64))

    def test_feature_rotvec(self, rng: torch.Generator) -> None:
        tr = torch.randn(10, 6, generator=rng, dtype=F64) * 0.5
        T = pose_from_translation_rotvec(tr)
        torch.testing.assert_close(pose_to_translation_rotvec(T), tr)
        torch.testing.assert_close(so3_log(so3_exp(tr[:, 3:])), tr[:, 3:])
        torch.testing.assert_close(rotation_angle(T), tr[:, 3:].norm(dim=-1))

    def test_feature_interpolate(self, rng: torch.Generator) -> None:
        T0 = se3_exp(_random_xi(4, rng, 0.5))
        T1 = se3_exp(_random_xi(4, rng, 0.5))
        torch.testing.assert_close(interpolate_pose(T0, T1, 0.0), T0)
        torch.testing.assert_close(interpolate_pose(T0, T1, 1.0), T1)
        mid = interpolate_pose(T0, T1, 0.5)
        torch.testing.assert_close(mid[:, :3, 3], 0.5 * (T0[:, :3, 3] + T1[:, :3, 3]))
        # equal geodesic distance to both ends (SLERP midpoint)
        d0 = rotation_angle(T0[:, :3, :3].transpose(-1, -2) @ mid[:, :3, :3])
        d1 = rotation_angle(mid[:, :3, :3].transpose(-1, -2) @ T1[:, :3, :3])
        torch.testing.assert_close(d0, d1)
        alphas = torch.tensor([0.0, 0.25, 1.0], dtype=F64)
        out = interpolate_pose(T0[0], T1[0], alphas)
        assert out.shape == (3, 4, 4)
        torch.testing.assert_close(out[2], T1[0])

    def test_interpolate_half_turn_and_plain_numbers(self) -> None:
        # rotation by pi about z: the log's special case; the midpoint is a quarter turn
        T0 = torch.eye(4, dtype=F64)
        Tp = torch.diag(torch.tensor([-1.0, -1.0, 1.0, 1.0], dtype=F64))
        Tp[:3, 3] = torch.tensor([2.0, -4.0, 6.0], dtype=F64)
        mid = interpolate_pose(T0, Tp, 0.5)
        assert float(rotation_angle(mid)) == pytest.approx(math.pi / 2, abs=1e-9)
        torch.testing.assert_close(mid[:3, 3], torch.tensor([1.0, -2.0, 3.0], dtype=F64))
        assert mid.dtype == F64

    @pytest.mark.parametrize("dt", [torch.float32, torch.float64])
    def test_rotation_angle_accurate_near_zero_and_pi(self, dt: torch.dtype) -> None:
        # arccos((tr R - 1) / 2) loses ~sqrt(eps) near 0 (3e-4 rad in float32); atan2 keeps full precision
        for angle in (1e-6, 1e-3, 1.0, math.pi - 1e-4):
            R = so3_exp(torch.tensor([0.0, 0.0, angle], dtype=F64)).to(dt)
            got = float(rotation_angle(R))
            assert got == pytest.approx(angle, rel=1e-5 if dt == F64 else 1e-3, abs=1e-12), (dt, angle)
        assert float(rotation_angle(torch.eye(3, dtype=dt))) == 0.0

    def test_inverse_and_relative_keep_float64(self, rng: torch.Generator) -> None:
        T = se3_exp(_random_xi(5, rng) * 1e3)  # large translations: float32 would lose mm
        torch.testing.assert_close(pose_inverse(T) @ T, torch.eye(4, dtype=F64).expand(5, 4, 4))
        assert relative_pose(T[:-1], T[1:]).dtype == F64

    @pytest.mark.grad
    def test_gradcheck(self, rng: torch.Generator) -> None:
        xi = (_random_xi(3, rng) * 0.5).requires_grad_(True)
        assert torch.autograd.gradcheck(se3_exp, (xi,), fast_mode=True)
        T = se3_exp(xi.detach()).requires_grad_(True)
        assert torch.autograd.gradcheck(se3_log, (T,), fast_mode=True)


class TestChecks:
    def test_as_float64(self) -> None:
        x = as_float64([[1, 2], [3, 4]], "x")
        assert x.dtype == F64 and x.tolist() == [[1.0, 2.0], [3.0, 4.0]]
        t = torch.ones(2, dtype=torch.float32, requires_grad=True)
        assert not as_float64(t, "t").requires_grad
        with pytest.raises(TypeError, match="b: expected a real-valued tensor"):
            as_float64(torch.ones(2, dtype=torch.bool), "b")
        with pytest.raises(TypeError, match="s: cannot convert"):
            as_float64("abc", "s")

    def test_check_se3(self, rng: torch.Generator) -> None:
        T = se3_exp(_random_xi(4, rng))
        check_se3(T, "T")
        bad = T.clone()
        bad[2, 0, 0] += 10 * SE3_ATOL
        with pytest.raises(ValueError, match=r"T\[2\]: not a valid SE\(3\) pose"):
            check_se3(bad, "T")
        nan = T.clone()
        nan[1, 0, 3] = float("nan")
        with pytest.raises(ValueError, match=r"T\[1\]: pose contains NaN"):
            check_se3(nan, "T")
        with pytest.raises(ShapeError):
            check_se3(torch.eye(3, dtype=F64), "T")
