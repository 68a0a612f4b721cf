from __future__ import annotations

import pytest
import torch

from evo_toolkit.geometry.pinhole import PinholeCamera
from evo_toolkit.geometry.se3 import pose_from_rotation_translation, so3_exp
from evo_toolkit.simulation.lighting import LightingState
from evo_toolkit.simulation.render import render
from evo_toolkit.simulation.scene import Scene
from evo_toolkit.simulation.textures import random_texture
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


def _views(scene: Scene, n: int, seed: int = 0) -> list[torch.Tensor]:
    """Random camera poses inside the free space (random yaw/pitch/roll)."""
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(n):
        u = torch.rand(3, generator=g, dtype=torch.float64)
        c = scene.free_min.double() + u * (scene.free_max - scene.free_min).double()
        spread = torch.tensor([0.3, 3.0, 0.2], dtype=torch.float64)
        rot = so3_exp(torch.randn(3, generator=g, dtype=torch.float64) * spread)
        out.append(pose_from_rotation_translation(rot, c))
    return out


class TestRenderFastPath:
    @pytest.mark.parametrize("kind", ["room", "corridor"])
    def test_module_geometry_equals_reference(self, kind: str) -> None:
        s = Scene.random(12, kind)  # type: ignore[arg-type]
        cam = PinholeCamera.from_fov(18, 24, 90.0)
        for T in _views(s, 3):
            for k, chunk in ((1, 1 << 17), (3, 700)):
                ref = render(s, cam, T, supersample=k, chunk_rays=chunk, reference=True)
                fast = render(s, cam, T, supersample=k, chunk_rays=chunk)
                assert (ref["primitive"] == fast["primitive"]).float().mean() > 0.999
                same = ref["primitive"] == fast["primitive"]
                torch.testing.assert_close(fast["depth"][same], ref["depth"][same], atol=1e-5, rtol=1e-5)
                torch.testing.assert_close(fast["points"][same], ref["points"][same], atol=1e-4, rtol=1e-5)
                # per-ray textures: the same image up to float rounding
                torch.testing.assert_close(fast["image"], ref["image"], atol=1e-4, rtol=0)

    def test_feature_box_culling(self) -> None:
        # a box right in front of the camera, one behind it: culling must neither drop nor add hits
        s = Scene(
            room_min=torch.tensor([-5.0, -5.0, -5.0]),
            room_max=torch.tensor([5.0, 5.0, 5.0]),
            box_centers=torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, -2.0], [0.05, 0.05, 0.05]]),
            box_rotations=torch.eye(3)[None].repeat(3, 1, 1),
            box_half_sizes=torch.tensor([[0.3, 0.2, 0.1], [0.5, 0.5, 0.5], [0.03, 0.03, 0.2]]),
            sphere_centers=torch.tensor([[0.0, -1.0, 3.0]]),
            sphere_radii=torch.tensor([0.4]),
            textures=[random_texture(i) for i in range(10)],
            free_min=torch.tensor([-1.0, -1.0, -1.0]),
            free_max=torch.tensor([1.0, 1.0, 1.0]),
            light_position=torch.tensor([0.0, -4.0, 0.0]),
        )
        T = torch.eye(4, dtype=torch.float64)
        ref = render(s, CAM, T, reference=True)
        fast = render(s, CAM, T)
        assert (ref["primitive"] == fast["primitive"]).all()
        assert (fast["primitive"] == 6).any() and (fast["primitive"] == 8).any()  # box straddling z = 0
        assert not (fast["primitive"] == 7).any()
        # the front face of box 0 is at z = 0.9
        torch.testing.assert_close(fast["depth"][fast["primitive"] == 6].min(), torch.tensor(0.9))
        torch.testing.assert_close(fast["depth"], ref["depth"], atol=1e-5, rtol=1e-5)

    def test_feature_baked_within_tolerance(self) -> None:
        # the documented tolerance of the baked atlas against per-ray textures
        s = Scene.random(3, "room")
        cam = PinholeCamera.from_fov(48, 64, 90.0)
        errs = []
        for T in _views(s, 4, seed=1):
            ana = render(s, cam, T)
            baked = render(s, cam, T, bake_textures=True)
            torch.testing.assert_close(baked["depth"], ana["depth"], atol=0, rtol=0)
            errs.append((baked["image"] - ana["image"]).abs().flatten())
        err = torch.cat(errs)
        assert err.mean() < 0.01 and err.quantile(0.99) < 0.05
        assert err.max() > 0  # really a different texture path

    def test_feature_custom_texture_falls_back(self) -> None:
        class Ramp:
            def __call__(self, uv: torch.Tensor, footprint: torch.Tensor | None = None) -> torch.Tensor:
                return (uv[:, 0] * 0.1).remainder(1.0)

            def to_dict(self) -> dict[str, object]:
                return {"kind": "ramp"}

        base = Scene.random(5, "empty_room")
        s = Scene(**{**base.__dict__, "textures": [Ramp()] * 6, "_device_cache": {}})
        T = _center_pose(s)
        torch.testing.assert_close(
            render(s, CAM, T, bake_textures=True)["image"], render(s, CAM, T, reference=True)["image"]
        )

    @pytest.mark.slow
    def test_feature_baked_within_tolerance_full_size(self) -> None:
        s = Scene.random(11, "room")
        cam = PinholeCamera.from_fov(120, 160, 90.0)
        err = torch.cat(
            [
                (render(s, cam, T, bake_textures=True)["image"] - render(s, cam, T, reference=True)["image"])
                .abs()
                .flatten()
                for T in _views(s, 3, seed=2)
            ]
        )
        assert err.mean() < 0.01 and err.quantile(0.99) < 0.05
