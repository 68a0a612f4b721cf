r"""iniVation AEDAT 4.0 files (DV software; DVXplorer, DAVIS346...), decoded by the ``aedat`` library.

An AEDAT4 file is the magic line ``#!AER-DAT4.0\r\n``, an ``IOHeader`` flatbuffer (compression,
an XML description of the streams: type ``EVTS``, ``sizeX``/``sizeY``) and packets
``[stream id, size, flatbuffer]`` compressed with LZ4 or Zstd; an event packet is a vector of
``(int64 t µs, int16 x, int16 y, bool on)``. Decoding is left to ``aedat`` (MIT, Rust, from the
International Centre for Neuromorphic Systems), an optional dependency
(``pip install evo_toolkit[cameras]``). Frames, IMU and trigger streams are skipped.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from evo_toolkit.formats.cameras._common import CameraReader, EventChunk, require_module
from evo_toolkit.utils.errors import DataFormatError, EvoToolkitError

__all__ = ["Aedat4Reader", "AEDAT4_MAGIC"]

AEDAT4_MAGIC = b"#!AER-DAT4.0\r\n"


@contextmanager
def library_errors(path: object, what: str) -> Iterator[None]:
    """Turn a decoding library's exceptions (Rust panics included) into :class:`DataFormatError`."""
    try:
        yield
    except (EvoToolkitError, KeyboardInterrupt, SystemExit, GeneratorExit):
        raise
    except MemoryError:
        # a library asked for an allocation it could not get: in practice a corrupt length field
        raise DataFormatError(
            f"{path}: not a readable {what} (a record asks for more memory than is available: "
            "a corrupt length field, or a record too large for this machine)"
        ) from None
    except BaseException as e:  # noqa: BLE001 - pyo3 panics derive from BaseException
        if type(e).__name__ != "PanicException" and not isinstance(e, Exception):
            raise
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise DataFormatError(f"{path}: not a readable {what} ({msg})") from None


class Aedat4Reader(CameraReader):
    """An AEDAT4 file's event stream (the first ``events`` stream, or ``stream_id``).

    Args:
        path: the ``.aedat4`` file.
        height, width: checked against the stream's ``sizeY`` / ``sizeX``.
        stream_id: which event stream (stereo recordings hold two); default the first.

    Raises:
        MissingExtraError: ``aedat`` is not installed.
        DataFormatError: wrong magic, a corrupt header or packet, no event stream.
    """

    format_name = "AEDAT4"

    def _read_header(self, stream_id: int | None = None) -> tuple[int, int] | None:
        """Check the magic, choose the event stream; its size from the header (see the class)."""
        with open(self.path, "rb") as f:
            magic = f.read(len(AEDAT4_MAGIC))
        if magic != AEDAT4_MAGIC:
            raise DataFormatError(
                f"{self.path}: starts with {magic[:16]!r}, expected the AEDAT4 magic {AEDAT4_MAGIC!r}"
            )
        self._aedat = require_module("aedat", "AEDAT4", self.path)
        with library_errors(self.path, "AEDAT4 file"):
            streams = self._aedat.Decoder(str(self.path)).id_to_stream()
        events = {int(k): v for k, v in streams.items() if v.get("type") == "events"}
        if not events:
            raise DataFormatError(
                f"{self.path}: no event stream in the AEDAT4 header (streams: "
                f"{ {k: v.get('type') for k, v in streams.items()} }); expected one of type 'events'"
            )
        if stream_id is None:
            stream_id = min(events)
        if stream_id not in events:
            raise DataFormatError(
                f"{self.path}: no event stream {stream_id}; event streams: {sorted(events)}"
            )
        self.stream_id = stream_id
        info = events[stream_id]
        size = None
        if info.get("width") and info.get("height"):
            size = (int(info["height"]), int(info["width"]))
        return size

    def _iter_raw(self) -> Iterator[EventChunk]:
        with library_errors(self.path, "AEDAT4 file"):
            decoder = self._aedat.Decoder(str(self.path))
            for packet in decoder:
                if packet.get("stream_id") != self.stream_id or "events" not in packet:
                    continue
                ev = packet["events"]
                yield EventChunk(
                    x=ev["x"].astype(np.int32),
                    y=ev["y"].astype(np.int32),
                    t=ev["t"].astype(np.int64),
                    p=np.where(ev["on"], 1, -1).astype(np.int8),
                )
