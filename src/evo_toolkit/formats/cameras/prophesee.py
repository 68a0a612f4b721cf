"""Prophesee (Metavision) recordings: RAW files in EVT 2.0 / 2.1 / 3.0 and DAT files.

Written from Prophesee's published format descriptions (summarised in ``docs/camera_formats.md``);
every decoder is vectorised numpy over blocks of words, with the decoder state (time base, current
row, vector base...) carried from one block to the next, so files of any length stream in bounded
memory.

* **RAW** files start with ASCII header lines ``% key value`` (``% evt 3.0``,
  ``% format EVT3;height=720;width=1280``, ``% geometry 1280x720``, ``% end``...), then the words.
* **EVT 2.0**: 32-bit words, type in bits 31..28. ``CD_OFF``/``CD_ON`` carry the 6 low bits of the
  timestamp (27..22), x (21..11), y (10..0); ``EVT_TIME_HIGH`` carries the 28 high bits. The
  34-bit time wraps after 2^34 µs (4.8 h) and is unwrapped.
* **EVT 2.1**: 64-bit words (type in 63..60): ``EVT_NEG``/``EVT_POS`` hold 6 low time bits, x
  (53..43, a base), y (42..32) and a 32-bit mask of the pixels ``x + i`` that fired; the IMX636's
  "legacy" word order (the high 32 bits first, header ``endianness=legacy``) is supported.
* **EVT 3.0**: 16-bit words (type in 15..12): ``EVT_ADDR_Y`` sets the row, ``EVT_ADDR_X`` is one
  event, ``VECT_BASE_X`` sets the column base and polarity for ``VECT_12`` / ``VECT_8`` (12 / 8
  pixel masks; the base advances by 12 / 8 after each), ``EVT_TIME_LOW`` / ``EVT_TIME_HIGH`` set
  the 12 low / high bits of a 24-bit µs time base that wraps every 2^24 µs (16.8 s) and is
  unwrapped (a jump back of more than half the range is a wrap).
* **DAT**: ``% `` header lines (``% Width 640``, ``% Height 480``, ``% Version 2``), one byte of
  event type and one of event size (8), then 8-byte records: uint32 µs, uint32 with x (bits
  13..0), y (27..14), polarity (31..28) (version 1, for sensors narrower than 512 px: x 8..0,
  y 16..9, polarity 17). The 32-bit time wraps after 71.6 min and is unwrapped.

Events seen before the first time-high word of a RAW stream have no time base and are skipped (as
Metavision does). External triggers are decoded too (:meth:`CameraReader.iter_triggers`).
"""

from __future__ import annotations

import functools
import os
import re
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import numpy as np

from evo_toolkit.formats.cameras._common import (
    TRIGGER_DTYPE,
    CameraReader,
    EventChunk,
    parse_sensor_size,
    read_blocks,
)
from evo_toolkit.utils.errors import DataFormatError

__all__ = [
    "RawReader",
    "DatReader",
    "Evt2Decoder",
    "Evt21Decoder",
    "Evt3Decoder",
    "read_prophesee_header",
]

#: Largest header accepted (bytes): a longer run of ``%`` lines is a malformed file, not a header.
MAX_HEADER_BYTES = 1 << 20
#: Words decoded per block (EVT3: 512 KiB of data; the decoder's temporaries stay near 30 MB).
BLOCK_WORDS = 1 << 18


def read_prophesee_header(path: Path) -> tuple[dict[str, str], int]:
    """Parse the ``%`` header lines of a RAW or DAT file.

    Returns:
        ``(fields, data_offset)``: lower-cased keys -> values (``"format"``, ``"evt"``,
        ``"geometry"``, ``"width"``, ``"height"``...) and the byte offset of the binary data.

    Raises:
        DataFormatError: a header longer than :data:`MAX_HEADER_BYTES` or a line that is not text.
    """
    fields: dict[str, str] = {}
    offset = 0
    with open(path, "rb") as f:
        while True:
            first = f.read(1)
            if first != b"%":
                break
            line = first + f.readline(MAX_HEADER_BYTES)
            offset += len(line)
            if offset > MAX_HEADER_BYTES or not line.endswith(b"\n"):
                raise DataFormatError(
                    f"{path}: header line at byte {offset - len(line)} is longer than {MAX_HEADER_BYTES} "
                    "bytes or not terminated; expected '% key value' lines ending in a newline"
                )
            try:
                text = line[1:].decode("utf-8").strip()
            except UnicodeDecodeError:
                raise DataFormatError(
                    f"{path}: header line at byte {offset - len(line)} is not text; expected '% key value'"
                ) from None
            if text == "end":
                break
            key, _, value = text.partition(" ")
            fields.setdefault(key.lower(), value.strip())
    return fields, offset


# ---------------------------------------------------------------------------------------- helpers
def _ffill(mask: np.ndarray, values: np.ndarray, initial: int | float) -> np.ndarray:
    """For each position, the value at the last ``mask`` position at or before it (``initial`` if none).

    ``values`` holds one value per ``True`` of ``mask``, in order.
    """
    k = np.cumsum(mask) - 1
    if values.size == 0:
        return np.full(mask.shape[0], initial, dtype=np.int64)
    out = values.astype(np.int64)[np.maximum(k, 0)]
    out[k < 0] = initial
    return out


def _unwrap(values: np.ndarray, last: int | None, wraps: int, period: int) -> tuple[np.ndarray, int]:
    """Unwrap a counter of ``period`` (a drop of more than half the period is one wrap).

    Returns the unwrapped values (``value + wraps * period``) and the wrap count after the last one.
    """
    v = values.astype(np.int64)
    prev = np.empty_like(v)
    if v.size:
        prev[0] = v[0] if last is None else last
        prev[1:] = v[:-1]
    w = wraps + np.cumsum((prev - v) > period // 2)
    return v + w * period, int(w[-1]) if v.size else wraps


def _bad_type(path: Path, fmt: str, word: int, typ: int, offset: int, size: int) -> DataFormatError:
    return DataFormatError(
        f"{path}: {fmt} word {word} (byte {offset + word * size}) has type 0x{typ:X}, which the format does "
        "not define; the file is corrupt or not in this encoding"
    )


def _triggers(t: np.ndarray, ids: np.ndarray, values: np.ndarray) -> np.ndarray:
    out = np.empty(t.shape[0], TRIGGER_DTYPE)
    out["t"], out["id"], out["value"] = t, ids, values
    return out


# ---------------------------------------------------------------------------------------- EVT 3.0
@functools.cache
def _import_evt3_kernel() -> ModuleType | None:
    """Import (and so compile or load from the disk cache) the numba kernel once; ``None`` without numba."""
    try:
        from evo_toolkit.formats.cameras import _evt3_numba
    except ImportError:
        return None
    return _evt3_numba


def _evt3_kernel() -> ModuleType | None:
    """The numba EVT 3.0 kernel module, ``None`` without numba or with ``EVO_TOOLKIT_NUMBA=0``."""
    if os.environ.get("EVO_TOOLKIT_NUMBA", "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    return _import_evt3_kernel()


class Evt3Decoder:
    """Streaming, vectorised EVT 3.0 decoder (state carried between :meth:`decode` calls).

    Args:
        path: file named in errors.
        data_offset: byte offset of the first word in the file (for error messages).
    """

    _KNOWN = np.zeros(16, bool)
    _KNOWN[[0x0, 0x2, 0x3, 0x4, 0x5, 0x6, 0x7, 0x8, 0xA, 0xE, 0xF]] = True

    def __init__(self, path: Path | str = "<buffer>", data_offset: int = 0) -> None:
        self.path = Path(path)
        self.offset = data_offset
        self.words_done = 0
        self.th_last: int | None = None  # last raw 12-bit time high
        self.wraps = 0
        self.th_abs: int | None = None  # unwrapped time high (units of 4096 µs)
        self.tl = 0
        self.y = 0
        self.base_x = 0
        self.pol = 0

    def decode(self, words: np.ndarray) -> EventChunk:
        """Decode a block of little-endian uint16 words into events (µs).

        Runs the compiled kernel (:mod:`~evo_toolkit.formats.cameras._evt3_numba`) when numba is
        available (``EVO_TOOLKIT_NUMBA=0`` disables it), else :meth:`decode_numpy`; both give the
        same events and state.
        """
        kernel = _evt3_kernel()
        if kernel is None or words.shape[0] == 0:
            return self.decode_numpy(words)
        th_abs = -1 if self.th_abs is None else self.th_abs
        state = np.array(
            [
                self.th_last is not None,
                self.th_last or 0,
                self.wraps,
                th_abs,
                self.tl,
                self.y,
                self.base_x,
                self.pol,
            ],
            np.int64,
        )
        out = kernel.decode(np.ascontiguousarray(words, dtype=np.uint16), state)
        if isinstance(out, int):
            typ = int(words[out]) >> 12
            raise _bad_type(self.path, "EVT 3.0", self.words_done + out, typ, self.offset, 2)
        x, y, t, p, tr_t, tr_id, tr_v = out
        self.th_last = int(state[1]) if state[0] else None
        self.wraps = int(state[2])
        self.th_abs = int(state[3]) if state[3] >= 0 else None
        self.tl, self.y, self.base_x, self.pol = (int(v) for v in state[4:8])
        self.words_done += words.shape[0]
        chunk = EventChunk(x=x, y=y, t=t, p=p)
        if tr_t.size:
            chunk.triggers = _triggers(tr_t, tr_id, tr_v)
        return chunk

    def decode_numpy(self, words: np.ndarray) -> EventChunk:
        """The vectorised numpy decoder (the reference of the compiled kernel)."""
        w = words.astype(np.int64)
        n = w.shape[0]
        if n == 0:
            return EventChunk.empty()
        typ = w >> 12
        unknown = ~self._KNOWN[typ]
        if unknown.any():
            i = int(np.argmax(unknown))
            raise _bad_type(self.path, "EVT 3.0", self.words_done + i, int(typ[i]), self.offset, 2)
        is_th = typ == 0x8
        th_abs, self.wraps = _unwrap(w[is_th] & 0xFFF, self.th_last, self.wraps, 1 << 12)
        if th_abs.size:
            self.th_last = int(w[is_th][-1] & 0xFFF)
        high = _ffill(is_th, th_abs, -1 if self.th_abs is None else self.th_abs)
        is_tl = typ == 0x6
        low = _ffill(is_tl, w[is_tl] & 0xFFF, self.tl)
        t = (high << 12) | low
        valid_t = high >= 0
        is_y = typ == 0x0
        y = _ffill(is_y, w[is_y] & 0x7FF, self.y)
        # vector base: VECT_BASE_X sets it, each VECT_12 / VECT_8 advances it by 12 / 8
        is_base = typ == 0x3
        inc = np.where(typ == 0x4, 12, np.where(typ == 0x5, 8, 0))
        cum_incl = np.cumsum(inc)
        cum_excl = cum_incl - inc
        base_pos = np.flatnonzero(is_base)
        base_anchor = _ffill(is_base, (w[base_pos] & 0x7FF) - cum_excl[base_pos], self.base_x)
        pol = _ffill(is_base, (w[base_pos] >> 11) & 1, self.pol)
        # singles
        sp = np.flatnonzero((typ == 0x2) & valid_t)
        # vectors
        vp = np.flatnonzero(((typ == 0x4) | (typ == 0x5)) & valid_t)
        masks = np.where(typ[vp] == 0x4, w[vp] & 0xFFF, w[vp] & 0xFF)
        bits = ((masks[:, None] >> np.arange(12)) & 1).astype(bool)
        r, c = np.nonzero(bits)
        vword = vp[r]
        vx = base_anchor[vword] + cum_excl[vword] + c
        keys = np.concatenate([sp * 16, vword * 16 + c])
        order = np.argsort(keys, kind="stable")
        word = np.concatenate([sp, vword])[order]
        x = np.concatenate([w[sp] & 0x7FF, vx])[order]
        p = np.concatenate([(w[sp] >> 11) & 1, pol[vword]])[order]
        chunk = EventChunk(x=x, y=y[word], t=t[word], p=(p * 2 - 1).astype(np.int8))
        trig = np.flatnonzero((typ == 0xA) & valid_t)
        if trig.size:
            chunk.triggers = _triggers(t[trig], (w[trig] >> 8) & 0xF, w[trig] & 1)
        # carry the state
        self.th_abs = int(high[-1]) if high[-1] >= 0 else None
        self.tl = int(low[-1])
        self.y = int(y[-1])
        self.base_x = int(base_anchor[-1] + cum_incl[-1])
        self.pol = int(pol[-1])
        self.words_done += n
        return chunk


# ---------------------------------------------------------------------------------------- EVT 2.0
class Evt2Decoder:
    """Streaming, vectorised EVT 2.0 decoder (32-bit words; 6 + 28 bit time split)."""

    _KNOWN = np.zeros(16, bool)
    _KNOWN[[0x0, 0x1, 0x8, 0xA, 0xD, 0xE, 0xF]] = True

    def __init__(self, path: Path | str = "<buffer>", data_offset: int = 0) -> None:
        self.path = Path(path)
        self.offset = data_offset
        self.words_done = 0
        self.th_last: int | None = None
        self.wraps = 0
        self.th_abs: int | None = None

    def _types(self, w: np.ndarray, typ: np.ndarray, fmt: str, size: int) -> None:
        unknown = ~self._KNOWN[typ]
        if unknown.any():
            i = int(np.argmax(unknown))
            raise _bad_type(self.path, fmt, self.words_done + i, int(typ[i]), self.offset, size)

    def _high(self, is_th: np.ndarray, th: np.ndarray) -> np.ndarray:
        th_abs, self.wraps = _unwrap(th, self.th_last, self.wraps, 1 << 28)
        if th.size:
            self.th_last = int(th[-1])
        high = _ffill(is_th, th_abs, -1 if self.th_abs is None else self.th_abs)
        self.th_abs = int(high[-1]) if high.size and high[-1] >= 0 else self.th_abs
        return high

    def _times(self, w: np.ndarray, fmt: str, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Type, time (µs) and "after the first time high" of each EVT 2.0 word (EVT 2.1: its high half).

        Raises:
            DataFormatError: for an undefined word type (naming the word's byte offset).
        """
        typ = w >> 28
        self._types(w, typ, fmt, size)
        is_th = typ == 0x8
        high = self._high(is_th, w[is_th] & 0x0FFFFFFF)
        return typ, (high << 6) | ((w >> 22) & 0x3F), high >= 0

    def _add_triggers(
        self, chunk: EventChunk, w: np.ndarray, typ: np.ndarray, t: np.ndarray, ok: np.ndarray
    ) -> EventChunk:
        """``chunk`` with the block's external-trigger words (type 0xA); counts the block's words."""
        trig = np.flatnonzero((typ == 0xA) & ok)
        if trig.size:
            chunk.triggers = _triggers(t[trig], (w[trig] >> 8) & 0x1F, w[trig] & 1)
        self.words_done += w.shape[0]
        return chunk

    def decode(self, words: np.ndarray) -> EventChunk:
        """Decode a block of little-endian uint32 words into events (µs)."""
        w = words.astype(np.int64)
        if w.shape[0] == 0:
            return EventChunk.empty()
        typ, t, ok = self._times(w, "EVT 2.0", 4)
        cd = np.flatnonzero((typ <= 1) & ok)
        chunk = EventChunk(
            x=(w[cd] >> 11) & 0x7FF, y=w[cd] & 0x7FF, t=t[cd], p=(typ[cd] * 2 - 1).astype(np.int8)
        )
        return self._add_triggers(chunk, w, typ, t, ok)


# ---------------------------------------------------------------------------------------- EVT 2.1
class Evt21Decoder(Evt2Decoder):
    """Streaming, vectorised EVT 2.1 decoder (64-bit words, 32-pixel masks).

    Args:
        legacy: the IMX636 word order (the high 32 bits come first, each half little-endian);
            ``False``: one little-endian 64-bit word.
    """

    def __init__(self, path: Path | str = "<buffer>", data_offset: int = 0, legacy: bool = False) -> None:
        super().__init__(path, data_offset)
        self.legacy = legacy

    def words_from_bytes(self, b: bytes) -> np.ndarray:
        """The 64-bit words of a block of bytes (in either word order)."""
        if self.legacy:
            halves = np.frombuffer(b, "<u4").astype(np.uint64).reshape(-1, 2)
            return (halves[:, 0] << np.uint64(32)) | halves[:, 1]
        return np.frombuffer(b, "<u8")

    def decode(self, words: np.ndarray) -> EventChunk:
        """Decode a block of 64-bit words (see :meth:`words_from_bytes`) into events (µs)."""
        w64 = words.astype(np.uint64)
        if w64.shape[0] == 0:
            return EventChunk.empty()
        hi = (w64 >> np.uint64(32)).astype(np.int64)
        lo = (w64 & np.uint64(0xFFFFFFFF)).astype(np.uint32)
        typ, t, ok = self._times(hi, "EVT 2.1", 8)
        cd = np.flatnonzero((typ <= 1) & ok)
        bits = np.unpackbits(lo[cd].astype("<u4").view(np.uint8).reshape(-1, 4), axis=1, bitorder="little")
        r, c = np.nonzero(bits)
        word = cd[r]
        chunk = EventChunk(
            x=((hi[word] >> 11) & 0x7FF) + c,
            y=hi[word] & 0x7FF,
            t=t[word],
            p=(typ[word] * 2 - 1).astype(np.int8),
        )
        return self._add_triggers(chunk, hi, typ, t, ok)


# ---------------------------------------------------------------------------------------- readers
_ENCODINGS = {"evt3": "evt3", "evt30": "evt3", "3.0": "evt3", "evt2": "evt2", "evt20": "evt2", "2.0": "evt2"}
_ENCODINGS.update({"evt21": "evt21", "2.1": "evt21"})


class RawReader(CameraReader):
    r"""A Prophesee RAW file (EVT 2.0, 2.1 or 3.0), streamed in blocks.

    The encoding and the sensor size come from the header (``% format EVT3;height=..;width=..``,
    ``% evt 3.0``, ``% geometry WxH``); ``encoding`` / ``height`` + ``width`` fill in what a header
    lacks (and are checked against what it states).

    Args:
        path: the ``.raw`` file.
        height, width: sensor size when the header has none.
        encoding: ``"evt2"``, ``"evt21"`` or ``"evt3"`` when the header has none.

    Raises:
        DataFormatError: no header, an unknown or missing encoding, bad sizes.

    Example:
        >>> import tempfile, os, numpy as np
        >>> p = os.path.join(tempfile.mkdtemp(), "rec.raw")
        >>> words = np.array([0x8000, 0x6010, 0x0003, 0x2805], "<u2")  # t = 16 µs, y = 3, x = 5, ON
        >>> _ = open(p, "wb").write(b"% format EVT3;height=4;width=8\n% end\n" + words.tobytes())
        >>> ev = RawReader(p).read()
        >>> ev.x.tolist(), ev.y.tolist(), ev.t.tolist(), ev.p.tolist()
        ([5], [3], [16], [1])
    """

    format_name = "Prophesee RAW"

    def _read_header(self, encoding: str | None = None) -> tuple[int, int] | None:
        """Parse the ``%`` header: encoding, word order and size (see the class)."""
        fields, self.data_offset = read_prophesee_header(self.path)
        if not fields:
            raise DataFormatError(
                f"{self.path}: no '% ...' header lines; expected a Prophesee RAW file starting with e.g. "
                "'% evt 3.0' or '% format EVT3;height=720;width=1280'"
            )
        self.header = fields
        fmt_name, opts = None, {}
        if "format" in fields:
            parts = fields["format"].split(";")
            fmt_name = parts[0].strip().lower().replace(".", "")
            for part in parts[1:]:
                k, _, v = part.partition("=")
                opts[k.strip().lower()] = v.strip()
        elif "evt" in fields:
            fmt_name = fields["evt"].strip().lower()
        enc = _ENCODINGS.get(fmt_name or "")
        if fmt_name is not None and enc is None:
            raise DataFormatError(
                f"{self.path}: header encoding {fmt_name!r} is not an event stream this reader decodes; "
                "expected EVT 2.0, EVT 2.1 or EVT 3.0"
            )
        if encoding is not None:
            want = _ENCODINGS.get(encoding.lower().replace(".", ""), encoding.lower())
            if want not in ("evt2", "evt21", "evt3"):
                raise ValueError(f"encoding must be 'evt2', 'evt21' or 'evt3', got {encoding!r}")
            if enc is not None and enc != want:
                raise DataFormatError(
                    f"{self.path}: the header says {enc}, but encoding={encoding!r} was given"
                )
            enc = want
        if enc is None:
            raise DataFormatError(
                f"{self.path}: the header states no encoding ('% format ...' or '% evt ...'); pass the "
                "encoding (evt2, evt21 or evt3)"
            )
        self.encoding = enc
        self.legacy = (opts.get("endianness") or fields.get("endianness", "")).lower() == "legacy"
        size = None
        if "height" in opts and "width" in opts:
            size = parse_sensor_size(
                opts["height"], opts["width"], self.path, ("format height", "format width")
            )
        elif "geometry" in fields:
            m = re.fullmatch(r"\s*(\d+)\s*x\s*(\d+)\s*", fields["geometry"])
            if m is None:
                raise DataFormatError(
                    f"{self.path}: header field geometry = {fields['geometry']!r}, expected 'WIDTHxHEIGHT'"
                )
            size = parse_sensor_size(m.group(2), m.group(1), self.path, ("geometry height", "geometry width"))
        elif "height" in fields and "width" in fields:
            size = parse_sensor_size(fields["height"], fields["width"], self.path)
        return size

    def _iter_raw(self) -> Iterator[EventChunk]:
        word = {"evt3": 2, "evt2": 4, "evt21": 8}[self.encoding]
        if self.encoding == "evt3":
            dec3 = Evt3Decoder(self.path, self.data_offset)
            for b in read_blocks(self.path, self.data_offset, BLOCK_WORDS * 2, 2):
                yield dec3.decode(np.frombuffer(b, "<u2"))
        elif self.encoding == "evt2":
            dec2 = Evt2Decoder(self.path, self.data_offset)
            for b in read_blocks(self.path, self.data_offset, BLOCK_WORDS * 4, 4):
                yield dec2.decode(np.frombuffer(b, "<u4"))
        else:
            dec21 = Evt21Decoder(self.path, self.data_offset, legacy=self.legacy)
            for b in read_blocks(self.path, self.data_offset, BLOCK_WORDS // 2 * 8, word):
                yield dec21.decode(dec21.words_from_bytes(b))


class DatReader(CameraReader):
    """A Prophesee DAT file of CD (or 2D) events, streamed in blocks.

    Args:
        path: the ``.dat`` file.
        height, width: sensor size when the header has no ``% Height`` / ``% Width``.

    Raises:
        DataFormatError: no header, an event type other than CD / 2D (0x0C / 0x00) or a size other
            than 8, truncated records.
    """

    format_name = "Prophesee DAT"
    EVENT_TYPES = {0x00: "2D", 0x0C: "CD"}

    def _read_header(self) -> tuple[int, int] | None:
        """Parse the ``%`` header and the event type / size bytes (see the class)."""
        fields, offset = read_prophesee_header(self.path)
        if not fields:
            raise DataFormatError(
                f"{self.path}: no '% ...' header lines; expected a Prophesee DAT file "
                "('% Data file containing CD events', '% Version 2', '% Width ...', '% Height ...')"
            )
        self.header = fields
        version = fields.get("version", "2").strip()
        if version not in ("1", "2"):
            raise DataFormatError(f"{self.path}: header field Version = {version!r}, expected 1 or 2")
        self.version = int(version)
        with open(self.path, "rb") as f:
            f.seek(offset)
            ts = f.read(2)
        if len(ts) < 2:
            raise DataFormatError(
                f"{self.path}: file ends after the header; expected the event type and size bytes"
            )
        ev_type, ev_size = ts[0], ts[1]
        if ev_type not in self.EVENT_TYPES:
            raise DataFormatError(
                f"{self.path}: event type byte = 0x{ev_type:02X}, expected 0x0C (CD) or 0x00 (2D); "
                "trigger-only DAT files hold no CD events"
            )
        if ev_size != 8:
            raise DataFormatError(f"{self.path}: event size byte = {ev_size}, expected 8")
        self.data_offset = offset + 2
        size = None
        if "height" in fields and "width" in fields:
            size = parse_sensor_size(fields["height"], fields["width"], self.path, ("Height", "Width"))
        return size

    def _iter_raw(self) -> Iterator[EventChunk]:
        last: int | None = None
        wraps = 0
        for b in read_blocks(self.path, self.data_offset, 8 << 20, 8):
            rec = np.frombuffer(b, "<u4").reshape(-1, 2)
            t, wraps = _unwrap(rec[:, 0], last, wraps, 1 << 32)
            last = int(rec[-1, 0])
            d = rec[:, 1].astype(np.int64)
            if self.version == 1:  # x 8..0, y 16..9, polarity 17 (sensors below 512 x 256)
                x, y, p = d & 0x1FF, (d >> 9) & 0xFF, (d >> 17) & 1
            else:
                x, y, p = d & 0x3FFF, (d >> 14) & 0x3FFF, (d >> 28) & 0xF
            yield EventChunk(x=x, y=y, t=t, p=np.where(p, 1, -1).astype(np.int8))
