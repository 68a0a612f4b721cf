from __future__ import annotations

import math

import pytest
import torch

from evo_toolkit.geometry.pinhole import (
    PinholeCamera,
    backproject_depth,
    intrinsics_to_matrix,
    pixel_grid,
    project_points,
)
from evo_toolkit.utils.errors import ShapeError


class TestPinholeCamera:
    def test_smoke(self) -> None:
        cam = PinholeCamera.from_fov(480, 640, 90.0)
        assert cam.as_vector().tolist() == [320.0, 320.0, 320.0, 240.0]
        assert cam.K.shape == (3, 3)
        assert cam.K[0, 0] == 320.0 and cam.K[1, 2] == 240.0 and cam.K[2, 2] == 1.0
        centered = PinholeCamera.from_fov(480, 640, 90.0, principal_point="centered")
        assert (centered.cx, centered.cy) == (319.5, 239.5)
        assert math.isclose(centered.hfov_deg, 90.0, abs_tol=1e-9)

    def test_cardinality(self, device: torch.device, dtype: torch.dtype) -> None:
        cam = PinholeCamera(40.0, 42.0, 23.0, 15.5, 32, 48)
        assert cam.pixel_grid(device=device, dtype=dtype).shape == (32, 48, 2)
        depth = torch.rand(2, 3, 32, 48, device=device, dtype=dtype) + 0.5
        pts = cam.backproject(depth)
        assert pts.shape == (2, 3, 32, 48, 3)
        assert cam.project(pts).shape == (2, 3, 32, 48, 2)
        assert cam.ray_directions().shape == (32, 48, 3)

    def test_exception(self) -> None:
        with pytest.raises(ValueError, match="fov_deg"):
            PinholeCamera.from_fov(10, 10, 180.0)
        with pytest.raises(ValueError, match="fx"):
            PinholeCamera(-1.0, 1.0, 0.0, 0.0, 4, 4)
        with pytest.raises(ValueError, match="height"):
            PinholeCamera(1.0, 1.0, 0.0, 0.0, 0, 4)
        cam = PinholeCamera(1.0, 1.0, 0.0, 0.0, 4, 5)
        with pytest.raises(ValueError, match="depth is"):
            cam.backproject(torch.ones(4, 4))
        with pytest.raises(ShapeError):
            cam.project(torch.ones(4, 2))
        with pytest.raises(ShapeError):
            project_points(torch.ones(4, 3), torch.ones(3))

    def test_feature_round_trip(self, device: torch.device, dtype: torch.dtype, rng: torch.Generator) -> None:
        cam = PinholeCamera(40.0, 42.0, 23.0, 15.5, 32, 48)
        depth = (torch.rand(32, 48, generator=rng) * 5 + 0.2).to(device=device, dtype=dtype)
        pts = cam.backproject(depth)
        uv = cam.project(pts)
        grid = pixel_grid(32, 48, device=device, dtype=dtype)
        tol = 1e-4 if dtype == torch.float32 else 1e-10
        torch.testing.assert_close(uv, grid, atol=tol, rtol=0)
        torch.testing.assert_close(pts[..., 2], depth)
        # K @ P / Z gives the same projection
        K = intrinsics_to_matrix(cam.as_vector(dtype=dtype, device=device))
        hom = pts @ K.T
        torch.testing.assert_close(hom[..., :2] / hom[..., 2:], uv, atol=tol, rtol=0)

    def test_feature_batched_intrinsics(self) -> None:
        k = torch.tensor([[10.0, 10.0, 2.0, 2.0], [20.0, 20.0, 1.0, 1.0]])
        depth = torch.full((2, 4, 5), 2.0)
        pts = backproject_depth(depth, k)
        # pixel (x=3, y=2) of sample 1: X = (3 - 1) / 20 * 2
        assert math.isclose(pts[1, 2, 3, 0].item(), 0.2, rel_tol=1e-6)
        assert math.isclose(pts[0, 2, 3, 0].item(), 0.2, rel_tol=1e-6)
        uv = project_points(pts, k[:, None, None, :])
        torch.testing.assert_close(uv, pixel_grid(4, 5).expand(2, 4, 5, 2))

    def test_feature_scaled(self) -> None:
        cam = PinholeCamera.from_fov(480, 640, 90.0, principal_point="centered")
        half = cam.scaled(0.5)
        assert (half.height, half.width) == (240, 320)
        assert math.isclose(half.fx, 160.0)
        # the exact centre stays the exact centre under the pixel-area convention
        assert (half.cx, half.cy) == (159.5, 119.5)
        # a 3-D point projects to the same continuous image position (edges aligned)
        p = torch.tensor([0.3, -0.2, 2.0], dtype=torch.float64)
        uv = cam.project(p)
        uv_half = half.project(p)
        torch.testing.assert_close((uv_half + 0.5) / 0.5 - 0.5, uv)

    def test_from_vector(self) -> None:
        cam = PinholeCamera.from_vector(torch.tensor([1.0, 2.0, 3.0, 4.0]), 5, 6)
        d = cam.to_dict()
        assert d == {"fx": 1.0, "fy": 2.0, "cx": 3.0, "cy": 4.0, "height": 5, "width": 6}
        assert list(d) == ["fx", "fy", "cx", "cy", "height", "width"]  # the JSON key order
        assert [type(v) for v in d.values()] == [float] * 4 + [int] * 2
        with pytest.raises(ValueError):
            PinholeCamera.from_vector([1.0, 2.0], 5, 6)
