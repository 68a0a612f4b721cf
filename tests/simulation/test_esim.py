from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch

from evo_toolkit.events.types import Events
from evo_toolkit.simulation.esim import (
    EventSimulator,
    SimulatorInputError,
    log_intensity,
    sample_contrast_thresholds,
    simulate,
    simulate_reference,
)
from evo_toolkit.utils.errors import EvoToolkitError, ShapeError

REALISM = dict(
    threshold_sigma=0.03,
    shot_noise_rate_hz=20.0,
    hot_pixel_fraction=0.05,
    hot_pixel_rate_hz=200.0,
    leak_rate_hz=5.0,
    seed=7,
)


def random_sequence(
    rng: torch.Generator, t: int = 15, h: int = 9, w: int = 11
) -> tuple[torch.Tensor, np.ndarray]:
    """Smoothly varying uint8 frames (a moving sinusoid plus noise) and irregular timestamps."""
    yy, xx = torch.meshgrid(
        torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij"
    )
    frames = []
    for i in range(t):
        base = 128 + 100 * torch.sin(0.7 * xx + 0.4 * yy - 0.6 * i)
        noise = 8 * torch.randn((h, w), generator=rng, dtype=torch.float64)
        frames.append((base + noise).clamp(0, 255).round().to(torch.uint8))
    steps = torch.randint(50, 3000, (t,), generator=rng).numpy()
    ts = 1_000 + np.cumsum(steps)
    return torch.stack(frames), ts.astype(np.int64)


def as_dict(ev: Events) -> dict[str, np.ndarray]:
    return {k: v.astype(np.int64) for k, v in ev.to_numpy().items()}


def assert_same_events(a: Events, b: Events) -> None:
    da, db = as_dict(a), as_dict(b)
    assert len(a) == len(b)
    for k in "xytp":
        np.testing.assert_array_equal(da[k], db[k], err_msg=f"field {k}")


def one_pixel(values: list[float]) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float64).reshape(-1, 1, 1)


class TestEventSimulator:
    def test_smoke(self, device: torch.device, rng: torch.Generator) -> None:
        frames, ts = random_sequence(rng, t=6)
        for refr in (0, 500):
            for realism in ({}, REALISM):
                ev = simulate(frames.to(device), ts, 0.25, 0.3, refractory_us=refr, **realism)
                assert ev.device.type == device.type
                assert len(ev) > 0

    def test_cardinality(self, rng: torch.Generator) -> None:
        frames, ts = random_sequence(rng, t=5, h=7, w=13)
        ev = simulate(frames, ts, 0.2, 0.2)
        assert ev.sensor_size == (7, 13)
        assert ev.x.dtype == torch.int16 and ev.y.dtype == torch.int16
        assert ev.t.dtype == torch.int64 and ev.p.dtype == torch.int8
        Events(ev.x, ev.y, ev.t, ev.p, 7, 13)  # passes full validation (sorted, in range, p = ±1)
        assert int(ev.t.min()) > ts[0] and int(ev.t.max()) <= ts[-1]
        single = simulate(frames[:1], ts[:1], 0.2, 0.2)
        assert len(single) == 0 and single.sensor_size == (7, 13)

    def test_three_crossings_exact_times(self) -> None:
        sim = EventSimulator(cp=0.3, cn=0.3)
        sim.reset_log(torch.zeros(1, 1, dtype=torch.float64), 10_000)
        ev = sim.step_log(torch.full((1, 1), 1.05, dtype=torch.float64), 17_000)
        assert ev.t.tolist() == [12_000, 14_000, 16_000]
        assert ev.p.tolist() == [1, 1, 1]
        assert ev.x.tolist() == [0, 0, 0] and ev.y.tolist() == [0, 0, 0]
        assert float(sim.reference[0, 0]) == pytest.approx(0.9, abs=1e-12)

    def test_negative_ramp(self) -> None:
        sim = EventSimulator(cp=0.1, cn=0.3)
        sim.reset_log(torch.zeros(1, 1, dtype=torch.float64), 0)
        ev = sim.step_log(torch.full((1, 1), -1.05, dtype=torch.float64), 7_000)
        assert ev.t.tolist() == [2_000, 4_000, 6_000]
        assert ev.p.tolist() == [-1, -1, -1]
        assert float(sim.reference[0, 0]) == pytest.approx(-0.9, abs=1e-12)

    def test_cp_differs_from_cn(self) -> None:
        # up with Cp = 0.3 (3 events, ref -> 0.9), then down to -0.15 with Cn = 0.5: levels 0.4, -0.1
        logs = one_pixel([0.0, 1.05, -0.15])
        sim = EventSimulator(cp=0.3, cn=0.5)
        sim.reset_log(logs[0], 0)
        up = sim.step_log(logs[1], 7_000)
        down = sim.step_log(logs[2], 8_200)
        assert up.p.tolist() == [1, 1, 1]
        assert down.p.tolist() == [-1, -1]
        # r = (level - 1.05) / (-0.15 - 1.05): 0.4 -> 0.65/1.2 (650 µs), -0.1 -> 1.15/1.2 (1150 µs)
        assert down.t.tolist() == [7_650, 8_150]
        assert float(sim.reference[0, 0]) == pytest.approx(-0.1, abs=1e-12)

    def test_uint8_crossing_times(self) -> None:
        imgs = torch.tensor([[[40]], [[200]]], dtype=torch.uint8)
        ev = simulate(imgs, [0, 100_000], cp=0.35, cn=0.35, log_eps=1e-3)
        l0, l1 = math.log(40 / 255 + 1e-3), math.log(200 / 255 + 1e-3)
        n = math.floor((l1 - l0) / 0.35)
        expect = [round((k * 0.35) / (l1 - l0) * 100_000) for k in range(1, n + 1)]
        assert n == 4 and ev.t.tolist() == expect and ev.p.tolist() == [1] * n

    def test_refractory_drops_but_reference_advances(self) -> None:
        # crossings at 2000, 4000, 6000 µs; refractory 3000 µs drops the middle one
        sim = EventSimulator(cp=0.3, cn=0.3, refractory_us=3_000)
        sim.reset_log(torch.zeros(1, 1, dtype=torch.float64), 0)
        ev = sim.step_log(torch.full((1, 1), 1.05, dtype=torch.float64), 7_000)
        assert ev.t.tolist() == [2_000, 6_000]
        assert float(sim.reference[0, 0]) == pytest.approx(0.9, abs=1e-12)  # the dropped level counts
        assert int(sim.last_event_us[0, 0]) == 6_000
        # the refractory state carries over steps: next crossing (level 1.2) at 8000 µs < 6000 + 3000
        ev2 = sim.step_log(torch.full((1, 1), 1.35, dtype=torch.float64), 9_000)
        assert len(ev2) == 0
        assert float(sim.reference[0, 0]) == pytest.approx(1.2, abs=1e-12)

    def test_refractory_boundary_is_inclusive(self) -> None:
        sim = EventSimulator(cp=0.3, cn=0.3, refractory_us=2_000)  # t - t_last >= 2000 passes
        sim.reset_log(torch.zeros(1, 1, dtype=torch.float64), 0)
        ev = sim.step_log(torch.full((1, 1), 1.05, dtype=torch.float64), 7_000)
        assert ev.t.tolist() == [2_000, 4_000, 6_000]
        sim = EventSimulator(cp=0.3, cn=0.3, refractory_us=2_001)
        sim.reset_log(torch.zeros(1, 1, dtype=torch.float64), 0)
        assert sim.step_log(torch.full((1, 1), 1.05, dtype=torch.float64), 7_000).t.tolist() == [2_000, 6_000]

    def test_constant_images_give_no_events(self) -> None:
        imgs = torch.full((6, 5, 4), 77, dtype=torch.uint8)
        assert len(simulate(imgs, np.arange(6) * 1000, 0.1, 0.1)) == 0
        imgs_f = torch.full((6, 5, 4), 0.3, dtype=torch.float32)
        assert len(simulate(imgs_f, np.arange(6) * 1000, 0.1, 0.1, refractory_us=100)) == 0

    def test_sorted_and_tie_order(self) -> None:
        sim = EventSimulator(cp=0.2, cn=0.2)
        sim.reset(torch.full((2, 3), 0.2), 0)
        ev = sim.step(torch.full((2, 3), 0.4), 1_000)
        assert ev.t.tolist() == [290] * 6 + [579] * 6 + [869] * 6
        pix = (ev.y.long() * 3 + ev.x.long()).tolist()
        assert pix == list(range(6)) * 3  # ties: row-major pixel order

    def test_events_within_step_window(self, rng: torch.Generator) -> None:
        frames, ts = random_sequence(rng, t=8)
        sim = EventSimulator(0.15, 0.15, **REALISM)
        sim.reset(frames[0], int(ts[0]))
        for i in range(1, len(ts)):
            ev = sim.step(frames[i], int(ts[i]))
            if len(ev):
                assert ev.t_start_us > ts[i - 1] and ev.t_end_us <= ts[i]
                assert bool((ev.t[1:] >= ev.t[:-1]).all())

    def test_large_absolute_timestamps_exact(self, rng: torch.Generator) -> None:
        frames, ts = random_sequence(rng, t=6)
        base = simulate(frames, ts, 0.2, 0.25)
        offset = 1_700_000_000_000_000  # µs since the epoch (float32 would lose it)
        shifted = simulate(frames, ts + offset, 0.2, 0.25)
        assert_same_events(base.shift_time(offset), shifted)

    def test_streaming_equals_simulate(self, rng: torch.Generator) -> None:
        frames, ts = random_sequence(rng, t=10)
        for kwargs in ({"refractory_us": 0}, {"refractory_us": 700, **REALISM}):
            whole = simulate(frames, ts, 0.2, 0.22, **kwargs)
            sim = EventSimulator(0.2, 0.22, **kwargs)
            sim.reset(frames[0], int(ts[0]))
            parts = [sim.step(frames[i], int(ts[i])) for i in range(1, len(ts))]
            assert_same_events(Events.concat(parts), whole)

    def test_state_dict_resume_equals_uninterrupted(self, rng: torch.Generator) -> None:
        frames, ts = random_sequence(rng, t=12)
        kwargs = {"refractory_us": 400, **REALISM}
        whole = simulate(frames, ts, 0.2, 0.22, **kwargs)
        sim = EventSimulator(0.2, 0.22, **kwargs)
        sim.reset(frames[0], int(ts[0]))
        parts = [sim.step(frames[i], int(ts[i])) for i in range(1, 6)]
        buf = io.BytesIO()
        torch.save(sim.state_dict(), buf)
        del sim  # "killed"
        buf.seek(0)
        resumed = EventSimulator(0.2, 0.22, **kwargs)
        resumed.load_state_dict(torch.load(buf, map_location="cpu", weights_only=True))
        assert resumed.t_us == int(ts[5])
        parts += [resumed.step(frames[i], int(ts[i])) for i in range(6, len(ts))]
        assert_same_events(Events.concat(parts), whole)

    def test_reset_reseeds(self, rng: torch.Generator) -> None:
        frames, ts = random_sequence(rng, t=5)
        sim = EventSimulator(0.2, 0.2, **REALISM)
        runs = []
        for _ in range(2):
            sim.reset(frames[0], int(ts[0]))
            runs.append(Events.concat([sim.step(frames[i], int(ts[i])) for i in range(1, 5)]))
        assert_same_events(runs[0], runs[1])
        sim.reset(torch.zeros(3, 4), 0)  # a new sequence may have another size
        assert (sim.height, sim.width) == (3, 4) and len(sim.step(torch.ones(3, 4), 10)) > 0


class TestAgainstReference:
    @pytest.mark.parametrize("refractory_us", [0, 900])
    @pytest.mark.parametrize("leak_rate_hz", [0.0, 40.0])
    def test_identical_to_per_pixel_reference(
        self, rng: torch.Generator, refractory_us: int, leak_rate_hz: float
    ) -> None:
        frames, ts = random_sequence(rng, t=14, h=8, w=9)
        ev = simulate(frames, ts, 0.21, 0.27, refractory_us=refractory_us, leak_rate_hz=leak_rate_hz)
        ref = simulate_reference(log_intensity(frames).numpy(), ts, 0.21, 0.27, refractory_us, leak_rate_hz)
        assert len(ev) > 100
        got = as_dict(ev)
        for k in "xytp":
            np.testing.assert_array_equal(got[k], ref[k], err_msg=f"field {k}")

    def test_identical_with_threshold_mismatch(self, rng: torch.Generator) -> None:
        frames, ts = random_sequence(rng, t=10, h=6, w=7)
        sim = EventSimulator(0.2, 0.25, refractory_us=300, threshold_sigma=0.05, seed=3)
        sim.reset(frames[0], int(ts[0]))
        ev = Events.concat([sim.step(frames[i], int(ts[i])) for i in range(1, len(ts))])
        cp_map, cn_map = (c.numpy() for c in sim.thresholds)
        ref = simulate_reference(log_intensity(frames).numpy(), ts, cp_map, cn_map, 300)
        got = as_dict(ev)
        for k in "xytp":
            np.testing.assert_array_equal(got[k], ref[k], err_msg=f"field {k}")

    def test_float_input(self, rng: torch.Generator) -> None:
        frames, ts = random_sequence(rng, t=8, h=5, w=6)
        f = frames.to(torch.float32) / 255.0
        ev = simulate(f, ts, 0.2, 0.2, log_eps=1e-4)
        ref = simulate_reference(log_intensity(f, 1e-4).numpy(), ts, 0.2, 0.2)
        np.testing.assert_array_equal(as_dict(ev)["t"], ref["t"])


class TestRealism:
    def test_seeded_reproducible(self, rng: torch.Generator) -> None:
        frames, ts = random_sequence(rng, t=6)
        a = simulate(frames, ts, 0.2, 0.2, **REALISM)
        b = simulate(frames, ts, 0.2, 0.2, **REALISM)
        assert_same_events(a, b)
        c = simulate(frames, ts, 0.2, 0.2, **{**REALISM, "seed": 8})
        assert len(a) != len(c) or not torch.equal(a.t, c.t)

    def test_threshold_mismatch_maps(self) -> None:
        sim = EventSimulator(0.3, 0.2, threshold_sigma=0.05, min_threshold=0.15, seed=1)
        sim.reset(torch.zeros(64, 64, dtype=torch.uint8), 0)
        cp_map, cn_map = sim.thresholds
        assert cp_map.shape == (64, 64) and cn_map.shape == (64, 64)
        assert float(cp_map.mean()) == pytest.approx(0.3, abs=0.005)
        assert float(cp_map.std()) == pytest.approx(0.05, rel=0.1)
        assert float(cn_map.min()) >= 0.15  # clipped (0.2 - 0.05 * 1 sigma hits the clip often)
        assert not torch.equal(cp_map, cn_map)

    def test_leak_events_on_static_scene(self) -> None:
        # ref drifts down by leak * Cp per second -> ~leak_rate_hz ON events per pixel per second
        imgs = torch.full((11, 4, 5), 100, dtype=torch.uint8)
        ev = simulate(imgs, np.arange(11) * 100_000, 0.2, 0.2, leak_rate_hz=30.0)
        per_pixel = torch.bincount(ev.y.long() * 5 + ev.x.long(), minlength=20)
        assert bool(((per_pixel >= 29) & (per_pixel <= 30)).all())
        assert bool((ev.p == 1).all())

    def test_shot_noise_rate(self) -> None:
        imgs = torch.full((11, 16, 16), 100, dtype=torch.uint8)
        ev = simulate(imgs, np.arange(11) * 100_000, 0.2, 0.2, shot_noise_rate_hz=50.0, seed=2)
        expect = 50.0 * 1.0 * 256  # rate * duration * pixels
        assert abs(len(ev) - expect) < 5 * math.sqrt(expect)
        assert abs(float((ev.p == 1).double().mean()) - 0.5) < 0.03
        assert len(torch.unique(ev.y.long() * 16 + ev.x.long())) > 240  # spread over the sensor

    def test_hot_pixels(self) -> None:
        imgs = torch.full((5, 10, 10), 100, dtype=torch.uint8)
        sim = EventSimulator(0.2, 0.2, hot_pixel_fraction=0.1, hot_pixel_rate_hz=500.0, seed=4)
        sim.reset(imgs[0], 0)
        ev = Events.concat([sim.step(imgs[i], i * 100_000) for i in range(1, 5)])
        hot = sim.hot_pixels
        assert hot.numel() == 10 and len(torch.unique(hot)) == 10
        pix = ev.y.long() * 10 + ev.x.long()
        assert bool(torch.isin(pix, hot).all()) and bool((ev.p == 1).all())
        expect = 500.0 * 0.4 * 10
        assert abs(len(ev) - expect) < 5 * math.sqrt(expect)

    def test_device_matches_cpu(self, device: torch.device, rng: torch.Generator) -> None:
        frames, ts = random_sequence(rng, t=8)
        kwargs = {"refractory_us": 300, **REALISM}
        cpu = simulate(frames, ts, 0.2, 0.25, **kwargs)
        dev = simulate(frames.to(device), ts, 0.2, 0.25, **kwargs)
        assert_same_events(cpu, dev.to("cpu"))


class TestSampleContrastThresholds:
    def test_feature(self) -> None:
        for seed in range(200):
            cp, cn = sample_contrast_thresholds(seed, low=0.15, high=1.0, max_offset=0.05)
            assert 0.15 <= cp <= 1.0 and 0.15 <= cn <= 1.0
            assert abs(cp - cn) <= 0.05 + 1e-12
        assert sample_contrast_thresholds(5) == sample_contrast_thresholds(5)
        g = torch.Generator().manual_seed(0)
        assert sample_contrast_thresholds(g) != sample_contrast_thresholds(g)  # the generator advances

    def test_spread(self) -> None:
        cps = [sample_contrast_thresholds(s)[0] for s in range(300)]
        assert min(cps) < 0.25 and max(cps) > 0.9

    def test_exception(self) -> None:
        with pytest.raises(SimulatorInputError, match="high"):
            sample_contrast_thresholds(0, low=0.5, high=0.4)
        with pytest.raises(SimulatorInputError, match="low"):
            sample_contrast_thresholds(0, low=0.0)
        with pytest.raises(SimulatorInputError, match="generator"):
            sample_contrast_thresholds(0.5)  # type: ignore[arg-type]


class TestValidation:
    def test_timestamps_must_increase(self) -> None:
        imgs = torch.zeros(3, 2, 2, dtype=torch.uint8)
        with pytest.raises(SimulatorInputError, match=r"timestamps_us\[2\]"):
            simulate(imgs, [0, 10, 10], 0.2, 0.2)
        sim = EventSimulator(0.2, 0.2)
        sim.reset(imgs[0], 100)
        with pytest.raises(SimulatorInputError, match="strictly increase"):
            sim.step(imgs[1], 100)
        with pytest.raises(SimulatorInputError, match="integer"):
            sim.step(imgs[1], 200.0)  # type: ignore[arg-type]
        with pytest.raises(SimulatorInputError, match="integer"):
            simulate(imgs, np.array([0.0, 1.0, 2.0]), 0.2, 0.2)

    def test_shapes(self) -> None:
        sim = EventSimulator(0.2, 0.2)
        sim.reset(torch.zeros(4, 5, dtype=torch.uint8), 0)
        with pytest.raises(ShapeError, match=r"\(4, 5\)"):
            sim.step(torch.zeros(5, 4, dtype=torch.uint8), 10)
        with pytest.raises(ShapeError):
            sim.step(torch.zeros(1, 4, 5, dtype=torch.uint8), 10)
        with pytest.raises(ShapeError, match="T, H, W"):
            simulate(torch.zeros(4, 5, dtype=torch.uint8), [0, 1, 2, 3], 0.2, 0.2)
        with pytest.raises(ShapeError, match="timestamps_us"):
            simulate(torch.zeros(3, 4, 5, dtype=torch.uint8), [0, 1], 0.2, 0.2)

    def test_dtype_and_range(self) -> None:
        with pytest.raises(SimulatorInputError, match="uint8 or a floating"):
            simulate(torch.zeros(2, 3, 3, dtype=torch.int32), [0, 1], 0.2, 0.2)
        with pytest.raises(SimulatorInputError, match=r"\[0, 1\]"):
            simulate(torch.full((2, 3, 3), 200.0), [0, 1], 0.2, 0.2)  # 0..255 floats are a classic bug
        sim = EventSimulator(0.2, 0.2)
        with pytest.raises(SimulatorInputError, match=r"\[0, 1\]"):
            sim.reset(torch.full((3, 3), float("nan")), 0)
        sim.reset(torch.zeros(3, 3), 0)
        with pytest.raises(SimulatorInputError, match=r"\[0, 1\]"):
            sim.step(torch.full((3, 3), -0.1), 5)

    def test_before_reset_and_bad_params(self) -> None:
        sim = EventSimulator(0.2, 0.2)
        with pytest.raises(SimulatorInputError, match="reset"):
            sim.step(torch.zeros(2, 2), 1)
        with pytest.raises(SimulatorInputError, match="reset"):
            sim.state_dict()
        for kwargs, field in (
            ({"cp": 0.0}, "cp"),
            ({"cn": -1.0}, "cn"),
            ({"refractory_us": -1}, "refractory_us"),
            ({"refractory_us": 1.5}, "refractory_us"),
            ({"log_eps": 0.0}, "log_eps"),
            ({"hot_pixel_fraction": 1.5}, "hot_pixel_fraction"),
            ({"shot_noise_rate_hz": -1.0}, "shot_noise_rate_hz"),
        ):
            args = {"cp": 0.2, "cn": 0.2, **kwargs}
            with pytest.raises(SimulatorInputError, match=field):
                EventSimulator(**args)
        assert issubclass(SimulatorInputError, EvoToolkitError) and issubclass(
            SimulatorInputError, ValueError
        )

    def test_state_dict_mismatch(self) -> None:
        sim = EventSimulator(0.2, 0.2, refractory_us=10)
        sim.reset(torch.zeros(3, 3), 0)
        state = sim.state_dict()
        with pytest.raises(SimulatorInputError, match="refractory_us"):
            EventSimulator(0.2, 0.2).load_state_dict(state)
        bad = dict(state)
        del bad["reference"]
        with pytest.raises(SimulatorInputError, match="reference"):
            EventSimulator(0.2, 0.2, refractory_us=10).load_state_dict(bad)

    def test_device_mismatch(self) -> None:
        if not torch.cuda.is_available():
            pytest.skip("needs CUDA")
        sim = EventSimulator(0.2, 0.2)
        sim.reset(torch.zeros(3, 3), 0)
        with pytest.raises(SimulatorInputError, match="device|on cuda"):
            sim.step(torch.zeros(3, 3, device="cuda"), 10)
