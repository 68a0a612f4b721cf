from __future__ import annotations

import pytest
import torch

from evo_toolkit.events import Events
from evo_toolkit.representations import EventHistogram, events_to_histogram, events_to_histogram_batch
from evo_toolkit.utils.errors import EventFormatError

from .test_voxel import random_events


def loop_histogram(ev):
    out = torch.zeros(2, ev.height, ev.width)
    for x, y, p in zip(ev.x.tolist(), ev.y.tolist(), ev.p.tolist()):
        xi, yi = int(x), int(y)  # truncation toward zero, as Tensor.long()
        if 0 <= xi < ev.width and 0 <= yi < ev.height:
            out[0 if p > 0 else 1, yi, xi] += 1
    return out


class TestEventHistogram:
    @pytest.mark.parametrize("rectified", [True, False])
    def test_smoke(self, rectified, rng):
        out = events_to_histogram(random_events(40, 5, 6, rng, rectified=rectified))
        assert out.dtype == torch.float32 and out.min() >= 0

    def test_cardinality(self, rng):
        ev = random_events(40, 5, 6, rng)
        assert events_to_histogram(ev).shape == (2, 5, 6)
        assert events_to_histogram_batch(ev, torch.tensor([0, 4, 40])).shape == (2, 2, 5, 6)
        assert EventHistogram()([ev]).shape == (1, 2, 5, 6)

    def test_exception(self, rng):
        ev = random_events(10, 3, 3, rng, rectified=False)
        with pytest.raises(EventFormatError, match="outside the sensor"):
            events_to_histogram(Events(ev.x, ev.y + 3, ev.t, ev.p, 3, 3, validate=False))
        with pytest.raises(EventFormatError, match="offsets"):
            events_to_histogram_batch(ev, torch.tensor([0, 11]))

    def test_feature_hand_computed(self):
        ev = Events.from_numpy(x=[0, 0, 1, 2, 2], y=[0, 0, 1, 0, 0], t=[0, 1, 2, 3, 4], p=[1, 1, -1, -1, 1],
                               height=2, width=3)
        expected = torch.tensor([[[2.0, 0.0, 1.0], [0.0, 0.0, 0.0]], [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]])
        torch.testing.assert_close(events_to_histogram(ev), expected, rtol=0, atol=0)
        assert events_to_histogram(Events.empty(2, 3)).abs().sum() == 0

    @pytest.mark.parametrize("rectified", [True, False])
    def test_feature_equals_loop(self, rectified, rng):
        ev = random_events(300, 6, 7, rng, rectified=rectified)
        torch.testing.assert_close(events_to_histogram(ev), loop_histogram(ev), rtol=0, atol=0)
        # the total counts only the events whose truncated pixel lies inside the sensor
        assert float(events_to_histogram(ev).sum()) == float(loop_histogram(ev).sum())

    def test_feature_batch_equals_per_window(self, rng):
        windows = [random_events(n, 4, 5, rng) for n in (30, 0, 12)]
        batch = events_to_histogram_batch(windows)
        for b, ev in enumerate(windows):
            torch.testing.assert_close(batch[b], events_to_histogram(ev), rtol=0, atol=0)

    def test_module(self, rng):
        ev = random_events(50, 4, 4, rng)
        off = torch.tensor([0, 20, 50])
        torch.testing.assert_close(EventHistogram()(ev), events_to_histogram(ev), rtol=0, atol=0)
        batch = events_to_histogram_batch(ev, off)
        torch.testing.assert_close(EventHistogram()(ev, off), batch, rtol=0, atol=0)

    def test_device(self, device, rng):
        ev = random_events(100, 5, 5, rng)
        out = events_to_histogram(ev.to(device))
        assert out.device.type == device.type
        torch.testing.assert_close(out.cpu(), events_to_histogram(ev), rtol=0, atol=0)
