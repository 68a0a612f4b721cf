"""Camera-format readers fed with mutated and truncated files: a named error or a valid stream."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evo_toolkit.events.types import Events
from evo_toolkit.formats.cameras import open_events
from evo_toolkit.formats.cameras.event_packet import ENCODINGS, PacketDecoder
from evo_toolkit.utils.errors import DataFormatError

from .counter import count_case

FUZZ = settings(
    max_examples=120,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def _valid_read(path: Path, **kw) -> None:
    """Either a DataFormatError, or every chunk satisfies the Events conventions."""
    try:
        reader = open_events(path, **kw)
        for ev in reader.iter_chunks(chunk_events=500):
            Events(ev.x, ev.y, ev.t, ev.p, ev.height, ev.width)  # validates
    except DataFormatError:
        pass


def _mutations():
    edit = st.tuples(st.floats(0, 1), st.integers(0, 255))
    return st.tuples(st.lists(edit, max_size=8), st.one_of(st.none(), st.floats(0, 1)))


def _mutate(data: bytes, mutation) -> bytes:
    edits, cut = mutation
    b = bytearray(data)
    for where, value in edits:
        if b:
            b[min(len(b) - 1, int(where * len(b)))] = value
    if cut is not None:
        b = b[: int(cut * len(b))]
    return bytes(b)


@pytest.fixture(scope="module")
def samples(tmp_path_factory) -> dict[str, bytes]:
    from formats.cameras.encoders import evt2_words, evt3_words, evt21_words, write_dat, write_raw

    d = tmp_path_factory.mktemp("camera_samples")
    rng = np.random.default_rng(0)
    n = 300
    x, y, t, p = (
        rng.integers(0, 64, n),
        rng.integers(0, 48, n),
        np.sort(rng.integers(0, 50_000_000, n)),
        rng.choice([-1, 1], n),
    )
    head = "format {};height=48;width=64"
    out = {
        "evt3": write_raw(d / "a.raw", evt3_words(x, y, t, p), head.format("EVT3")).read_bytes(),
        "evt2": write_raw(d / "b.raw", evt2_words(x, y, t, p), head.format("EVT2")).read_bytes(),
        "evt21": write_raw(d / "c.raw", evt21_words(x, y, t, p), head.format("EVT21")).read_bytes(),
        "dat": write_dat(d / "d.dat", x, y, t, p, 48, 64).read_bytes(),
        "txt": (
            "64 48\n" + "".join(f"{a / 1e6:.6f} {b} {c} {int(e > 0)}\n" for a, b, c, e in zip(t, x, y, p))
        ).encode(),
    }
    try:
        import faery

        ev = np.zeros(n, faery.EVENTS_DTYPE)
        ev["t"], ev["x"], ev["y"], ev["on"] = t, x, y, p > 0
        faery.events_stream_from_array(ev, dimensions=(64, 48)).to_file(
            d / "e.aedat4", compression=("lz4", 1)
        )
        out["aedat4"] = (d / "e.aedat4").read_bytes()
    except ImportError:
        pass
    if importlib.util.find_spec("rosbags") is not None:
        from formats.cameras.test_rosbag import _array_msgs, _write

        for storage in ("ros1", "mcap", "sqlite3"):
            path = _write(d / f"bag_{storage}", storage, "/ev", "dvs_msgs/msg/EventArray",
                          _array_msgs("dvs_msgs", x % 64, y % 48, t, p, [100, 200]))  # fmt: skip
            files = [path] if path.is_file() else sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3"))
            out[f"bag_{storage}"] = files[0].read_bytes()
    return out


SUFFIX = {"evt3": ".raw", "evt2": ".raw", "evt21": ".raw", "dat": ".dat", "txt": ".txt", "aedat4": ".aedat4",
          "bag_ros1": ".bag", "bag_mcap": ".mcap", "bag_sqlite3": ".db3"}  # fmt: skip


@pytest.mark.parametrize("kind", list(SUFFIX))
@FUZZ
@given(mutation=_mutations())
def test_mutated_file_gives_named_error_or_valid_events(tmp_path, samples, kind, mutation):
    if kind not in samples:
        pytest.skip(f"no writer for {kind}")
    count_case(f"camera {kind}")
    path = tmp_path / f"f{SUFFIX[kind]}"
    path.write_bytes(_mutate(samples[kind], mutation))
    _valid_read(
        path, **({"height": 48, "width": 64} if kind.startswith("bag") is False and kind != "aedat4" else {})
    )


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["evt3", "evt2", "evt21", "dat", "txt"])
@settings(FUZZ, max_examples=1500)
@given(mutation=_mutations())
def test_mutated_file_many(tmp_path, samples, kind, mutation):
    count_case(f"camera {kind}")
    path = tmp_path / f"f{SUFFIX[kind]}"
    path.write_bytes(_mutate(samples[kind], mutation))
    _valid_read(path, height=48, width=64)


@FUZZ
@given(encoding=st.sampled_from(ENCODINGS), payloads=st.lists(st.binary(max_size=256), max_size=4),
       time_base=st.integers(0, 2**62))  # fmt: skip
def test_event_packet_payloads(encoding, payloads, time_base):
    count_case("event packet payloads")
    dec = PacketDecoder("fuzz")
    for payload in payloads:
        try:
            c = dec.decode(encoding, payload, time_base)
        except DataFormatError:
            continue
        assert c.x.shape == c.y.shape == c.t.shape == c.p.shape
        assert set(np.unique(c.p).tolist()) <= {-1, 1}
