from __future__ import annotations

import pytest
import torch

from evo_toolkit.geometry.pinhole import PinholeCamera
from evo_toolkit.geometry.se3 import pose_from_rotation_translation, so3_exp
from evo_toolkit.simulation.lighting import LightingState
from evo_toolkit.simulation.render import render
from evo_toolkit.simulation.scene import Scene
from evo_toolkit.utils.errors import ShapeError

CAM = PinholeCamera.from_fov(24, 32, 90.0)


def _center_pose(scene: Scene, yaw: float = 0.0) -> torch.Tensor:
    c = ((scene.free_min + scene.free_max) / 2).double()
    return pose_from_rotation_translation(so3_exp(torch.tensor([0.0, yaw, 0.0], dtype=torch.float64)), c)


class TestRender:
    def test_smoke(self, device: torch.device) -> None:
        s = Scene.random(1, "room")
        out = render(s, CAM, _center_pose(s).to(device))
        assert set(out) == {"image", "depth", "points", "primitive"}
        assert out["image"].device.type == device.type
        assert out["image"].min() >= 0 and out["image"].max() <= 1
        out3 = render(s, CAM, _center_pose(s), supersample=3, antialias=False, chunk_rays=2500)
        assert out3["image"].shape == (24, 32)
        out3 = render(s, CAM, _center_pose(s), supersample=3, chunk_rays=2500, reference=True)
        assert out3["image"].shape == (24, 32)

    def test_cardinality(self) -> None:
        s = Scene.random(2, "corridor")
        out = render(s, PinholeCamera.from_fov(12, 20, 70.0), _center_pose(s))
        assert out["image"].shape == (12, 20) and out["image"].dtype == torch.float32
        assert out["depth"].shape == (12, 20) and out["points"].shape == (12, 20, 3)
        assert out["primitive"].dtype == torch.int64

    def test_exception(self) -> None:
        s = Scene.random(1, "empty_room")
        with pytest.raises(ShapeError):
            render(s, CAM, torch.eye(3))
        with pytest.raises(ValueError, match="supersample"):
            render(s, CAM, torch.eye(4, dtype=torch.float64), supersample=2)

    def test_feature_depth_vs_analytic_plane(self) -> None:
        s = Scene.random(5, "empty_room")
        T = _center_pose(s)
        out = render(s, CAM, T)
        # the camera looks along +z at the z+ wall: z-depth of every wall pixel = distance to the plane
        wall = out["primitive"] == 5
        assert wall.float().mean() > 0.2
        expect = float(s.room_max[2]) - float(T[2, 3])
        torch.testing.assert_close(
            out["depth"][wall], torch.full_like(out["depth"][wall], expect), atol=1e-4, rtol=0
        )
        # floor pixels (plane 3, y = room_max[1]): depth = fy * h / (v - cy)
        floor = out["primitive"] == 3
        v = torch.arange(24, dtype=torch.float32)[:, None].expand(24, 32)
        h = float(s.room_max[1]) - float(T[1, 3])
        depth_floor = CAM.fy * h / (v - CAM.cy)
        torch.testing.assert_close(out["depth"][floor], depth_floor[floor], atol=1e-3, rtol=1e-4)
        # world points back-project consistently: points lie on the hit planes
        torch.testing.assert_close(
            out["points"][wall][:, 2], torch.full((int(wall.sum()),), float(s.room_max[2]))
        )

    def test_feature_deterministic_and_lighting(self) -> None:
        s = Scene.random(9, "room")
        T = _center_pose(s, 0.7)
        a = render(s, CAM, T)
        b = render(Scene.random(9, "room"), CAM, T.clone())
        torch.testing.assert_close(a["image"], b["image"], atol=0, rtol=0)
        torch.testing.assert_close(a["depth"], b["depth"], atol=0, rtol=0)
        dark = render(s, CAM, T, LightingState(0, gain=0.5))
        torch.testing.assert_close(dark["image"], (a["image"] * 0.5), atol=1e-6, rtol=0)
        # the rendered image is textured and shaded, not flat
        assert a["image"].std() > 0.03

    def test_feature_supersample_keeps_depth(self) -> None:
        s = Scene.random(4, "room")
        T = _center_pose(s, 1.0)
        a = render(s, CAM, T)
        b = render(s, CAM, T, supersample=3)
        torch.testing.assert_close(a["depth"], b["depth"])
        # smoother but similar image
        assert (a["image"] - b["image"]).abs().mean() < 0.05
