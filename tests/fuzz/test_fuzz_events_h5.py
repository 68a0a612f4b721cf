"""Fuzz: DSEC-layout ``events.h5`` through ``EventReader`` / ``read_events``, and the atomic ``EventWriter``.

Files are built by hypothesis dataset by dataset (missing datasets, wrong dtypes and shapes, unsorted or
overflowing times, huge offsets, pixels outside the sensor, NaN coordinates, bad ``ms_to_idx``, odd size
attributes) or are valid files cut or overwritten at the byte level.
"""

from __future__ import annotations

import h5py
import numpy as np
import torch
from hypothesis import strategies as st

from evo_toolkit.events import Events
from evo_toolkit.events.h5 import EventReader, EventWriter, read_events, write_events

from .harness import fuzz_tests, mutate_bytes, no_new_files, run_case

_DTYPES = ["uint16", "int16", "uint8", "int32", "int64", "uint32", "uint64", "float32", "float64", "bool"]


def _values(draw, dtype: str, n: int, lo: int, hi: int) -> np.ndarray:
    if dtype == "bool":
        return np.asarray(draw(st.lists(st.booleans(), min_size=n, max_size=n)), dtype=bool)
    info_lo, info_hi = (
        (np.iinfo(dtype).min, np.iinfo(dtype).max) if np.dtype(dtype).kind in "iu" else (-(2**40), 2**40)
    )
    ints = st.integers(max(lo, int(info_lo)), min(hi, int(info_hi)))
    if np.dtype(dtype).kind == "f":
        el = st.one_of(ints.map(float), st.sampled_from([np.nan, np.inf, -np.inf, 0.5, -0.0]))
        return np.asarray(draw(st.lists(el, min_size=n, max_size=n)), dtype=dtype)
    return np.asarray(draw(st.lists(ints, min_size=n, max_size=n)), dtype=dtype)


@st.composite
def _h5_file(draw) -> dict:
    n = draw(st.integers(0, 40))
    h = draw(st.sampled_from([4, 8, 17]))
    w = draw(st.sampled_from([4, 8, 33]))
    spec: dict = {"attrs": {}, "root": draw(st.sampled_from(["events", "events", "events", "/"]))}
    if draw(st.booleans()):
        spec["attrs"]["height"] = draw(st.sampled_from([h, h, 0, -3, 2**40, 1.5, "480"]))
        spec["attrs"]["width"] = draw(st.sampled_from([w, w, 0, -3, 2**40, 2.5, "640"]))
    fields = {}
    for k in "xypt":
        if draw(st.integers(0, 9)) == 0:
            continue  # missing dataset
        default = {"x": "uint16", "y": "uint16", "p": "uint8", "t": "uint32"}[k]
        dtype = draw(st.sampled_from([default] * 4 + _DTYPES))
        m = n if draw(st.integers(0, 7)) else draw(st.integers(0, 45))  # mismatched length now and then
        if k == "x":
            v = _values(draw, dtype, m, -3, w + 3)
        elif k == "y":
            v = _values(draw, dtype, m, -3, h + 3)
        elif k == "p":
            v = _values(draw, dtype, m, -2, 3)
        else:
            start = draw(st.sampled_from([0, 5, 2**32 - 2000, 2**31]))
            steps = draw(st.lists(st.integers(-50, 3000), min_size=m, max_size=m))
            v = np.asarray(start + np.cumsum(steps, dtype=np.int64), dtype=np.int64)
            if np.dtype(dtype).kind in "iu":
                info = np.iinfo(dtype)
                v = np.clip(v, info.min, info.max)
            v = v.astype(dtype)
        if draw(st.integers(0, 15)) == 0:
            v = v.reshape(-1, 1) if v.size else np.zeros((0, 2), dtype)  # wrong rank
        fields[k] = v
    spec["fields"] = fields
    if draw(st.booleans()):
        spec["t_offset"] = draw(st.sampled_from([0, 10**9, 2**62, -(2**62), 2**63 - 1, -(2**63)]))
    ms_kind = draw(st.sampled_from(["exact", "exact", "none", "random", "empty", "2d"]))
    spec["ms_kind"] = ms_kind
    if ms_kind == "random":
        spec["ms_to_idx"] = np.asarray(draw(st.lists(st.integers(0, 60), max_size=8)), dtype=np.uint64)
    spec["window"] = (draw(st.integers(-(2**40), 2**40)), draw(st.integers(0, 10**7)))
    spec["sensor_size"] = draw(st.sampled_from([None, None, (h, w), (1, 1)]))
    return spec


def _write(path, spec) -> None:
    with h5py.File(path, "w") as f:
        for k, v in spec["attrs"].items():
            f.attrs[k] = v
        g = f.require_group("events") if spec["root"] == "events" else f
        for k, v in spec["fields"].items():
            g.create_dataset(k, data=v)
        if "t_offset" in spec:
            f.create_dataset("t_offset", data=np.int64(spec["t_offset"]))
        t = spec["fields"].get("t")
        if spec["ms_kind"] == "exact" and t is not None and t.ndim == 1 and np.dtype(t.dtype).kind in "iu":
            tt = t.astype(np.int64)
            last = int(tt.max()) if tt.size else 0
            if 0 <= last < 10**8 and (tt.size < 2 or (np.diff(tt) >= 0).all()):
                ms = np.searchsorted(tt, np.arange(last // 1000 + 1) * 1000, side="left")
                f.create_dataset("ms_to_idx", data=ms.astype(np.uint64))
        elif spec["ms_kind"] == "random":
            f.create_dataset("ms_to_idx", data=spec["ms_to_idx"])
        elif spec["ms_kind"] == "empty":
            f.create_dataset("ms_to_idx", data=np.zeros(0, np.uint64))
        elif spec["ms_kind"] == "2d":
            f.create_dataset("ms_to_idx", data=np.zeros((2, 2), np.uint64))


def _valid(ev: Events) -> None:
    assert isinstance(ev, Events)
    if len(ev):
        assert bool((ev.t[1:] >= ev.t[:-1]).all())
        assert int(ev.x.min()) >= 0 and int(ev.x.max()) < ev.width
        assert int(ev.y.min()) >= 0 and int(ev.y.max()) < ev.height
        assert set(ev.p.unique().tolist()) <= {-1, 1}


def _read_everything(path, spec) -> int:
    r = EventReader(path, sensor_size=spec["sensor_size"])
    try:
        n = len(r)
        _ = r.sensor_size
        if n:
            _ = r.t_start_us, r.t_end_us
        everything = r.read_all()
        _valid(everything)
        if "fields" in spec:  # a generated file: the read must return exactly what was stored
            fl = spec["fields"]
            np.testing.assert_array_equal(everything.x.numpy(), fl["x"])
            np.testing.assert_array_equal(everything.y.numpy(), fl["y"])
            off = spec.get("t_offset", 0)
            assert everything.t.tolist() == [int(v) + off for v in fl["t"].tolist()]
            assert everything.p.tolist() == [1 if v > 0 else -1 for v in fl["p"].tolist()]
        t0, dt = spec["window"]
        _valid(r.window(t0, t0 + dt))
        if n:
            _valid(r.window(r.t_start_us, r.t_end_us + 1))
        for chunk in r.iter_chunks(7):
            _valid(chunk)
        for _, _, ev in r.iter_windows(max(1, (r.t_end_us - r.t_start_us) // 3 + 1) if n else 1000):
            _valid(ev)
    finally:
        r.close()
    _valid(read_events(path, sensor_size=spec["sensor_size"]))
    return n


def _structural_body(tmp_path_factory, spec) -> None:
    d = tmp_path_factory.getbasetemp() / "fuzz_h5"
    d.mkdir(exist_ok=True)
    f = d / "events.h5"
    _write(f, spec)
    run_case("events h5: generated layout", lambda: _read_everything(f, spec), f)


test_events_h5_layouts, test_events_h5_layouts_slow = fuzz_tests(300, 3000, spec=_h5_file())(_structural_body)


_SEED: dict[str, bytes] = {}


def _seed_bytes(tmp_path_factory, compression) -> bytes:
    key = str(compression)
    if key not in _SEED:
        p = tmp_path_factory.getbasetemp() / f"seed_{key}.h5"
        rng = np.random.default_rng(0)
        n = 300
        ev = Events.from_numpy(
            rng.integers(0, 32, n),
            rng.integers(0, 16, n),
            np.sort(rng.integers(0, 20_000, n)) + 10**9,
            rng.choice([-1, 1], n),
            16,
            32,
        )
        write_events(p, ev, t_offset_us=10**9, compression=compression, chunk_events=64)
        _SEED[key] = p.read_bytes()
    return _SEED[key]


def _bytes_body(tmp_path_factory, compression, data) -> None:
    d = tmp_path_factory.getbasetemp() / "fuzz_h5_bytes"
    d.mkdir(exist_ok=True)
    f = d / "events.h5"
    f.write_bytes(data.draw(mutate_bytes(_seed_bytes(tmp_path_factory, compression))))
    spec = {"window": (10**9, 5000), "sensor_size": None}
    run_case("events h5: corrupted bytes", lambda: _read_everything(f, spec), f)


test_events_h5_bytes, test_events_h5_bytes_slow = fuzz_tests(
    150, 1500, compression=st.sampled_from([None, "blosc-zstd"]), data=st.data()
)(_bytes_body)


@st.composite
def _chunks(draw) -> list[dict]:
    out = []
    for _ in range(draw(st.integers(1, 4))):
        n = draw(st.integers(0, 6))
        out.append(
            {
                "x": draw(st.lists(st.integers(0, 7), min_size=n, max_size=n)),
                "y": draw(st.lists(st.integers(0, 7), min_size=n, max_size=n)),
                "t": draw(st.lists(st.integers(-5, 2**33), min_size=n, max_size=n)),
                "p": draw(st.lists(st.sampled_from([-1, 1]), min_size=n, max_size=n)),
            }
        )
    return out


def _writer_body(tmp_path_factory, chunks, t_offset) -> None:
    """The writer on bad input (time going back across chunks, times beyond uint32 after the offset):
    a named error and no file at all, or a file that reads back what was appended."""
    d = tmp_path_factory.getbasetemp() / "fuzz_h5_writer"
    d.mkdir(exist_ok=True)
    f = d / "out.h5"
    if f.exists():
        f.unlink()

    def write() -> list[Events]:
        appended = []
        with EventWriter(f, height=8, width=8, t_offset_us=t_offset, compression=None) as w:
            for c in chunks:
                order = np.argsort(c["t"], kind="stable")
                ev = Events(
                    x=torch.as_tensor(np.asarray(c["x"], np.int64)[order], dtype=torch.int32),
                    y=torch.as_tensor(np.asarray(c["y"], np.int64)[order], dtype=torch.int32),
                    t=torch.as_tensor(np.asarray(c["t"], np.int64)[order]),
                    p=torch.as_tensor(np.asarray(c["p"], np.int64)[order], dtype=torch.int8),
                    height=8,
                    width=8,
                )
                w.append(ev)
                appended.append(ev)
        return appended

    with no_new_files(d, allowed={"out.h5"}):
        out = run_case("events h5: writer", write, f)
    if out is None:
        assert not f.exists(), "a failed write left a file under the real name"
    else:
        back = read_events(f)
        assert back.t.tolist() == [t for ev in out for t in ev.t.tolist()]


test_events_h5_writer, test_events_h5_writer_slow = fuzz_tests(
    100, 1000, chunks=_chunks(), t_offset=st.sampled_from([0, 0, 3, 2**32])
)(_writer_body)
