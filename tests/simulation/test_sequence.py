from __future__ import annotations

import json

import pytest
import torch

from evo_toolkit.geometry.warp import backward_warp
from evo_toolkit.simulation.sequence import (
    RESOLUTION_PRESETS,
    SequenceRenderer,
    SequenceSpec,
    resolution_preset,
    subseed,
)


def _spec(**kw: object) -> SequenceSpec:
    base = {"name": "seq", "seed": 7, "height": 24, "width": 32, "duration_s": 0.1, "speed": "fast",
            "gt_rate_hz": 20.0}
    base.update(kw)
    return SequenceSpec(**base)  # type: ignore[arg-type]


class TestSequenceSpec:
    def test_smoke(self) -> None:
        spec = _spec()
        d = spec.to_dict()
        assert json.loads(json.dumps(d)) == d
        assert SequenceSpec.from_dict(d) == spec
        assert SequenceSpec("a", 1, duration_s=2.0).height == 480
        # default ground-truth rate: DSEC's 10 Hz (100 ms flow windows)
        assert SequenceSpec("a", 1, duration_s=2.0).gt_rate_hz == 10.0
        s2 = SequenceSpec.with_resolution("160x120", name="x", seed=0, duration_s=1.0)
        assert (s2.height, s2.width) == (120, 160)
        assert resolution_preset("640x480") == (480, 640) and "320x240" in RESOLUTION_PRESETS
        assert subseed(1, "a") == subseed(1, "a") != subseed(1, "b")

    def test_exception(self) -> None:
        with pytest.raises(TypeError):
            SequenceSpec("a", 1)  # type: ignore[call-arg]  # duration_s is required
        for bad in (
            {"speed": "warp"},
            {"lighting": "disco"},
            {"scene": "forest"},
            {"duration_s": 0.0},
            {"fov_deg": 180.0},
            {"gt_rate_hz": 2000.0},
            {"name": "a/b"},
            {"height": 0},
        ):
            with pytest.raises(ValueError):
                _spec(**bad)
        with pytest.raises(ValueError, match="unknown keys"):
            SequenceSpec.from_dict({**_spec().to_dict(), "colour": 1})
        with pytest.raises(ValueError, match="preset"):
            resolution_preset("1x1")


class TestSequenceRenderer:
    def test_cardinality(self) -> None:
        r = SequenceRenderer(_spec())
        assert r.render_timestamps_us.tolist() == list(range(0, 100_001, 1000))
        assert r.gt_timestamps_us.tolist() == [0, 50_000, 100_000] and len(r) == 3
        assert r.camera.as_vector().tolist() == [16.0, 16.0, 16.0, 12.0]
        assert r.render_image(500).shape == (24, 32)
        assert r.render_images(torch.tensor([0, 1000])).shape == (2, 24, 32)
        assert r.pose(0).shape == (4, 4) and r.pose(0).dtype == torch.float64
        gt = r.ground_truth(0)
        assert gt["image"].shape == gt["depth"].shape == gt["flow_valid"].shape == (24, 32)
        assert gt["flow"].shape == (2, 24, 32) and gt["flow"].dtype == torch.float32
        assert gt["intrinsics"].shape == (4,) and gt["timestamp_us"] == 0
        last = r.ground_truth(2)
        assert not last["flow_valid"].any() and (last["flow"] == 0).all()
        assert r.frame(1).dtype == torch.uint8
        assert json.dumps(r.metadata())
        with pytest.raises(IndexError):
            r.ground_truth(3)

    def test_feature_deterministic(self) -> None:
        a, b = SequenceRenderer(_spec()), SequenceRenderer(_spec())
        torch.testing.assert_close(a.render_image(12_000), b.render_image(12_000), atol=0, rtol=0)
        torch.testing.assert_close(a.pose(12_000), b.pose(12_000), atol=0, rtol=0)
        c = SequenceRenderer(_spec(seed=8))
        assert (c.render_image(12_000) - a.render_image(12_000)).abs().max() > 0.05

    def test_feature_flow_warps_next_frame(self) -> None:
        r = SequenceRenderer(_spec(height=48, width=64, speed="slow", duration_s=0.05))
        g0, g1 = r.ground_truth(0), r.ground_truth(1)
        v = g0["flow_valid"]
        assert v.float().mean() > 0.5
        assert g0["flow"][:, v].norm(dim=0).mean() > 0.3  # the camera really moves
        warped = backward_warp(g1["image"][None, None], g0["flow"][None])[0, 0]
        err = (warped - g0["image"])[v].abs().mean()
        no_warp = (g1["image"] - g0["image"])[v].abs().mean()
        assert err < 0.03 and err < 0.5 * no_warp  # residual: texture aliasing at 64x48, depth edges
        assert (warped - g0["image"])[v].abs().median() < 0.01
        # geometric check: warping frame 1's world points by the flow gives frame 0's world points
        p0 = r._render(0)["points"]
        p1 = r._render(50_000)["points"].permute(2, 0, 1)[None]
        dist = (backward_warp(p1, g0["flow"][None])[0].permute(1, 2, 0) - p0).norm(dim=-1)[v]
        assert dist.median() < 5e-3 and (dist < 0.01).float().mean() > 0.8
        # pose bookkeeping: T_world_cam of the ground truth is the trajectory pose at its timestamp
        torch.testing.assert_close(g1["T_world_cam"], r.pose(g1["timestamp_us"]))

    def test_feature_texture_modes(self) -> None:
        spec = _spec(duration_s=0.01)
        auto = SequenceRenderer(spec)
        assert not auto.bake_textures  # 11 tiny frames: baking would not pay for itself
        long = SequenceRenderer(_spec(duration_s=60.0))
        assert long.bake_textures
        ana = SequenceRenderer(spec, textures="analytic").render_image(3000)
        ref = SequenceRenderer(spec, reference=True).render_image(3000)
        torch.testing.assert_close(ana, ref, atol=1e-4, rtol=0)
        baked = SequenceRenderer(spec, textures="baked").render_image(3000)
        assert (baked - ref).abs().mean() < 0.01
        again = SequenceRenderer(spec, textures="baked").render_image(3000)
        torch.testing.assert_close(baked, again, atol=0, rtol=0)  # the bake is deterministic
        with pytest.raises(ValueError, match="textures"):
            SequenceRenderer(spec, textures="fancy")  # type: ignore[arg-type]
