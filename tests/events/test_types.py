from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from evo_toolkit.events import Events
from evo_toolkit.utils import EventFormatError


def make_events(n: int = 100, h: int = 48, w: int = 64, t_max: int = 1_000_000, seed: int = 0) -> Events:
    g = np.random.default_rng(seed)
    return Events.from_numpy(
        g.integers(0, w, n), g.integers(0, h, n), np.sort(g.integers(0, t_max, n)), g.choice([-1, 1], n), h, w
    )


class TestEvents:
    def test_smoke(self) -> None:
        ev = make_events()
        assert len(ev) == 100
        assert ev.t.dtype == torch.int64 and ev.p.dtype == torch.int8
        assert ev.sensor_size == (48, 64)
        assert not ev.is_rectified
        assert "Events(n=100" in repr(ev)

    def test_constructors(self) -> None:
        a = Events.from_numpy([1, 2], [0, 1], [5, 6], [0, 1], 2, 3, polarity="01")
        assert a.p.tolist() == [-1, 1]
        arr = np.zeros(3, dtype=[("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "u1")])
        arr["x"] = [0, 1, 2]
        arr["t"] = [1, 2, 3]
        arr["p"] = [0, 1, 1]
        b = Events.from_structured(arr, 1, 3)
        assert b.p.tolist() == [-1, 1, 1] and b.x.tolist() == [0, 1, 2]
        c = Events.from_numpy(np.array([0.5, 1.25], np.float64), np.array([0.0, 0.75]), [1, 2], [1, -1], 2, 2)
        assert c.is_rectified and c.x.dtype == torch.float32
        d = Events.from_numpy(
            np.array([1], np.uint16),
            np.array([1], np.uint16),
            np.array([7], np.uint32),
            np.array([1], np.uint8),
            2,
            2,
            polarity="01",
        )
        assert d.t.dtype == torch.int64 and d.x.tolist() == [1]
        e = Events.empty(4, 5)
        assert len(e) == 0 and e.sensor_size == (4, 5)

    @pytest.mark.parametrize(
        ("kwargs", "match"),
        [
            (dict(x=[0, 1], y=[0, 0], t=[5, 4], p=[1, 1]), r"events.t\[1\] = 4 < events.t\[0\] = 5"),
            (dict(x=[0, 3], y=[0, 0], t=[1, 2], p=[1, 1]), r"events.x\[1\] = 3 outside the sensor"),
            (dict(x=[0, 1], y=[-1, 0], t=[1, 2], p=[1, 1]), r"events.y\[0\] = -1 outside"),
            (dict(x=[0, 1], y=[0, 0], t=[1, 2], p=[1, 0]), r"events.p\[1\] = 0"),
            (dict(x=[0, 1, 2], y=[0, 0], t=[1, 2], p=[1, 1]), "lengths differ"),
            (dict(x=[0, 1], y=[0, 0], t=[1.0, 2.0], p=[1, 1]), "integer microseconds"),
            (dict(x=[np.nan, 1.0], y=[0.0, 0.0], t=[1, 2], p=[1, 1]), r"events.x\[0\] = nan"),
        ],
    )
    def test_exception(self, kwargs: dict, match: str) -> None:
        with pytest.raises(EventFormatError, match=match):
            Events.from_numpy(height=2, width=3, **kwargs)

    def test_exception_dtypes(self) -> None:
        with pytest.raises(EventFormatError, match="events.t: expected int64"):
            Events(
                x=torch.zeros(1, dtype=torch.int32),
                y=torch.zeros(1, dtype=torch.int32),
                t=torch.zeros(1, dtype=torch.int32),
                p=torch.ones(1, dtype=torch.int8),
                height=1,
                width=1,
            )
        with pytest.raises(EventFormatError, match="events.x/y: dtypes differ"):
            Events(
                x=torch.zeros(1, dtype=torch.int32),
                y=torch.zeros(1, dtype=torch.float32),
                t=torch.zeros(1, dtype=torch.int64),
                p=torch.ones(1, dtype=torch.int8),
                height=1,
                width=1,
            )
        with pytest.raises(EventFormatError, match="height and width"):
            Events.from_numpy([0], [0], [0], [1], 0, 3)
        with pytest.raises(EventFormatError, match="missing fields"):
            Events.from_structured(np.zeros(2, dtype=[("x", "i4"), ("t", "i8")]), 1, 1)

    def test_rectified_outside_sensor_allowed(self) -> None:
        ev = Events.from_numpy(
            np.array([-0.5, 10.0], np.float32), np.array([0.2, 0.3], np.float32), [1, 2], [1, 1], 2, 3
        )
        assert len(ev) == 2

    def test_slice_time(self) -> None:
        ev = Events.from_numpy(
            [0, 1, 2, 0, 1], [0, 0, 0, 0, 0], [10, 20, 20, 30, 40], [1, 1, -1, 1, -1], 1, 3
        )
        assert ev.slice_time(20, 30).t.tolist() == [20, 20]
        assert ev.slice_time(0, 10).t.tolist() == []
        assert ev.slice_time(41, 100).t.tolist() == []
        assert ev.slice_time(10, 41).t.tolist() == [10, 20, 20, 30, 40]
        assert ev.index_range(15, 35) == (1, 4)
        with pytest.raises(ValueError, match="t1_us"):
            ev.slice_time(30, 20)

    def test_concat_and_shift(self) -> None:
        ev = make_events(50)
        a, b = ev[:20], ev[20:]
        joined = Events.concat([a, b])
        assert torch.equal(joined.t, ev.t) and torch.equal(joined.x, ev.x)
        with pytest.raises(EventFormatError, match="time order"):
            Events.concat([b, a])
        shifted = ev.shift_time(1000)
        assert torch.equal(shifted.t, ev.t + 1000)
        assert ev.t[0] == make_events(50).t[0]  # original untouched

    def test_windows(self) -> None:
        ev = Events.from_numpy([0] * 5, [0] * 5, [0, 5, 10, 15, 29], [1] * 5, 1, 1)
        wins = list(ev.iter_time_windows(10))
        assert [(t0, t1, w.t.tolist()) for t0, t1, w in wins] == [
            (0, 10, [0, 5]),
            (10, 20, [10, 15]),
            (20, 30, [29]),
        ]
        counts = [w.t.tolist() for w in ev.iter_count_windows(2)]
        assert counts == [[0, 5], [10, 15], [29]]
        overlapping = [w.t.tolist() for w in ev.iter_count_windows(3, stride=2)]
        assert overlapping == [[0, 5, 10], [10, 15, 29], [29]]
        with pytest.raises(ValueError):
            list(ev.iter_time_windows(0))

    def test_to_device(self, device: torch.device) -> None:
        ev = make_events().to(device)
        assert ev.device.type == device.type
        assert len(ev.slice_time(0, 500_000)) > 0


@settings(max_examples=60, deadline=None)
@given(
    ts=st.lists(st.integers(0, 10_000), min_size=0, max_size=200),
    window=st.integers(1, 3000),
    count=st.integers(1, 50),
    cuts=st.lists(st.integers(-100, 10_100), min_size=0, max_size=6),
)
def test_property_windows_never_lose_or_duplicate(
    ts: list[int], window: int, count: int, cuts: list[int]
) -> None:
    t = np.sort(np.array(ts, dtype=np.int64))
    n = t.size
    ev = Events.from_numpy(np.arange(n) % 7, np.zeros(n, np.int64), t, np.ones(n, np.int64), 1, 7)
    ids = torch.arange(n)  # x carries no identity; use positions through index_range
    # time windows tile the stream
    seen = []
    for t0, t1, w in ev.iter_time_windows(window):
        i0, i1 = ev.index_range(t0, t1)
        assert len(w) == i1 - i0
        assert bool(((w.t >= t0) & (w.t < t1)).all())
        seen.extend(ids[i0:i1].tolist())
    assert seen == list(range(n))
    # count windows tile the stream
    assert sum(len(w) for w in ev.iter_count_windows(count)) == n
    # arbitrary cut points partition the stream
    bounds = sorted(set(cuts + [-1, 10_001]))
    parts = [ev.slice_time(a, b) for a, b in zip(bounds, bounds[1:])]
    assert torch.equal(Events.concat(parts).t, ev.t)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("t", torch.tensor([1, 2], dtype=torch.int32), r"stream\.t: expected int64"),
        ("p", torch.tensor([1, -1], dtype=torch.int64), r"stream\.p: expected int8"),
        ("y", torch.tensor([0.0, 1.0]), r"stream\.x/y: dtypes differ"),
    ],
)
def test_check_dtypes_of_unvalidated_streams(field: str, value: torch.Tensor, match: str) -> None:
    fields = {
        "x": torch.tensor([0, 1], dtype=torch.int32),
        "y": torch.tensor([0, 1], dtype=torch.int32),
        "t": torch.tensor([1, 2], dtype=torch.int64),
        "p": torch.tensor([1, -1], dtype=torch.int8),
    }
    Events(**fields, height=2, width=2, validate=False).check_dtypes("stream")  # a valid stream passes
    fields[field] = value
    ev = Events(**fields, height=2, width=2, validate=False)
    with pytest.raises(EventFormatError, match=match):
        ev.check_dtypes("stream")
    with pytest.raises(EventFormatError):
        Events(**fields, height=2, width=2)  # validation runs the same checks
