"""The payload encodings of ``event_camera_msgs/EventPacket`` (ROS ``event_camera_codecs``).

No Python package decodes these, so they are written here from the codecs' published layouts
(``docs/camera_formats.md``), vectorised. A packet carries ``encoding``, ``time_base`` and a byte
string ``events``; times come out in nanoseconds of the sensor clock, like the codecs:

* ``evt3``: a Prophesee EVT 3.0 word stream (16-bit), continued from packet to packet (the decoder
  keeps its state; ``time_base`` is not used); µs x 1000.
* ``libcaer_cmp``: 16-bit words, code in bits 15..12: ``TIME_HIGH`` (0, 12 bits << 12),
  ``TIME_LOW`` (1, 12 bits), ``ADDR_X`` (2, sets x), ``ADDR_Y`` (3: one event at the current x,
  11-bit y, polarity bit 11), ``VECT_BASE_Y`` (4: y base and polarity), ``VECT_8`` (5: 8-bit mask
  of rows ``base + i``, then base += 8). Time = (offset + ``time_base``) x 1000 with the packet's
  µs offset ``high | low`` (reset at each packet); x, polarity and the vector base carry over.
* ``libcaer``: 8-byte records ``uint32 data, int32 µs``: x = data bits 31..17, y = 16..2,
  polarity = bit 1; time = ``time_base`` + µs x 1000, +2^31 µs when the µs counter rolls over
  inside the packet.
* ``mono``: 8-byte words: time = ``time_base`` + bits 31..0, x = 47..32, y = 62..48, polarity =
  bit 63.
* ``trigger``: 8-byte words: time = ``time_base`` + bits 31..0, id = 62..48, edge = bit 63 (no CD
  events).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evo_toolkit.formats.cameras._common import TRIGGER_DTYPE, EventChunk
from evo_toolkit.formats.cameras.prophesee import Evt3Decoder, _ffill
from evo_toolkit.utils.errors import DataFormatError

__all__ = ["PacketDecoder", "ENCODINGS"]

ENCODINGS = ("evt3", "libcaer_cmp", "libcaer", "mono", "trigger")


class PacketDecoder:
    """Decode the ``events`` bytes of successive EventPacket messages of one topic.

    Args:
        where: file (and topic) named in errors.

    ``decode`` returns an :class:`EventChunk` whose ``t`` is in **nanoseconds** (callers convert).
    """

    def __init__(self, where: str | Path = "<packet>") -> None:
        self.where = str(where)
        self.encoding: str | None = None
        self._evt3_decoder: Evt3Decoder | None = None
        # libcaer_cmp state carried between packets
        self._x = 0
        self._pol = 0
        self._base_y = 0
        self.packets = 0

    def decode(
        self, encoding: str, payload: np.ndarray | bytes, time_base: int, bigendian: bool = False
    ) -> EventChunk:
        """Decode one packet's payload (see the module docstring for the encodings)."""
        if self.encoding is None:
            self.encoding = encoding
        elif encoding != self.encoding:
            raise DataFormatError(
                f"{self.where}: packet {self.packets} has encoding {encoding!r}, earlier ones "
                f"{self.encoding!r}; "
                "expected one encoding per topic"
            )
        if encoding not in ENCODINGS:
            raise DataFormatError(
                f"{self.where}: packet {self.packets}: encoding {encoding!r} unknown; expected one of "
                f"{ENCODINGS}"
            )
        if bigendian:
            raise DataFormatError(
                f"{self.where}: packet {self.packets}: is_bigendian is set; only little-endian payloads "
                "are decoded"
            )
        buf = np.frombuffer(
            bytes(payload) if not isinstance(payload, np.ndarray) else payload.tobytes(), np.uint8
        )
        word = 2 if encoding in ("evt3", "libcaer_cmp") else 8
        if buf.size % word:
            raise DataFormatError(
                f"{self.where}: packet {self.packets}: {buf.size} payload bytes, expected a multiple "
                f"of {word} for {encoding!r} (truncated packet)"
            )
        tb = int(time_base)
        out = getattr(self, "_" + encoding)(buf, tb)
        self.packets += 1
        return out

    # ------------------------------------------------------------------ encodings
    def _evt3(self, buf: np.ndarray, tb: int) -> EventChunk:
        if self._evt3_decoder is None:
            self._evt3_decoder = Evt3Decoder(self.where)
        c = self._evt3_decoder.decode(buf.view("<u2"))
        c.t = c.t * 1000
        if c.triggers is not None:
            c.triggers["t"] *= 1000
        return c

    def _libcaer_cmp(self, buf: np.ndarray, tb: int) -> EventChunk:
        w = buf.view("<u2").astype(np.int64)
        if w.size == 0:
            return EventChunk.empty()
        code = w >> 12
        bad = code > 5
        if bad.any():
            i = int(np.argmax(bad))
            raise DataFormatError(
                f"{self.where}: packet {self.packets}: libcaer_cmp word {i} has code {int(code[i])}, "
                "expected 0..5"
            )
        is_th, is_tl, is_x = code == 0, code == 1, code == 2
        high = _ffill(is_th, (w[is_th] & 0xFFF) << 12, 0)
        low = _ffill(is_tl, w[is_tl] & 0xFFF, 0)
        t = ((high | low) + tb) * 1000
        x = _ffill(is_x, w[is_x] & 0x7FF, self._x)
        is_base = code == 4
        inc = np.where(code == 5, 8, 0)
        cum_incl = np.cumsum(inc)
        cum_excl = cum_incl - inc
        bp = np.flatnonzero(is_base)
        anchor = _ffill(is_base, (w[bp] & 0x7FF) - cum_excl[bp], self._base_y)
        pol = _ffill(is_base, (w[bp] >> 11) & 1, self._pol)
        sp = np.flatnonzero(code == 3)
        vp = np.flatnonzero(code == 5)
        bits = ((w[vp, None] & 0xFF) >> np.arange(8)) & 1
        r, c = np.nonzero(bits)
        vword = vp[r]
        keys = np.concatenate([sp * 16, vword * 16 + c])
        order = np.argsort(keys, kind="stable")
        word = np.concatenate([sp, vword])[order]
        y = np.concatenate([w[sp] & 0x7FF, anchor[vword] + cum_excl[vword] + c])[order]
        p = np.concatenate([(w[sp] >> 11) & 1, pol[vword]])[order]
        self._x = int(x[-1])
        self._base_y = int(anchor[-1] + cum_incl[-1])
        self._pol = int(pol[-1])
        return EventChunk(x=x[word], y=y, t=t[word], p=(p * 2 - 1).astype(np.int8))

    def _libcaer(self, buf: np.ndarray, tb: int) -> EventChunk:
        rec = buf.view("<u4").reshape(-1, 2)
        data = rec[:, 0].astype(np.int64)
        ts = rec[:, 1].view("<i4").astype(np.int64)
        prev = np.empty_like(ts)
        if ts.size:
            prev[0] = 0
            prev[1:] = ts[:-1]
        rollovers = np.cumsum(ts < prev)
        t = tb + (ts + rollovers * (1 << 31)) * 1000
        return EventChunk(
            x=(data >> 17) & 0x7FFF,
            y=(data >> 2) & 0x7FFF,
            t=t,
            p=np.where((data >> 1) & 1, 1, -1).astype(np.int8),
        )

    def _mono(self, buf: np.ndarray, tb: int) -> EventChunk:
        w = buf.view("<u8")
        t = tb + (w & np.uint64(0xFFFFFFFF)).astype(np.int64)
        return EventChunk(
            x=((w >> np.uint64(32)) & np.uint64(0xFFFF)).astype(np.int64),
            y=((w >> np.uint64(48)) & np.uint64(0x7FFF)).astype(np.int64),
            t=t,
            p=np.where(w >> np.uint64(63), 1, -1).astype(np.int8),
        )

    def _trigger(self, buf: np.ndarray, tb: int) -> EventChunk:
        w = buf.view("<u8")
        c = EventChunk.empty()
        trig = np.empty(w.size, TRIGGER_DTYPE)
        trig["t"] = tb + (w & np.uint64(0xFFFFFFFF)).astype(np.int64)
        trig["id"] = ((w >> np.uint64(48)) & np.uint64(0x7FFF)).astype(np.uint8)
        trig["value"] = (w >> np.uint64(63)).astype(np.uint8)
        c.triggers = trig
        return c
