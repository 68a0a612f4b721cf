from __future__ import annotations

import math

import pytest
import torch

from evo_toolkit.geometry.flow import flow_from_depth_pose
from evo_toolkit.geometry.pinhole import PinholeCamera
from evo_toolkit.geometry.se3 import pose_from_rotation_translation, so3_exp
from evo_toolkit.utils.errors import ShapeError

CAM = PinholeCamera(40.0, 40.0, 24.0, 16.0, 32, 48)


def _pose(rotvec: list[float], t: list[float], dtype: torch.dtype = torch.float64) -> torch.Tensor:
    return pose_from_rotation_translation(
        so3_exp(torch.tensor(rotvec, dtype=dtype)), torch.tensor(t, dtype=dtype)
    )


class TestFlowFromDepthPose:
    def test_smoke(self, device: torch.device, dtype: torch.dtype) -> None:
        depth = torch.full((1, 32, 48), 2.0, device=device, dtype=dtype)
        flow, valid = flow_from_depth_pose(depth, torch.eye(4, device=device, dtype=dtype), CAM)
        assert flow.abs().max() < 1e-5
        assert valid.all()
        flow2, _ = flow_from_depth_pose(depth, torch.eye(4, dtype=dtype), CAM.as_vector(), depth1=depth)
        torch.testing.assert_close(flow, flow2.to(device))

    def test_cardinality(self) -> None:
        depth = torch.rand(3, 32, 48) + 1.0
        T = _pose([0.0, 0.01, 0.0], [0.01, 0.0, 0.0], torch.float32).expand(3, 4, 4)
        flow, valid = flow_from_depth_pose(depth, T, CAM.as_vector().expand(3, 4), depth1=depth)
        assert flow.shape == (3, 2, 32, 48) and valid.shape == (3, 32, 48) and valid.dtype == torch.bool

    def test_exception(self) -> None:
        depth = torch.ones(1, 32, 48)
        with pytest.raises(ShapeError):
            flow_from_depth_pose(depth[0], torch.eye(4), CAM)
        with pytest.raises(ValueError, match="batch"):
            flow_from_depth_pose(depth, torch.eye(4).expand(2, 4, 4), CAM)
        with pytest.raises(ValueError, match="camera is"):
            flow_from_depth_pose(torch.ones(1, 10, 10), torch.eye(4), CAM)
        with pytest.raises(ValueError, match="depth1"):
            flow_from_depth_pose(depth, torch.eye(4), CAM, depth1=torch.ones(1, 32, 47))

    def test_feature_pure_rotation_independent_of_depth(self, rng: torch.Generator) -> None:
        T = _pose([0.02, -0.03, 0.01], [0.0, 0.0, 0.0])
        d1 = torch.rand(1, 32, 48, generator=rng, dtype=torch.float64) * 5 + 0.5
        d2 = torch.rand(1, 32, 48, generator=rng, dtype=torch.float64) * 50 + 0.5
        f1, v1 = flow_from_depth_pose(d1, T, CAM)
        f2, _ = flow_from_depth_pose(d2, T, CAM)
        torch.testing.assert_close(f1, f2, atol=1e-9, rtol=0)
        # against the homography K R^T K^-1 (camera 1 rotated by R relative to camera 0)
        K = CAM.K.double()
        H = K @ T[:3, :3].T @ torch.linalg.inv(K)
        ys, xs = torch.meshgrid(
            torch.arange(32.0, dtype=torch.float64), torch.arange(48.0, dtype=torch.float64), indexing="ij"
        )
        p = torch.stack((xs, ys, torch.ones_like(xs)), -1) @ H.T
        expect = torch.stack((p[..., 0] / p[..., 2] - xs, p[..., 1] / p[..., 2] - ys))
        torch.testing.assert_close(f1[0], expect, atol=1e-9, rtol=0)
        assert v1.float().mean() > 0.5

    def test_feature_pure_translation_plane(self) -> None:
        z, tx = 4.0, 0.1
        depth = torch.full((1, 32, 48), z, dtype=torch.float64)
        # camera 1 moves +tx along x: points move -tx in camera 1 -> flow = -fx * tx / Z
        flow, valid = flow_from_depth_pose(depth, _pose([0, 0, 0], [tx, 0, 0]), CAM)
        torch.testing.assert_close(flow[0, 0], torch.full((32, 48), -CAM.fx * tx / z, dtype=torch.float64))
        torch.testing.assert_close(flow[0, 1], torch.zeros(32, 48, dtype=torch.float64))
        # the last column(s) leave the image
        shift = CAM.fx * tx / z  # 1 px
        assert not valid[0, :, 0].any() and valid[0, :, math.ceil(shift) + 1 :].all()

    def test_feature_forward_motion_expands(self) -> None:
        depth = torch.full((1, 32, 48), 2.0, dtype=torch.float64)
        flow, _ = flow_from_depth_pose(depth, _pose([0, 0, 0], [0, 0, 0.5]), CAM)
        # focus of expansion at the principal point; a pixel right of it moves right by x * tz / (Z - tz)
        x, y = 24 + 8, 16
        torch.testing.assert_close(flow[0, 0, y, x].item(), 8 * 0.5 / 1.5, atol=1e-9, rtol=0)
        assert abs(flow[0, :, 16, 24]).max() < 1e-12

    def test_feature_occlusion(self) -> None:
        # frame 0: background at 5 m; frame 1: an occluder at 1 m covers the right half of the view
        d0 = torch.full((1, 32, 48), 5.0, dtype=torch.float64)
        d1 = d0.clone()
        d1[..., 24:] = 1.0
        T = torch.eye(4, dtype=torch.float64)
        _, v_no = flow_from_depth_pose(d0, T, CAM)
        _, v_occ = flow_from_depth_pose(d0, T, CAM, depth1=d1)
        assert v_no.all()
        assert v_occ[..., :23].all() and not v_occ[..., 24:].any()
        # the occluder itself (frame-0 depth 1 m at the same place) stays visible
        _, v_fg = flow_from_depth_pose(d1, T, CAM, depth1=d1)
        assert v_fg.all()
        # invalid depth in frame 0 is invalid, zero flow
        d0[0, 3, 4] = float("nan")
        d0[0, 5, 6] = 0.0
        f, v = flow_from_depth_pose(d0, _pose([0, 0, 0], [0.1, 0, 0]), CAM)
        assert not v[0, 3, 4] and not v[0, 5, 6] and torch.isfinite(f).all()

    def test_feature_behind_camera(self) -> None:
        depth = torch.full((1, 32, 48), 1.0, dtype=torch.float64)
        _, v = flow_from_depth_pose(depth, _pose([0, 0, 0], [0, 0, 2.0]), CAM)
        assert not v.any()
