"""Events in ROS bags: ROS 1 ``.bag``, ROS 2 bags (sqlite3 ``.db3`` or ``.mcap``), read with ``rosbags``.

``rosbags`` (Apache-2.0, pure Python; optional extra ``pip install evo_toolkit[cameras]``) opens
the bag and lists its topics; the event messages are decoded here:

* ``dvs_msgs/EventArray`` (RPG's ROS driver) and ``prophesee_event_msgs/EventArray`` (Prophesee's
  wrapper): ``header, uint32 height, uint32 width, Event[] events`` with
  ``Event = uint16 x, uint16 y, time ts, bool polarity``. The array is parsed straight from the
  serialised bytes with numpy (ROS 1: packed, 13 bytes per event; ROS 2 CDR: aligned fields), not
  event by event.
* ``event_camera_msgs/EventPacket`` (``event_camera_codecs``): ``height``, ``width``,
  ``time_base``, ``encoding`` and a byte payload, decoded by
  :class:`~evo_toolkit.formats.cameras.event_packet.PacketDecoder` (evt3, libcaer_cmp, libcaer,
  mono, trigger); its former name ``event_array_msgs/EventArray`` is read alike.

Times: EventArray events carry ROS times (µs = sec x 10^6 + nsec // 1000); EventPacket events carry
the sensor time the codecs define (ns, floored to µs).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from evo_toolkit.formats.cameras._common import CameraReader, EventChunk, require_module
from evo_toolkit.formats.cameras.aedat4 import library_errors
from evo_toolkit.formats.cameras.event_packet import PacketDecoder
from evo_toolkit.utils.errors import DataFormatError

__all__ = ["RosbagReader", "EVENT_MSGTYPES", "MSG_DEFINITIONS", "event_typestore"]

_EVENT = "uint16 x\nuint16 y\nbuiltin_interfaces/Time ts\nbool polarity\n"
_ARRAY = "std_msgs/Header header\nuint32 height\nuint32 width\n{pkg}/Event[] events\n"
_PACKET = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nuint64 seq\nuint64 time_base\n"
    "string encoding\nbool is_bigendian\nuint8[] events\n"
)
#: ROS 2 message definitions of the event messages (registered in a rosbags typestore).
MSG_DEFINITIONS: dict[str, str] = {
    "dvs_msgs/msg/Event": _EVENT,
    "dvs_msgs/msg/EventArray": _ARRAY.format(pkg="dvs_msgs"),
    "prophesee_event_msgs/msg/Event": _EVENT,
    "prophesee_event_msgs/msg/EventArray": _ARRAY.format(pkg="prophesee_event_msgs"),
    "event_camera_msgs/msg/EventPacket": _PACKET,
    "event_array_msgs/msg/EventArray": _PACKET,
}
#: message types holding an encoded payload (``event_array_msgs`` is the package's former name)
PACKET_MSGTYPES = ("event_camera_msgs/msg/EventPacket", "event_array_msgs/msg/EventArray")
EVENT_MSGTYPES = ("dvs_msgs/msg/EventArray", "prophesee_event_msgs/msg/EventArray", *PACKET_MSGTYPES)
#: events gathered before a chunk is handed out
CHUNK_EVENTS = 1 << 20


def event_typestore(ros1: bool = False) -> Any:
    """A rosbags typestore (ROS 2 Humble, or ROS 1 Noetic) with the event messages registered.

    The ROS 1 store's ``std_msgs/Header`` has the ``seq`` field ROS 1 bags serialise; use it to
    write ROS 1 bags.
    """
    typesys = require_module("rosbags.typesys", "ROS bags")
    store = typesys.get_typestore(typesys.Stores.ROS1_NOETIC if ros1 else typesys.Stores.ROS2_HUMBLE)
    types: dict = {}
    for name, text in MSG_DEFINITIONS.items():
        if ros1:
            text = text.replace("builtin_interfaces/Time", "time").replace("std_msgs/Header", "Header")
        types.update(typesys.get_types_from_msg(text, name))
    store.register(types)
    return store


def _bag_paths(path: Path) -> list[Path]:
    """What rosbags' AnyReader opens: a ROS 1 file, or a ROS 2 bag folder (a lone .db3/.mcap too)."""
    if path.is_dir() or path.suffix == ".bag":
        return [path]
    if path.suffix in (".db3", ".mcap"):
        return [path.parent if (path.parent / "metadata.yaml").is_file() else path]
    return [path]


# ------------------------------------------------------------------------------ EventArray parsing
def _align(off: int, a: int, origin: int) -> int:
    return off + (-(off - origin) % a)


def parse_event_array(raw: bytes | memoryview, cdr: bool, where: str) -> tuple[int, int, EventChunk]:
    """``(height, width, events)`` of one serialised ``dvs_msgs``/``prophesee_event_msgs`` EventArray.

    Args:
        raw: the message bytes (ROS 1 serialisation, or CDR with its 4-byte encapsulation header).
        cdr: ``True`` for ROS 2 CDR.
        where: named in errors.

    Raises:
        DataFormatError: a message shorter than its fields say.
    """
    buf = bytes(raw)
    n_bytes = len(buf)

    def need(end: int, what: str) -> None:
        if end > n_bytes:
            raise DataFormatError(
                f"{where}: EventArray message of {n_bytes} bytes ends inside {what} (needs {end}); truncated"
            )

    if cdr:
        need(4, "the CDR encapsulation header")
        if buf[1] not in (0, 1):
            raise DataFormatError(
                f"{where}: CDR encapsulation id {buf[1]}, expected 0 (big) or 1 (little endian)"
            )
        e = "<" if buf[1] == 1 else ">"
        origin = off = 4
        off += 8  # int32 sec, uint32 nanosec
        need(off + 4, "header.frame_id")
        slen = int(np.frombuffer(buf, e + "u4", 1, off)[0])
        off += 4 + slen
        off = _align(off, 4, origin)
    else:
        e, origin, off = "<", 0, 12  # uint32 seq, time stamp
        need(off + 4, "header.frame_id")
        slen = int(np.frombuffer(buf, e + "u4", 1, off)[0])
        off += 4 + slen
    need(off + 12, "height, width and the event count")
    height, width, count = (int(v) for v in np.frombuffer(buf, e + "u4", 3, off))
    off += 12

    # field offsets of one element: x u16, y u16, sec u32 (int32 in ROS 2), nsec u32, polarity u8
    def element(s: int) -> tuple[list[int], int]:
        if not cdr:
            return [s, s + 2, s + 4, s + 8, s + 12], s + 13
        xo = _align(s, 2, origin)
        so = _align(xo + 4, 4, origin)
        return [xo, xo + 2, so, so + 4, so + 8], so + 9

    fields0, end0 = element(off)
    fields1, end1 = element(end0)
    fields2, _ = element(end1)
    stride = fields2[0] - fields1[0]
    if count == 0:
        return height, width, EventChunk.empty()
    last_end = end0 if count == 1 else fields1[0] + (count - 2) * stride + (end1 - fields1[0])
    need(last_end, f"event {count - 1} of {count}")
    names = ("x", "y", "sec", "nsec", "p")
    kinds = ("u2", "u2", "i4" if cdr else "u4", "u4", "u1")
    cols: dict[str, np.ndarray] = {}
    for k, (name, kind) in enumerate(zip(names, kinds)):
        first = np.frombuffer(buf, e + kind, 1, fields0[k])
        if count > 1:
            rel = fields1[k] - fields1[0]
            rest = np.ndarray((count - 1,), e + kind, buf, fields1[0] + rel, (stride,))
            cols[name] = np.concatenate([first, rest])
        else:
            cols[name] = first.copy()
    t = cols["sec"].astype(np.int64) * 1_000_000 + cols["nsec"].astype(np.int64) // 1000
    chunk = EventChunk(
        x=cols["x"].astype(np.int32),
        y=cols["y"].astype(np.int32),
        t=t,
        p=np.where(cols["p"] != 0, 1, -1).astype(np.int8),
    )
    return height, width, chunk


class RosbagReader(CameraReader):
    """Event messages of one topic of a ROS 1 or ROS 2 bag, streamed message by message.

    Args:
        path: a ROS 1 ``.bag``, a ROS 2 bag folder (with ``metadata.yaml``), or its ``.db3`` /
            ``.mcap`` file.
        height, width: checked against the messages' ``height``/``width`` (used when those are 0).
        topic: the event topic; default the only topic of an event message type.

    Raises:
        MissingExtraError: ``rosbags`` is not installed.
        DataFormatError: an unreadable bag, no (or several) event topics, a malformed message.
    """

    format_name = "ROS bag"

    def _read_header(self, topic: str | None = None) -> tuple[int, int] | None:
        """Choose the event topic; the size its first message states (see the class)."""
        self._highlevel = require_module("rosbags.highlevel", "ROS bags", self.path)
        self._store = event_typestore()
        reader = self._open()
        try:
            topics = {c.topic: c.msgtype for c in reader.connections}
            ev_topics = {k: v for k, v in topics.items() if v in EVENT_MSGTYPES}
            if topic is None:
                if len(ev_topics) != 1:
                    raise DataFormatError(
                        f"{self.path}: {len(ev_topics)} event topics ({sorted(ev_topics) or 'none'}) among "
                        f"{sorted(topics)}; expected one of type {', '.join(EVENT_MSGTYPES)} "
                        "(pass the topic to choose)"
                    )
                topic = next(iter(ev_topics))
            elif topic not in ev_topics:
                raise DataFormatError(
                    f"{self.path}: topic {topic!r} is not an event topic; event topics: {sorted(ev_topics)}"
                )
            self.topic = topic
            self.msgtype = ev_topics[topic]
            self.is_ros2 = bool(getattr(reader, "is2", True))
            first = next(self._messages(reader), None)
        finally:
            reader.close()
        size = None
        if first is not None and first[0] > 0 and first[1] > 0:
            size = (first[0], first[1])
        return size

    def _open(self) -> Any:
        with library_errors(self.path, "ROS bag"):
            reader = self._highlevel.AnyReader(_bag_paths(self.path), default_typestore=self._store)
            reader.open()
        return reader

    def _messages(self, reader: Any) -> Iterator[tuple[int, int, EventChunk]]:
        """``(height, width, chunk)`` per message (EventPacket times converted to µs)."""
        where = f"{self.path} [{self.topic}]"
        conns = [c for c in reader.connections if c.topic == self.topic]
        decoder = PacketDecoder(where)
        cdr = self.is_ros2
        with library_errors(self.path, "ROS bag"):
            for k, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
                if self.msgtype in PACKET_MSGTYPES:
                    msg = reader.deserialize(raw, conn.msgtype)
                    c = decoder.decode(msg.encoding, msg.events, msg.time_base, bool(msg.is_bigendian))
                    c.t = c.t // 1000
                    if c.triggers is not None:
                        c.triggers["t"] //= 1000
                    yield int(msg.height), int(msg.width), c
                else:
                    yield parse_event_array(raw, cdr, f"{where} message {k}")

    def _iter_raw(self) -> Iterator[EventChunk]:
        reader = self._open()
        try:
            pending: list[EventChunk] = []
            n = 0
            for _, _, c in self._messages(reader):
                if c.triggers is not None and len(c.triggers) and not len(c):
                    yield c
                    continue
                pending.append(c)
                n += len(c)
                if n >= CHUNK_EVENTS:
                    yield EventChunk.concat(pending)
                    pending, n = [], 0
            if pending:
                yield EventChunk.concat(pending)
        finally:
            reader.close()
