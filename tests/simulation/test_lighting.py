from __future__ import annotations

import pytest
import torch

from evo_toolkit.geometry.pinhole import PinholeCamera
from evo_toolkit.geometry.se3 import pose_from_rotation_translation, so3_exp
from evo_toolkit.simulation.lighting import LIGHTING_PRESETS, Lighting, LightingState, apply_sensor_noise
from evo_toolkit.simulation.render import render
from evo_toolkit.simulation.scene import Scene

CAM = PinholeCamera.from_fov(48, 64, 90.0)


def _view_window(scene: Scene) -> torch.Tensor:
    """A pose in the free space looking at the window's wall (plane 0/1: -x/+x, 4/5: -z/+z)."""
    assert scene.window is not None
    wall, u0, u1, _, _ = scene.window
    c = ((scene.free_min + scene.free_max) / 2).double()
    yaw = {0: -torch.pi / 2, 1: torch.pi / 2, 4: torch.pi, 5: 0.0}[wall]
    # move along the wall towards the window centre, inside the free space
    uc = (u0 + u1) / 2
    axis = 2 if wall in (0, 1) else 0
    c[axis] = min(max(uc, float(scene.free_min[axis])), float(scene.free_max[axis]))
    return pose_from_rotation_translation(so3_exp(torch.tensor([0.0, yaw, 0.0], dtype=torch.float64)), c)


class TestLighting:
    @pytest.mark.parametrize("preset", LIGHTING_PRESETS)
    def test_smoke(self, preset: str) -> None:
        light = Lighting(preset, seed=3, duration_s=2.0)  # type: ignore[arg-type]
        st = light.at(12345)
        assert isinstance(st, LightingState) and st.t_us == 12345 and st.gain > 0
        assert light.to_dict()["preset"] == preset

    def test_exception(self) -> None:
        with pytest.raises(ValueError, match="preset"):
            Lighting("disco")  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="duration"):
            Lighting("flicker", duration_s=0.0)

    def test_feature_documented_ranges(self) -> None:
        means = {p: [] for p in LIGHTING_PRESETS}
        for seed in (0, 1):
            s = Scene.random(seed, "room")
            T = _view_window(s)
            for p in LIGHTING_PRESETS:
                img = render(s, CAM, T, Lighting(p, seed=seed, duration_s=10.0).at(0))["image"]  # type: ignore[arg-type]
                means[p].append(float(img.mean()))
                if p == "hdr":
                    ratio = torch.quantile(img, 0.995) / torch.quantile(img, 0.05).clamp_min(1e-6)
                    assert ratio > 30, ratio
                    assert float((img < 0.12).float().mean()) > 0.6
        ranges = {"bright": (0.15, 0.5), "dim": (0.04, 0.125), "low_light": (0.007, 0.025)}
        for p, (lo, hi) in ranges.items():
            for m in means[p]:
                assert lo <= m <= hi, (p, m)

    def test_feature_flicker(self) -> None:
        light = Lighting("flicker", seed=5, duration_s=4.0)
        assert 0.3 * 4e6 <= light.switch_us < 0.7 * 4e6
        before = [light.gain_factor(t) for t in range(0, light.switch_us, 997)]
        after = [light.gain_factor(t) for t in range(light.switch_us, int(4e6), 997)]
        assert 0.69 <= min(before) and max(before) <= 1.31 and max(before) - min(before) > 0.4
        assert max(after) <= 1.31 * light.switch_factor + 1e-9
        # periodic: the gain repeats after one period (before the switch)
        period_us = 1e6 / light.flicker_hz
        t = 1000
        assert abs(light.gain_factor(t) - light.gain_factor(int(t + 10 * period_us))) < 0.01
        assert Lighting("bright").gain_factor(123) == 1.0

    def test_feature_noise_coherent_and_deterministic(self) -> None:
        img = torch.full((40, 50), 0.03)
        light = Lighting("low_light", seed=2)
        a = apply_sensor_noise(img, light.at(10_000))
        torch.testing.assert_close(a, apply_sensor_noise(img, light.at(10_000)), atol=0, rtol=0)
        expected_std = (0.002**2 + 4e-4 * 0.03) ** 0.5
        assert 0.8 * expected_std < float((a - img).std()) < 1.2 * expected_std
        # 1 ms apart (tau = 5 ms) the noise is strongly correlated; 50 ms apart it is not
        b = apply_sensor_noise(img, light.at(11_000)) - img
        c = apply_sensor_noise(img, light.at(60_000)) - img
        a0 = a - img
        corr = lambda x, y: float((x * y).mean() / (x.std() * y.std()))  # noqa: E731
        assert corr(a0, b) > 0.8 and abs(corr(a0, c)) < 0.15
        assert torch.equal(apply_sensor_noise(img, Lighting("bright").at(0)), img)
