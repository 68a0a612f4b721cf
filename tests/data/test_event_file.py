from __future__ import annotations

import pytest

from evo_toolkit.data.datasets.event_file import EventFileSequence
from evo_toolkit.events.h5 import write_events
from evo_toolkit.events.types import Events


def _h5(tmp_path, t):
    n = len(t)
    ev = Events.from_numpy(
        [i % 8 for i in range(n)], [i % 4 for i in range(n)], t, [1] * n, height=4, width=8
    )
    return write_events(tmp_path / "events.h5", ev)


def test_windows(tmp_path):
    path = _h5(tmp_path, list(range(1000, 451_000, 1000)))  # 450 ms of events
    ds = EventFileSequence(path, [10, 10, 4, 2], frame_rate_hz=10, num_bins=3)
    assert len(ds) == 3 and ds.sensor_size == (4, 8)
    s = ds[1]
    assert (s["t0_us"], s["timestamp_us"], s["dt_us"]) == (201_000, 301_000, 100_000)
    assert s["voxel_t0"].shape == (3, 4, 8) and s["voxel_t1"].shape == (3, 4, 8)
    assert s["event_mask"].any() and "T_prev_curr" not in s and "flow" not in s
    with pytest.raises(IndexError):
        ds[3]


def test_exception(tmp_path):
    path = _h5(tmp_path, [0, 10])
    with pytest.raises(ValueError, match="fewer than two windows"):
        EventFileSequence(path, [1, 1, 1, 1], frame_rate_hz=10)
    with pytest.raises(ValueError, match="intrinsics"):
        EventFileSequence(path, [1, 1, 1], frame_rate_hz=1000)
