from __future__ import annotations

import math

import pytest
import torch

from evo_toolkit.simulation.scene import Scene
from evo_toolkit.simulation.textures import GradientNoise
from evo_toolkit.utils.errors import ShapeError


def _box_scene() -> Scene:
    return Scene(
        room_min=torch.tensor([-5.0, -5.0, -5.0]),
        room_max=torch.tensor([5.0, 5.0, 5.0]),
        box_centers=torch.tensor([[0.0, 0.0, 3.0]]),
        box_rotations=torch.eye(3)[None],
        box_half_sizes=torch.tensor([[0.5, 0.5, 0.5]]),
        sphere_centers=torch.tensor([[2.0, 0.0, 0.0]]),
        sphere_radii=torch.tensor([0.5]),
        textures=[GradientNoise(i) for i in range(8)],
        free_min=torch.tensor([-1.0, -1.0, -1.0]),
        free_max=torch.tensor([1.0, 1.0, 1.0]),
        light_position=torch.tensor([0.0, -4.0, 0.0]),
    )


class TestScene:
    @pytest.mark.parametrize("kind", ["room", "corridor", "empty_room"])
    def test_smoke(self, kind: str) -> None:
        s = Scene.random(3, kind)  # type: ignore[arg-type]
        assert s.num_primitives == 6 + s.num_boxes + s.num_spheres == len(s.textures)
        assert (s.free_max > s.free_min).all()
        assert s.to_dict()["kind"] == kind
        if kind == "empty_room":
            assert s.num_boxes == 0 and s.num_spheres == 0
        else:
            assert s.num_boxes >= 6

    def test_cardinality(self, device: torch.device) -> None:
        s = Scene.random(0, "room")
        hit = s.intersect(torch.zeros(3, device=device), torch.randn(100, 3).to(device))
        assert hit.t.shape == (100,) and hit.primitive.shape == (100,)
        assert hit.uv.shape == (100, 2) and hit.normal.shape == (100, 3)
        assert hit.t.device == device

    def test_exception(self) -> None:
        with pytest.raises(ValueError, match="kind"):
            Scene.random(0, "forest")  # type: ignore[arg-type]
        s = _box_scene()
        with pytest.raises(ShapeError):
            s.intersect(torch.zeros(3), torch.zeros(4, 2))
        with pytest.raises(ValueError, match="textures"):
            Scene(**{**s.__dict__, "textures": s.textures[:3], "_device_cache": {}})

    def test_feature_analytic_hits(self) -> None:
        s = _box_scene()
        o = torch.zeros(3)
        dirs = torch.tensor(
            [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -2.0], [0.0, -1.0, 0.0]]
        )
        hit = s.intersect(o, dirs)
        # box front face at z = 2.5, sphere at x = 1.5, floor (y+ = plane 3) at 5, z- wall at t = 5/2
        torch.testing.assert_close(hit.t, torch.tensor([2.5, 1.5, 5.0, 2.5, 5.0]))
        assert hit.primitive.tolist() == [6, 7, 3, 4, 2]
        torch.testing.assert_close(hit.normal[0], torch.tensor([0.0, 0.0, -1.0]))
        torch.testing.assert_close(hit.normal[1], torch.tensor([-1.0, 0.0, 0.0]))
        torch.testing.assert_close(hit.normal[2], torch.tensor([0.0, -1.0, 0.0]))
        # uv of the floor are the world (x, z) coordinates of the hit point
        hit2 = s.intersect(torch.tensor([0.3, 0.0, -0.7]), torch.tensor([[0.0, 1.0, 0.0]]))
        torch.testing.assert_close(hit2.uv[0], torch.tensor([0.3, -0.7]))

    def test_feature_oriented_box(self) -> None:
        s = _box_scene()
        yaw = math.pi / 4
        R = torch.tensor([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]])
        s2 = Scene(**{**s.__dict__, "box_rotations": R[None], "_device_cache": {}})
        hit = s2.intersect(torch.zeros(3), torch.tensor([[0.0, 0.0, 1.0]]))
        # a cube rotated 45 deg about y shows its edge: nearest point at 3 - 0.5 * sqrt(2)
        torch.testing.assert_close(hit.t, torch.tensor([3.0 - 0.5 * math.sqrt(2)]), atol=1e-5, rtol=0)

    def test_feature_free_space_clear(self, rng: torch.Generator) -> None:
        for kind in ("room", "corridor"):
            s = Scene.random(7, kind)  # type: ignore[arg-type]
            pts = torch.rand(3000, 3, generator=rng) * (s.free_max - s.free_min) + s.free_min
            assert s.distance_to_objects(pts).min() >= 0.4 - 1e-4
            # from inside the free space every ray hits something at a positive distance
            d = torch.randn(2000, 3, generator=rng)
            hit = s.intersect(pts[:2000], d)
            assert (hit.primitive >= 0).all() and (hit.t > 0).all() and torch.isfinite(hit.t).all()

    def test_feature_deterministic(self) -> None:
        a, b = Scene.random(42, "room"), Scene.random(42, "room")
        torch.testing.assert_close(a.box_centers, b.box_centers)
        assert a.to_dict() == b.to_dict()
        assert Scene.random(43, "room").to_dict() != a.to_dict()

    def test_feature_charts_bound_uv(self, rng: torch.Generator) -> None:
        s = Scene.random(7, "room")
        rects, prims = s.chart_rects()
        assert rects.shape == (s.num_charts, 4) and prims.shape == (s.num_charts,)
        assert (rects[:, 2] > rects[:, 0]).all() and (rects[:, 3] > rects[:, 1]).all()
        pts = torch.rand(4000, 3, generator=rng) * (s.free_max - s.free_min) + s.free_min
        hit = s.intersect(pts, torch.randn(4000, 3, generator=rng))
        # every hit's uv lies in (at least) one chart of its primitive
        inside = (
            (hit.uv[:, None, 0] >= rects[None, :, 0].float() - 1e-4)
            & (hit.uv[:, None, 0] <= rects[None, :, 2].float() + 1e-4)
            & (hit.uv[:, None, 1] >= rects[None, :, 1].float() - 1e-4)
            & (hit.uv[:, None, 1] <= rects[None, :, 3].float() + 1e-4)
            & (prims[None, :] == hit.primitive[:, None])
        )
        assert inside.any(1).all()

    def test_feature_view_distance_is_lower_bound(self, rng: torch.Generator) -> None:
        s = Scene.random(8, "room")
        bound = s.primitive_view_distance()
        assert bound.shape == (s.num_primitives,) and (bound >= 0).all()
        pts = torch.rand(2000, 3, generator=rng) * (s.free_max - s.free_min) + s.free_min
        d = torch.randn(2000, 3, generator=rng)
        d = d / d.norm(dim=-1, keepdim=True)
        hit = s.intersect(pts, d)
        dist = hit.t
        assert (dist >= bound[hit.primitive].float() - 1e-5).all()
        corners = s.primitive_corners()
        assert corners.shape == (s.num_boxes + s.num_spheres, 8, 3)
