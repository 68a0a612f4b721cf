import pytest
import torch

from evo_toolkit.simulation.sampling import (
    KeyframeReprojector,
    adaptive_render_timestamps,
    schedule_displacements,
)
from evo_toolkit.simulation.sequence import SequenceRenderer, SequenceSpec
from evo_toolkit.simulation.writer import SimulatorSettings, write_sequence
from evo_toolkit.utils.errors import SimulatorInputError


def _renderer(speed="slow", lighting="bright", duration_s=0.2, **kw) -> SequenceRenderer:
    spec = SequenceSpec(
        "s", seed=11, height=30, width=40, duration_s=duration_s, speed=speed, lighting=lighting, **kw
    )
    return SequenceRenderer(spec)


class TestAdaptiveSampling:
    @pytest.mark.parametrize("speed", ["slow", "aggressive"])
    def test_feature_displacement_bound(self, speed):
        r = _renderer(speed)
        ts = adaptive_render_timestamps(r, max_displacement_px=1.0)
        grid = r.render_timestamps_us
        assert torch.isin(ts, grid).all() and torch.isin(r.gt_timestamps_us, ts).all()
        assert torch.all(ts[1:] > ts[:-1])
        disp = schedule_displacements(r, ts)
        steps = ts[1:] - ts[:-1]
        min_step = int(grid[1] - grid[0])
        # every step longer than one grid step keeps the bound (measured on every pixel, with the depth
        # rendered at the step's start; the schedule itself tracks a pixel subset, hence 10 % slack)
        assert float(torch.cat([disp[steps > min_step], disp.new_zeros(1)]).max()) <= 1.1
        if speed == "slow":
            assert len(ts) < len(grid) / 3  # slow motion needs far fewer samples than the 1 kHz grid

    def test_feature_lighting_switch_and_noise(self):
        r = _renderer("slow", "flicker", duration_s=0.3)
        ts = adaptive_render_timestamps(r)
        r_bright = _renderer("slow", "bright", duration_s=0.3)
        assert len(ts) >= len(adaptive_render_timestamps(r_bright))
        low = _renderer("slow", "low_light", duration_s=0.3)
        steps = adaptive_render_timestamps(low).diff()
        assert int(steps.max()) <= 5000  # the sensor-noise correlation time caps the step

    def test_exception(self):
        r = _renderer()
        with pytest.raises(SimulatorInputError, match="max_displacement_px"):
            adaptive_render_timestamps(r, max_displacement_px=0.0)
        with pytest.raises(SimulatorInputError, match="render grid"):
            adaptive_render_timestamps(_renderer(render_rate_hz=333.0, gt_rate_hz=10.0))
        with pytest.raises(ValueError, match="keyframe_displacement_px"):
            SimulatorSettings(keyframe_displacement_px=4.0)  # needs sampling="adaptive"
        with pytest.raises(ValueError, match="sampling"):
            SimulatorSettings(sampling="sometimes")


class TestKeyframeReprojector:
    def test_feature_matches_renders(self):
        r = _renderer("slow", duration_s=0.1)
        keys = torch.tensor([0, 50_000, 100_000])
        rep = KeyframeReprojector(r, keys)
        assert torch.equal(rep.image(50_000), r.render_image(50_000).float())
        t = [10_000, 25_000, 40_000]
        err = (rep.render_images(t) - _renderer("slow", duration_s=0.1).render_images(t)).abs()
        assert float(err.mean()) < 0.02
        with pytest.raises(SimulatorInputError, match="outside the key frames"):
            rep.image(150_000)


class TestWriterAdaptive:
    def test_smoke_adaptive_and_keyframes(self, tmp_path):
        spec = SequenceSpec("a", seed=3, height=36, width=48, duration_s=0.1, speed="slow")
        fixed = write_sequence(spec, tmp_path / "fixed", SimulatorSettings(cp=0.15, cn=0.15), progress=False)
        adaptive = write_sequence(
            spec,
            tmp_path / "adaptive",
            SimulatorSettings(cp=0.15, cn=0.15, sampling="adaptive"),
            progress=False,
        )
        keyed = write_sequence(
            spec,
            tmp_path / "keyed",
            SimulatorSettings(cp=0.15, cn=0.15, sampling="adaptive", keyframe_displacement_px=4.0),
            progress=False,
        )
        assert adaptive["num_rendered_frames"] < fixed["num_rendered_frames"] == 101
        assert adaptive["simulator"]["sampling"] == "adaptive"
        assert keyed["num_rendered_frames"] >= adaptive["num_rendered_frames"]
        # same scene, same thresholds: the event counts agree to within a fraction
        for m in (adaptive, keyed):
            assert abs(m["num_events"] - fixed["num_events"]) <= 0.35 * fixed["num_events"]
        # a rerun reuses the finished folder (settings recorded and compared)
        again = write_sequence(
            spec,
            tmp_path / "adaptive",
            SimulatorSettings(cp=0.15, cn=0.15, sampling="adaptive"),
            progress=False,
        )
        assert again["skipped"]
