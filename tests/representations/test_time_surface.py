from __future__ import annotations

import math

import pytest
import torch

from evo_toolkit.events import Events
from evo_toolkit.representations import TimeSurface, events_to_time_surface, events_to_time_surface_batch
from evo_toolkit.utils.errors import ShapeError

from .test_voxel import random_events


def loop_time_surface(ev, tau_us, t_ref):
    latest = {}
    for x, y, t, p in zip(ev.x.tolist(), ev.y.tolist(), ev.t.tolist(), ev.p.tolist()):
        xi, yi = int(x), int(y)
        if 0 <= xi < ev.width and 0 <= yi < ev.height:
            latest[(0 if p > 0 else 1, yi, xi)] = t
    out = torch.zeros(2, ev.height, ev.width)
    for (c, yi, xi), t in latest.items():
        out[c, yi, xi] = math.exp(-(t_ref - t) / tau_us)
    return out


class TestTimeSurface:
    @pytest.mark.parametrize("rectified", [True, False])
    def test_smoke(self, rectified, rng):
        out = events_to_time_surface(random_events(40, 5, 6, rng, rectified=rectified), tau_us=1000.0)
        assert out.dtype == torch.float32 and out.min() >= 0 and out.max() <= 1

    def test_cardinality(self, rng):
        ev = random_events(40, 5, 6, rng)
        assert events_to_time_surface(ev).shape == (2, 5, 6)
        assert events_to_time_surface_batch(ev, torch.tensor([0, 4, 40])).shape == (2, 2, 5, 6)
        assert TimeSurface()([ev, ev]).shape == (2, 2, 5, 6)

    def test_exception(self, rng):
        ev = random_events(10, 3, 3, rng)
        for bad in (0.0, -5.0, float("nan")):
            with pytest.raises(ValueError, match="tau_us"):
                events_to_time_surface(ev, tau_us=bad)
        with pytest.raises(ValueError, match="tau_us"):
            TimeSurface(tau_us=0)
        with pytest.raises(ValueError, match="t_ref_us"):
            events_to_time_surface(ev, t_ref_us=ev.t_end_us - 1)
        with pytest.raises(ShapeError, match="t_ref_us"):
            events_to_time_surface_batch(ev, torch.tensor([0, 5, 10]), t_ref_us=torch.tensor([1, 2, 3]))

    def test_feature_hand_computed(self):
        ev = Events.from_numpy(x=[0, 0, 1, 1], y=[0, 0, 0, 0], t=[0, 100, 200, 300], p=[1, 1, -1, 1],
                               height=1, width=2)
        out = events_to_time_surface(ev, tau_us=100.0)
        # positive: pixel 0 last at 100 (age 200), pixel 1 at 300 (age 0); negative: pixel 1 at 200
        expected = torch.tensor([[[math.exp(-2.0), 1.0]], [[0.0, math.exp(-1.0)]]])
        torch.testing.assert_close(out, expected)
        later = events_to_time_surface(ev, tau_us=100.0, t_ref_us=400)
        torch.testing.assert_close(later, expected * math.exp(-1.0))
        assert events_to_time_surface(Events.empty(1, 2)).abs().sum() == 0

    @pytest.mark.parametrize("rectified", [True, False])
    def test_feature_equals_loop(self, rectified, rng):
        ev = random_events(300, 6, 7, rng, rectified=rectified)
        torch.testing.assert_close(events_to_time_surface(ev, 3000.0),
                                   loop_time_surface(ev, 3000.0, ev.t_end_us))

    def test_feature_batch_equals_per_window(self, rng):
        windows = [random_events(n, 4, 5, rng, t0_us=1000 * n) for n in (30, 0, 12)]
        batch = events_to_time_surface_batch(windows, tau_us=500.0)
        for b, ev in enumerate(windows):
            torch.testing.assert_close(batch[b], events_to_time_surface(ev, 500.0), rtol=0, atol=0)
        refs = torch.tensor([60_000, 60_000, 60_000])
        batch = events_to_time_surface_batch(windows, tau_us=20_000.0, t_ref_us=refs)
        single = events_to_time_surface(windows[2], 20_000.0, 60_000)
        assert single.max() > 0.1
        torch.testing.assert_close(batch[2], single, rtol=0, atol=0)

    def test_module(self, rng):
        ev = random_events(50, 4, 4, rng)
        m = TimeSurface(tau_us=2000.0)
        assert "tau_us=2000.0" in repr(m)
        torch.testing.assert_close(m(ev), events_to_time_surface(ev, 2000.0), rtol=0, atol=0)
        off = torch.tensor([0, 20, 50])
        torch.testing.assert_close(m(ev, off), events_to_time_surface_batch(ev, off, 2000.0), rtol=0, atol=0)

    def test_device(self, device, rng):
        ev = random_events(100, 5, 5, rng)
        out = events_to_time_surface(ev.to(device), 1000.0)
        assert out.device.type == device.type
        torch.testing.assert_close(out.cpu(), events_to_time_surface(ev, 1000.0))
