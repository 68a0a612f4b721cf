from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402

from evo_toolkit.formats.cameras import open_events  # noqa: E402
from evo_toolkit.formats.cameras.event_packet import PacketDecoder  # noqa: E402
from evo_toolkit.formats.cameras.rosbag import RosbagReader, event_typestore  # noqa: E402
from evo_toolkit.utils.errors import DataFormatError  # noqa: E402

from .encoders import evt3_words, libcaer_cmp_words, libcaer_records, mono_words  # noqa: E402

STORAGES = ("ros1", "sqlite3", "mcap")
H, W = 180, 240


def _events(n: int, seed: int, t0: int = 1_600_000_000_000_000):
    rng = np.random.default_rng(seed)
    t = t0 + np.cumsum(rng.integers(0, 50, n))
    return rng.integers(0, W, n), rng.integers(0, H, n), t, rng.choice([-1, 1], n)


def _write(path: Path, storage: str, topic: str, msgtype: str, msgs: list) -> Path:
    if storage == "ros1":
        store = event_typestore(ros1=True)
        path = path.with_suffix(".bag")
        with Writer1(path) as w:
            conn = w.add_connection(topic, msgtype, typestore=store)
            for i, m in enumerate(msgs):
                w.write(conn, i + 1, store.serialize_ros1(m(store), msgtype))
        return path
    store = event_typestore()
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer2(path, version=9, storage_plugin=plugin) as w:
        conn = w.add_connection(topic, msgtype, typestore=store)
        for i, m in enumerate(msgs):
            w.write(conn, i + 1, store.serialize_cdr(m(store), msgtype))
    return path


def _header(store, k: int):
    T = store.types["builtin_interfaces/msg/Time"]
    Hd = store.types["std_msgs/msg/Header"]
    kw = {"seq": k} if "seq" in Hd.__dataclass_fields__ else {}
    return Hd(stamp=T(sec=k, nanosec=0), frame_id="camera" * (k % 3), **kw), T


def _array_msgs(pkg: str, x, y, t, p, splits):
    def make(i0: int, i1: int, k: int):
        def build(store):
            Ev = store.types[f"{pkg}/msg/Event"]
            Arr = store.types[f"{pkg}/msg/EventArray"]
            header, T = _header(store, k)

            def ts(i: int):
                return T(sec=int(t[i] // 10**6), nanosec=int(t[i] % 10**6) * 1000 + 999)

            events = [Ev(x=int(x[i]), y=int(y[i]), ts=ts(i), polarity=bool(p[i] > 0)) for i in range(i0, i1)]
            return Arr(header=header, height=H, width=W, events=events)

        return build

    bounds = [0, *splits, len(t)]
    return [make(a, b, k) for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:]))]


def _packet_msgs(encoding: str, payloads: list[bytes], time_bases: list[int], msgtype: str):
    def make(payload: bytes, tb: int, k: int):
        def build(store):
            Pk = store.types[msgtype]
            header, _ = _header(store, k)
            return Pk(
                header=header, height=H, width=W, seq=k, time_base=tb, encoding=encoding, is_bigendian=False,
                events=np.frombuffer(payload, np.uint8),
            )  # fmt: skip

        return build

    return [make(pl, tb, k) for k, (pl, tb) in enumerate(zip(payloads, time_bases))]


def _assert_same(ev, x, y, t, p):
    np.testing.assert_array_equal(ev.t.numpy(), t)
    np.testing.assert_array_equal(ev.x.numpy(), x)
    np.testing.assert_array_equal(ev.y.numpy(), y)
    np.testing.assert_array_equal(ev.p.numpy(), p)


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("pkg", ["dvs_msgs", "prophesee_event_msgs"])
def test_event_array_read_back(tmp_path, storage, pkg):
    x, y, t, p = _events(300, 1)
    msgs = _array_msgs(pkg, x, y, t, p, splits=[0, 1, 120, 121])  # empty and one-event messages too
    path = _write(tmp_path / "bag", storage, "/cam/events", f"{pkg}/msg/EventArray", msgs)
    reader = open_events(path)
    assert isinstance(reader, RosbagReader) and reader.sensor_size == (H, W)
    _assert_same(reader.read(), x, y, t, p)


def _packets(encoding: str, x, y, t_us, p, splits):
    """(payloads, time_bases, expected t µs) of one topic, built from the codecs' layouts."""
    bounds = [0, *splits, len(t_us)]
    payloads, bases = [], []
    if encoding == "evt3":
        sensor = t_us - t_us[0] + 5
        words = evt3_words(x, y, sensor, p)
        cut = np.linspace(0, len(words), len(bounds)).astype(int)
        payloads = [words[a:b].tobytes() for a, b in zip(cut[:-1], cut[1:])]
        return payloads, [0] * len(payloads), sensor
    for a, b in zip(bounds[:-1], bounds[1:]):
        base_us = int(t_us[a]) if b > a else 0
        if encoding == "libcaer_cmp":  # time_base in µs, offsets in the packet
            payloads.append(libcaer_cmp_words(x[a:b], y[a:b], t_us[a:b] - base_us, p[a:b]).tobytes())
            bases.append(base_us)
        elif encoding == "libcaer":  # time_base in ns = host time; int32 µs counter
            counter = t_us[a:b] % (1 << 31)
            base_ns = (base_us - int(counter[0]) if b > a else 0) * 1000
            payloads.append(libcaer_records(x[a:b], y[a:b], counter, p[a:b]).tobytes())
            bases.append(base_ns)
        else:  # mono: ns offset from time_base
            payloads.append(mono_words(x[a:b], y[a:b], (t_us[a:b] - base_us) * 1000, p[a:b]).tobytes())
            bases.append(base_us * 1000)
    return payloads, bases, t_us


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("encoding", ["evt3", "libcaer_cmp", "libcaer", "mono"])
def test_event_packet_read_back(tmp_path, storage, encoding):
    x, y, t, p = _events(400, 2)
    payloads, bases, want_t = _packets(encoding, x, y, t, p, splits=[0, 150, 151, 300])
    msgs = _packet_msgs(encoding, payloads, bases, "event_camera_msgs/msg/EventPacket")
    path = _write(
        tmp_path / "bag", storage, "/event_camera/events", "event_camera_msgs/msg/EventPacket", msgs
    )
    _assert_same(open_events(path).read(), x, y, want_t, p)


def test_libcaer_cmp_vectors_and_trigger_packets():
    dec = PacketDecoder()
    words = np.array([0x0001, 0x1005, 0x2007, 0x4809, 0x5081, 0x5001, 0x300B], "<u2")
    c = dec.decode("libcaer_cmp", words.tobytes(), time_base=100)
    t = ((1 << 12) | 5) + 100
    assert c.x.tolist() == [7] * 4 and c.y.tolist() == [9, 16, 17, 11]
    assert c.t.tolist() == [t * 1000] * 4 and c.p.tolist() == [1, 1, 1, -1]
    trig = PacketDecoder().decode("trigger", np.array([(1 << 63) | (3 << 48) | 42], "<u8").tobytes(), 1000)
    assert trig.triggers["t"].tolist() == [1042] and trig.triggers["id"].tolist() == [3]
    assert trig.triggers["value"].tolist() == [1] and len(trig) == 0


def test_libcaer_rollover_inside_packet():
    counter = np.array([2**31 - 2, 1], np.int64)
    c = PacketDecoder().decode("libcaer", libcaer_records([1, 2], [3, 4], counter, [1, -1]).tobytes(), 0)
    assert c.t.tolist() == [(2**31 - 2) * 1000, (2**31 + 1) * 1000]


def test_exception(tmp_path):
    dec = PacketDecoder("bag")
    with pytest.raises(DataFormatError, match="multiple of 8"):
        dec.decode("mono", b"\x00" * 7, 0)
    with pytest.raises(DataFormatError, match="encoding 'foo' unknown"):
        PacketDecoder().decode("foo", b"", 0)
    with pytest.raises(DataFormatError, match="expected one encoding per topic"):
        dec.decode("evt3", b"", 0)
    x, y, t, p = _events(10, 3)
    msgs = _array_msgs("dvs_msgs", x, y, t, p, splits=[5])
    path = _write(tmp_path / "bag", "sqlite3", "/a", "dvs_msgs/msg/EventArray", msgs)
    with pytest.raises(DataFormatError, match="not an event topic"):
        RosbagReader(path, topic="/b")
    with pytest.raises(DataFormatError, match=r"180x240.*200x240"):
        RosbagReader(path, height=200, width=240)


def test_evt3_packets_keep_their_triggers(tmp_path):
    words = np.array([0x8001, 0x6002, 0x0003, 0x2805, 0xA301, 0x6004, 0x2806], "<u2")
    parts = [words[:3].tobytes(), words[3:].tobytes()]
    msgs = _packet_msgs("evt3", parts, [0, 0], "event_camera_msgs/msg/EventPacket")
    path = _write(tmp_path / "bag", "mcap", "/ev", "event_camera_msgs/msg/EventPacket", msgs)
    reader = open_events(path)
    ev = reader.read()
    t0 = (1 << 12) | 2
    assert ev.t.tolist() == [t0, (1 << 12) | 4] and ev.x.tolist() == [5, 6] and ev.y.tolist() == [3, 3]
    trig = np.concatenate(list(reader.iter_triggers()))
    assert trig["t"].tolist() == [t0] and trig["id"].tolist() == [3] and trig["value"].tolist() == [1]
