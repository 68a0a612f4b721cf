"""Shared pieces of the camera-format readers: the chunk type, validation, the reader base class.

Every reader yields :class:`EventChunk` objects (numpy arrays, already in the toolkit's conventions:
``t`` int64 µs, ``p`` int8 in {-1, +1}, integer pixel coordinates) and the base class
:class:`CameraReader` checks each one (pixels inside the sensor, timestamps non-decreasing within
and across chunks) before turning it into :class:`~evo_toolkit.events.Events`. Errors name the file,
the field and what was expected (:class:`~evo_toolkit.utils.errors.DataFormatError`).
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from evo_toolkit.events.types import Events
from evo_toolkit.utils.errors import DataFormatError

__all__ = ["EventChunk", "CameraReader", "MissingExtraError", "require_module"]

#: Default number of events per chunk handed out by :meth:`CameraReader.iter_chunks`.
DEFAULT_CHUNK_EVENTS = 1_000_000


class MissingExtraError(DataFormatError, ImportError):
    """A camera format needs an optional dependency that is not installed (message names the extra)."""


def require_module(name: str, fmt: str, path: str | os.PathLike | None = None) -> Any:
    """Import ``name`` or raise :class:`MissingExtraError` naming ``pip install evo_toolkit[cameras]``."""
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError as e:
        where = f"{path}: " if path is not None else ""
        raise MissingExtraError(
            f"{where}reading {fmt} needs the Python package '{name.split('.')[0]}', which is not installed; "
            "install the optional extra with `pip install evo_toolkit[cameras]`"
        ) from e


@dataclass
class EventChunk:
    """A run of decoded events in the toolkit's conventions (numpy, not yet validated).

    Attributes:
        x: ``(N,)`` integer column.
        y: ``(N,)`` integer row.
        t: ``(N,)`` int64 µs.
        p: ``(N,)`` int8 in {-1, +1}.
        triggers: optional ``(M,)`` structured array ``t`` (int64 µs), ``id`` (uint8), ``value``
            (uint8) of external-trigger events decoded alongside.
    """

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray
    triggers: np.ndarray | None = field(default=None)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @staticmethod
    def empty() -> EventChunk:
        """A chunk with no event."""
        z = np.zeros(0, np.int32)
        return EventChunk(z, z.copy(), np.zeros(0, np.int64), np.zeros(0, np.int8))

    @staticmethod
    def concat(chunks: list[EventChunk]) -> EventChunk:
        """One chunk holding ``chunks`` in order (their triggers too)."""
        if not chunks:
            return EventChunk.empty()
        if len(chunks) == 1:
            return chunks[0]
        trig = [c.triggers for c in chunks if c.triggers is not None and len(c.triggers)]
        return EventChunk(
            np.concatenate([c.x for c in chunks]),
            np.concatenate([c.y for c in chunks]),
            np.concatenate([c.t for c in chunks]),
            np.concatenate([c.p for c in chunks]),
            triggers=np.concatenate(trig) if trig else None,
        )

    def slice(self, i0: int, i1: int) -> EventChunk:
        """Events ``[i0, i1)``."""
        return EventChunk(self.x[i0:i1], self.y[i0:i1], self.t[i0:i1], self.p[i0:i1])


TRIGGER_DTYPE = np.dtype([("t", np.int64), ("id", np.uint8), ("value", np.uint8)])


def parse_size(value: Any, what: str, path: Path) -> int:
    """A positive sensor dimension from a header value, or a :class:`DataFormatError` naming it."""
    try:
        v = int(str(value).strip())
    except ValueError:
        raise DataFormatError(
            f"{path}: header field {what} = {value!r}, expected a positive integer"
        ) from None
    if not 0 < v <= 1 << 16:
        raise DataFormatError(f"{path}: header field {what} = {v}, expected 1 ... 65536 pixels")
    return v


def parse_sensor_size(
    height: Any, width: Any, path: Path, names: tuple[str, str] = ("height", "width")
) -> tuple[int, int]:
    """``(height, width)`` from two header values, each checked by :func:`parse_size`.

    Args:
        height: the height as the file states it (text or a number).
        width: the width, likewise.
        path: the file, named in errors.
        names: how the errors name the two fields (e.g. ``("geometry height", "geometry width")``).

    Raises:
        DataFormatError: a value that is not an integer in 1 ... 65536 (naming its field).
    """
    return parse_size(height, names[0], path), parse_size(width, names[1], path)


class CameraReader:
    """Base class of the camera-file readers: streaming, validated, in the toolkit's conventions.

    Subclasses set :attr:`format_name` and implement :meth:`_read_header` (check the file's header,
    taking the format's options by name, and return the sensor size it states) and
    :meth:`_iter_raw`, which yields :class:`EventChunk` objects of bounded size. Nothing is decoded
    before the first :meth:`iter_chunks` call.

    Args:
        path: the file (or ROS 2 bag folder).
        height, width: sensor size; required when the file does not state it, and checked against
            the file when it does.
        **options: the format's options (the arguments of the reader's :meth:`_read_header`, listed
            in its docstring).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: only one of ``height`` / ``width``, or one that is not positive.
        TypeError: an option the format does not take.
        DataFormatError: a malformed header, or a size other than the file's.
    """

    format_name = "events"
    #: How the message for a missing sensor size says to give it.
    size_hint = "--height/--width"

    def __init__(
        self, path: str | os.PathLike, height: int | None = None, width: int | None = None, **options: Any
    ) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"event file not found: {self.path}")
        if (height is None) != (width is None):
            raise ValueError(f"{self.path}: give both height and width, or neither")
        self._user_size = None if height is None else (int(height), int(width))  # type: ignore[arg-type]
        if self._user_size is not None and min(self._user_size) <= 0:
            raise ValueError(f"{self.path}: height and width must be positive, got {self._user_size}")
        known = inspect.signature(self._read_header).parameters
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise TypeError(
                f"{type(self).__name__}: unknown option(s) {unknown}; the {self.format_name} reader takes "
                f"{sorted(known) or 'none'}"
            )
        self._size: tuple[int, int] | None = None
        self._resolve_size(self._read_header(**options))

    def _read_header(self) -> tuple[int, int] | None:
        """Check the file's header; the ``(height, width)`` it states, or ``None`` (none stated)."""
        return None

    # ------------------------------------------------------------------ size
    def _resolve_size(self, file_size: tuple[int, int] | None) -> None:
        if file_size is not None and self._user_size is not None and file_size != self._user_size:
            raise DataFormatError(
                f"{self.path}: the file says the sensor is {file_size[0]}x{file_size[1]} (height x width), "
                f"but {self._user_size[0]}x{self._user_size[1]} was given"
            )
        self._size = file_size or self._user_size

    @property
    def sensor_size(self) -> tuple[int, int]:
        """``(height, width)`` from the file's header, else the one given to the constructor."""
        if self._size is None:
            raise DataFormatError(
                f"{self.path}: the {self.format_name} file does not state the sensor size; pass "
                f"height and width ({self.size_hint})"
            )
        return self._size

    # ------------------------------------------------------------------ decoding
    def _iter_raw(self) -> Iterator[EventChunk]:  # pragma: no cover - abstract
        raise NotImplementedError

    def iter_chunks(
        self,
        chunk_events: int = DEFAULT_CHUNK_EVENTS,
        t_start_us: int | None = None,
        t_end_us: int | None = None,
    ) -> Iterator[Events]:
        """Stream the file as :class:`Events` of at most ``chunk_events`` events each.

        Args:
            chunk_events: largest chunk handed out (memory stays bounded by a few chunks).
            t_start_us: keep events with ``t >= t_start_us`` (sensor µs, as decoded); ``None``: from
                the first event.
            t_end_us: keep events with ``t < t_end_us``; ``None``: to the last. Decoding stops at the
                first event past it.

        Raises:
            DataFormatError: malformed file: truncated data, bad header, a pixel outside the sensor,
                timestamps that go backwards (naming the file, the field and the event index).
        """
        if chunk_events < 1:
            raise ValueError(f"chunk_events must be >= 1, got {chunk_events}")
        h, w = self.sensor_size
        last_t: int | None = None
        n_seen = 0
        for chunk in self._iter_raw():
            n = len(chunk)
            if n == 0:
                continue
            self._check(chunk, h, w, last_t, n_seen)
            last_t = int(chunk.t[-1])
            n_seen += n
            i0 = 0 if t_start_us is None else int(np.searchsorted(chunk.t, t_start_us, side="left"))
            i1 = n if t_end_us is None else int(np.searchsorted(chunk.t, t_end_us, side="left"))
            for j in range(i0, i1, chunk_events):
                yield self._to_events(chunk.slice(j, min(i1, j + chunk_events)), h, w)
            if t_end_us is not None and i1 < n:
                return

    def read(self, t_start_us: int | None = None, t_end_us: int | None = None) -> Events:
        """All events of ``[t_start_us, t_end_us)`` in one :class:`Events` (loads them in memory)."""
        parts = list(self.iter_chunks(DEFAULT_CHUNK_EVENTS, t_start_us, t_end_us))
        h, w = self.sensor_size
        if not parts:
            return Events.empty(h, w, coord_dtype=torch.int32)
        return parts[0] if len(parts) == 1 else Events.concat(parts)

    def iter_triggers(self) -> Iterator[np.ndarray]:
        """External-trigger events (structured ``t, id, value``) where the format carries them."""
        for chunk in self._iter_raw():
            if chunk.triggers is not None and len(chunk.triggers):
                yield chunk.triggers

    # ------------------------------------------------------------------ checks
    def _check(self, c: EventChunk, h: int, w: int, last_t: int | None, n_seen: int) -> None:
        for name, v, size, dim in (("x", c.x, w, "width"), ("y", c.y, h, "height")):
            bad = (v < 0) | (v >= size)
            if bad.any():
                i = int(np.argmax(bad))
                raise DataFormatError(
                    f"{self.path}: event {n_seen + i}: {name} = {int(v[i])} outside the sensor, expected "
                    f"0 <= {name} < {dim} = {size}"
                )
        if last_t is not None and int(c.t[0]) < last_t:
            raise DataFormatError(
                f"{self.path}: event {n_seen}: t = {int(c.t[0])} µs < previous event's {last_t} µs; "
                "expected non-decreasing timestamps"
            )
        if len(c) > 1:
            dec = c.t[1:] < c.t[:-1]
            if dec.any():
                i = int(np.argmax(dec)) + 1
                raise DataFormatError(
                    f"{self.path}: event {n_seen + i}: t = {int(c.t[i])} µs < previous event's "
                    f"{int(c.t[i - 1])} µs; expected non-decreasing timestamps"
                )
        bad_p = (c.p != 1) & (c.p != -1)
        if bad_p.any():  # pragma: no cover - decoders only produce +-1
            i = int(np.argmax(bad_p))
            raise DataFormatError(f"{self.path}: event {n_seen + i}: p = {int(c.p[i])}, expected -1 or +1")

    @staticmethod
    def _to_events(c: EventChunk, h: int, w: int) -> Events:
        return Events(
            x=torch.from_numpy(np.ascontiguousarray(c.x, dtype=np.int32)),
            y=torch.from_numpy(np.ascontiguousarray(c.y, dtype=np.int32)),
            t=torch.from_numpy(np.ascontiguousarray(c.t, dtype=np.int64)),
            p=torch.from_numpy(np.ascontiguousarray(c.p, dtype=np.int8)),
            height=h,
            width=w,
            validate=False,
        )

    def __repr__(self) -> str:
        size = f"{self._size[0]}x{self._size[1]}" if self._size else "size unknown"
        return f"{type(self).__name__}({str(self.path)!r}, {self.format_name}, {size})"


def read_blocks(path: Path, offset: int, block_bytes: int, align: int) -> Iterator[bytes]:
    """Read ``path`` from ``offset`` in blocks of ``block_bytes`` (a multiple of ``align``).

    The last block may be shorter; a trailing partial word (file size not a multiple of ``align``
    past the header) raises :class:`DataFormatError` (a truncated file).
    """
    size = path.stat().st_size
    if (size - offset) % align:
        raise DataFormatError(
            f"{path}: {size - offset} bytes of event data after the header, expected a multiple of "
            f"{align} (the file is truncated or the header is wrong)"
        )
    block_bytes -= block_bytes % align
    with open(path, "rb") as f:
        f.seek(offset)
        while True:
            b = f.read(block_bytes)
            if not b:
                return
            yield b
