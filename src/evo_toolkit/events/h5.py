"""Event HDF5 files in the DSEC layout: reader (lazy, windowed, streaming) and writer (atomic, chunked).

Layout (``docs/formats.md`` §1)::

    /events/x   uint16  column (float32 for rectified events: an evo_toolkit extension)
    /events/y   uint16  row    (float32 likewise)
    /events/p   uint8   polarity 0/1
    /events/t   uint32  µs relative to t_offset
    /ms_to_idx  uint64  ms_to_idx[ms] = index of the first event with t >= ms * 1000
    /t_offset   int64   µs added to events/t to get the common clock

DSEC compresses with Blosc/ZSTD (``hdf5plugin``); we write clevel 5 with byte shuffle, which the
official readers open. Uncompressed files (``compression=None``) read with plain h5py. We add the
sensor size as root attributes ``height`` and ``width`` (DSEC files have none; readers default to
DSEC's 480 x 640 then).

NumPy 2 trap: ``events/t`` is uint32 and ``t_offset`` can exceed 2**32, so ``t`` is cast to int64
before the offset is added (the official ``EventSlicer`` raises ``OverflowError`` here under NumPy 2).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import h5py
import hdf5plugin
import numpy as np
import torch

from evo_toolkit.events.types import Events
from evo_toolkit.formats._io import LazyH5File, search_sorted_column
from evo_toolkit.utils.errors import DataFormatError, EventFormatError
from evo_toolkit.utils.io import AtomicPath

__all__ = ["EventReader", "EventWriter", "read_events", "write_events", "DSEC_SENSOR_SIZE"]

DSEC_SENSOR_SIZE = (480, 640)
_UINT32_MAX = 2**32 - 1
_FIELDS = ("x", "y", "p", "t")


def _blosc_zstd() -> hdf5plugin.Blosc:
    return hdf5plugin.Blosc(cname="zstd", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE)


class EventWriter:
    """Append events to a DSEC-layout HDF5 file, atomically.

    Data goes to a hidden temporary file next to ``path`` (:class:`evo_toolkit.utils.io.AtomicPath`) that
    :meth:`close` flushes and renames to ``path`` after every chunk was written, so a crash never leaves
    a half-written file under the real name. Use as a
    context manager: an exception inside the ``with`` block removes the temporary file.

    Args:
        path: destination file.
        height, width: sensor size (stored as root attributes).
        t_offset_us: µs subtracted from absolute timestamps before storing ``events/t`` (uint32),
            written to ``/t_offset``.
        compression: ``"blosc-zstd"`` (DSEC's) or ``None`` (readable by h5py without plugins).
        chunk_events: HDF5 chunk length of the event datasets.
        rectified: store float32 coordinates (sub-pixel events) instead of uint16.

    Example:
        >>> import tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), "events.h5")
        >>> ev = Events.from_numpy([1, 2], [0, 1], [1000, 2500], [1, -1], height=2, width=4)
        >>> with EventWriter(path, height=2, width=4) as w:
        ...     w.append(ev)
        >>> len(read_events(path))
        2
    """

    def __init__(
        self,
        path: str | os.PathLike,
        height: int,
        width: int,
        t_offset_us: int = 0,
        compression: Literal["blosc-zstd"] | None = "blosc-zstd",
        chunk_events: int = 2**16,
        rectified: bool = False,
    ) -> None:
        if compression not in ("blosc-zstd", None):
            raise ValueError(f"compression must be 'blosc-zstd' or None, got {compression!r}")
        self.path = Path(path)
        self.height, self.width = int(height), int(width)
        self.t_offset_us = int(t_offset_us)
        self.rectified = rectified
        self._atomic = AtomicPath(self.path)
        self.tmp_path = self._atomic.tmp
        try:
            self._file = h5py.File(self.tmp_path, "w")
        except BaseException:
            self._atomic.abort()
            raise
        self._file.attrs["height"] = self.height
        self._file.attrs["width"] = self.width
        kw = dict(compression=_blosc_zstd()) if compression else {}
        coord = np.float32 if rectified else np.uint16
        group = self._file.create_group("events")
        dtypes = {"x": coord, "y": coord, "p": np.uint8, "t": np.uint32}
        self._dsets = {
            k: group.create_dataset(k, shape=(0,), maxshape=(None,), dtype=dt, chunks=(chunk_events,), **kw)
            for k, dt in dtypes.items()
        }
        self._ms = self._file.create_dataset(
            "ms_to_idx", shape=(0,), maxshape=(None,), dtype=np.uint64, chunks=(4096,), **kw
        )
        self._file.create_dataset("t_offset", data=np.int64(self.t_offset_us))
        self._n = 0
        self._next_ms = 0
        self._last_t_rel = -1
        self._closed = False

    def __enter__(self) -> EventWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def __len__(self) -> int:
        return self._n

    def append(self, events: Events) -> None:
        """Append a chunk of events (must start no earlier than the previous chunk ended)."""
        if self._closed:
            raise RuntimeError(f"{self.path}: writer is closed")
        if (events.height, events.width) != (self.height, self.width):
            raise EventFormatError(
                f"{self.path}: events of size {(events.height, events.width)} for a file of size "
                f"{(self.height, self.width)}"
            )
        if events.is_rectified != self.rectified:
            raise EventFormatError(
                f"{self.path}: {'float' if events.is_rectified else 'integer'} coordinates, but the writer "
                f"was opened with rectified={self.rectified}"
            )
        n = len(events)
        if n == 0:
            return
        arrays = events.to_numpy()
        t_rel = arrays["t"] - self.t_offset_us
        if t_rel[0] < 0:
            raise EventFormatError(
                f"{self.path}: events.t[0] = {int(arrays['t'][0])} µs is before "
                f"t_offset_us = {self.t_offset_us}"
            )
        if t_rel[-1] > _UINT32_MAX:
            raise EventFormatError(
                f"{self.path}: events.t - t_offset = {int(t_rel[-1])} µs exceeds uint32 (DSEC's events/t); "
                "pass a larger t_offset_us"
            )
        if t_rel[0] < self._last_t_rel:
            raise EventFormatError(
                f"{self.path}: chunk starts at {int(arrays['t'][0])} µs before the previous chunk ended at "
                f"{self._last_t_rel + self.t_offset_us} µs"
            )
        coord = np.float32 if self.rectified else np.uint16
        data = {
            "x": arrays["x"].astype(coord),
            "y": arrays["y"].astype(coord),
            "p": (arrays["p"] > 0).astype(np.uint8),
            "t": t_rel.astype(np.uint32),
        }
        for k, v in data.items():
            d = self._dsets[k]
            d.resize((self._n + n,))
            d[self._n :] = v
        # ms_to_idx entries whose boundary ms*1000 is <= the chunk's last time
        last_ms = int(t_rel[-1]) // 1000
        if last_ms >= self._next_ms:
            bounds = np.arange(self._next_ms, last_ms + 1, dtype=np.int64) * 1000
            idx = np.searchsorted(t_rel, bounds, side="left").astype(np.uint64) + np.uint64(self._n)
            m0 = self._ms.shape[0]
            self._ms.resize((m0 + idx.size,))
            self._ms[m0:] = idx
            self._next_ms = last_ms + 1
        self._n += n
        self._last_t_rel = int(t_rel[-1])

    def close(self) -> Path:
        """Flush, close and rename the temporary file to ``path``; returns ``path``."""
        if self._closed:
            return self.path
        self._file.close()
        self._closed = True
        return self._atomic.commit()

    def abort(self) -> None:
        """Close and delete the temporary file, leaving any existing ``path`` untouched."""
        if not self._closed:
            self._file.close()
            self._closed = True
        self._atomic.abort()


def write_events(
    path: str | os.PathLike,
    events: Events,
    t_offset_us: int = 0,
    compression: Literal["blosc-zstd"] | None = "blosc-zstd",
    chunk_events: int = 2**16,
) -> Path:
    """Write ``events`` to a DSEC-layout file at ``path`` (atomic: temporary file, then rename).

    Args:
        path: destination.
        events: the stream (absolute µs timestamps).
        t_offset_us: stored in ``/t_offset``; ``events/t`` holds ``t - t_offset_us`` as uint32.
        compression: ``"blosc-zstd"`` (as DSEC) or ``None``.
        chunk_events: events written per HDF5 chunk and per append.

    Returns:
        The path written.
    """
    with EventWriter(
        path,
        events.height,
        events.width,
        t_offset_us=t_offset_us,
        compression=compression,
        chunk_events=chunk_events,
        rectified=events.is_rectified,
    ) as writer:
        step = max(chunk_events, 1) * 16
        for i0 in range(0, len(events), step):
            writer.append(events[i0 : i0 + step])
    return Path(path)


class EventReader(LazyH5File):
    """Windowed reader of a DSEC-layout event file; opens the file lazily, once per process.

    The HDF5 handle is opened on first use and dropped when pickled
    (:class:`~evo_toolkit.formats._io.LazyH5File`), so a reader built in the main process is safe inside
    DataLoader workers (fork or spawn).

    Args:
        path: the ``events.h5`` file.
        sensor_size: ``(height, width)``; default: the file's ``height``/``width`` attributes, else
            DSEC's ``(480, 640)``.

    Raises:
        FileNotFoundError: if the file does not exist.
        DataFormatError: on first access, if a dataset is missing or has the wrong shape/dtype.

    Example:
        >>> import tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), "ev.h5")
        >>> ev = Events.from_numpy([0, 1, 2], [0, 0, 1], [100, 1500, 3200], [1, 1, -1], 2, 3)
        >>> ev = ev.shift_time(10**9)
        >>> _ = write_events(path, ev, t_offset_us=10**9)
        >>> EventReader(path).window(10**9 + 1000, 10**9 + 4000).t.tolist()
        [1000001500, 1000003200]
    """

    def __init__(self, path: str | os.PathLike, sensor_size: tuple[int, int] | None = None) -> None:
        super().__init__(path, missing="event file not found")
        self._sensor_size = sensor_size
        self._meta: dict | None = None

    def __enter__(self) -> EventReader:
        return self

    def _on_open(self, f: h5py.File) -> None:
        if self._meta is None:
            self._meta = self._read_meta(f)

    def _read_meta(self, f: h5py.File) -> dict:
        try:
            return self._read_meta_unchecked(f)
        except (OSError, KeyError, RuntimeError) as e:  # h5py on a damaged file (truncated, bad links)
            raise DataFormatError(f"{self.path}: damaged HDF5 file, cannot read its metadata ({e})") from e

    def _size_attrs(self, f: h5py.File) -> tuple[int, int]:
        out = []
        for k in ("height", "width"):
            v = f.attrs[k]
            v = v.item() if isinstance(v, np.ndarray) and v.size == 1 else v
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or not 0 < v < 2**31:
                raise DataFormatError(f"{self.path}: attribute {k!r} is {v!r}, expected a positive integer")
            out.append(int(v))
        return out[0], out[1]

    def _read_meta_unchecked(self, f: h5py.File) -> dict:
        group = f["events"] if "events" in f else f  # VECtor files may keep x/y/t/p at the root
        if not isinstance(group, h5py.Group):
            raise DataFormatError(f"{self.path}: 'events' is a dataset, expected a group with x, y, p, t")
        missing = [k for k in _FIELDS if k not in group]
        if missing:
            where = "events/" if "events" in f else "/"
            raise DataFormatError(f"{self.path}: missing dataset(s) {[where + k for k in missing]}")
        for k in _FIELDS:
            if not isinstance(group[k], h5py.Dataset):
                raise DataFormatError(f"{self.path}: events/{k} is a group, expected a dataset")
        n = group["t"].shape[0] if group["t"].ndim else -1
        for k in _FIELDS:
            d = group[k]
            if d.ndim != 1 or d.shape[0] != n:
                raise DataFormatError(f"{self.path}: events/{k} has shape {d.shape}, expected ({n},)")
        kinds = {k: group[k].dtype.kind for k in _FIELDS}
        if kinds["t"] not in "iu":
            raise DataFormatError(f"{self.path}: events/t has dtype {group['t'].dtype}, expected integer µs")
        for k in ("x", "y"):
            if kinds[k] not in "iuf":
                raise DataFormatError(
                    f"{self.path}: events/{k} has dtype {group[k].dtype}, expected integer or float pixels"
                )
        if (kinds["x"] == "f") != (kinds["y"] == "f"):
            raise DataFormatError(
                f"{self.path}: events/x is {group['x'].dtype} but events/y is {group['y'].dtype}, expected "
                "both integer or both float"
            )
        if kinds["p"] not in "iufb":
            raise DataFormatError(f"{self.path}: events/p has dtype {group['p'].dtype}, expected 0/1 or ±1")
        t_offset = 0
        if "t_offset" in f:
            d = f["t_offset"]
            if not isinstance(d, h5py.Dataset) or d.size != 1 or d.dtype.kind not in "iu":
                raise DataFormatError(f"{self.path}: t_offset must be one integer (µs), got {d}")
            t_offset = int(np.asarray(d[()]).reshape(-1)[0])
            if not -(2**63) <= t_offset < 2**63:
                raise DataFormatError(f"{self.path}: t_offset = {t_offset} is outside the int64 µs range")
        ms_to_idx = None
        if "ms_to_idx" in f:
            d = f["ms_to_idx"]
            if not isinstance(d, h5py.Dataset) or d.ndim != 1 or d.dtype.kind not in "iu":
                shape = getattr(d, "shape", None)
                raise DataFormatError(f"{self.path}: ms_to_idx has shape {shape}, expected (M,) integers")
            raw = np.asarray(d[()])
            if raw.size and (int(raw.max()) > n or int(raw.min()) < 0):
                raise DataFormatError(f"{self.path}: ms_to_idx points outside events (n={n})")
            ms_to_idx = raw.astype(np.int64)
            if ms_to_idx.size > 1 and bool((np.diff(ms_to_idx) < 0).any()):
                ms = int(np.argmax(np.diff(ms_to_idx) < 0)) + 1
                raise DataFormatError(f"{self.path}: ms_to_idx decreases at ms={ms}, expected non-decreasing")
        if self._sensor_size is not None:
            size = tuple(int(s) for s in self._sensor_size)
        elif "height" in f.attrs and "width" in f.attrs:
            size = self._size_attrs(f)
        else:
            size = DSEC_SENSOR_SIZE
        p_dtype = group["p"].dtype
        return {
            "group": group.name,
            "n": n,
            "t_offset": t_offset,
            "ms_to_idx": ms_to_idx,
            "size": size,
            "p_signed": np.issubdtype(p_dtype, np.signedinteger) or np.issubdtype(p_dtype, np.floating),
        }

    @property
    def meta(self) -> dict:
        """Parsed file metadata (opens the file on first use)."""
        self._h5()
        if self._meta is None:  # pragma: no cover - _h5 always sets it
            raise DataFormatError(f"{self.path}: metadata could not be read")
        return self._meta

    @property
    def t_offset_us(self) -> int:
        """The file's ``t_offset`` (µs)."""
        return self.meta["t_offset"]

    @property
    def sensor_size(self) -> tuple[int, int]:
        """``(height, width)``."""
        return self.meta["size"]

    def __len__(self) -> int:
        return self.meta["n"]

    @property
    def t_start_us(self) -> int:
        """Absolute time of the first event (µs)."""
        return self._t_rel(0, 1)[0] + self.t_offset_us

    @property
    def t_end_us(self) -> int:
        """Absolute time of the last event (µs)."""
        n = len(self)
        return self._t_rel(n - 1, n)[0] + self.t_offset_us

    def _group(self) -> h5py.Group:
        return self._h5()[self.meta["group"]]

    def _read(self, key: str, i0: int, i1: int) -> np.ndarray:
        """Rows ``[i0, i1)`` of ``events/<key>``; a damaged file (truncated, bad chunk): DataFormatError."""
        try:
            return self._group()[key][i0:i1]
        except (OSError, RuntimeError, ValueError) as e:
            raise DataFormatError(
                f"{self.path}: events/{key}[{i0}:{i1}] cannot be read (damaged file: {e})"
            ) from e

    def _read_t(self, i0: int, i1: int) -> np.ndarray:
        t = self._read("t", i0, i1)
        if t.dtype == np.uint64 and t.size and int(t.max()) >= 2**63:
            raise DataFormatError(f"{self.path}: events/t[{i0}:{i1}] holds values beyond the int64 range")
        return t.astype(np.int64)

    def _t_rel(self, i0: int, i1: int) -> np.ndarray:
        if len(self) == 0:
            raise DataFormatError(f"{self.path}: the file holds no events")
        return self._read_t(i0, i1)

    # -------------------------------------------------------------- index search
    def _search(self, t_rel: int) -> int:
        """Index of the first event with relative time >= ``t_rel`` (binary search inside the ms)."""
        n = len(self)
        if t_rel <= 0:
            return 0
        ms_to_idx = self.meta["ms_to_idx"]
        if ms_to_idx is not None and ms_to_idx.size:
            ms = t_rel // 1000
            lo = int(ms_to_idx[ms]) if ms < ms_to_idx.size else int(ms_to_idx[-1])
            hi_ms = ms + 1
            hi = int(ms_to_idx[hi_ms]) if hi_ms < ms_to_idx.size else n
            if lo > hi:
                raise DataFormatError(f"{self.path}: ms_to_idx is not non-decreasing near ms={ms}")
        else:
            lo, hi = 0, n
        # events in [lo, hi) bracket the answer
        i = search_sorted_column(self._read_t, lo, hi, t_rel)
        # the bracket is only right if ms_to_idx and events/t agree: check both neighbours of the answer
        if (i > 0 and int(self._read_t(i - 1, i)[0]) >= t_rel) or (
            i < n and int(self._read_t(i, i + 1)[0]) < t_rel
        ):
            raise DataFormatError(
                f"{self.path}: events/t is not sorted or ms_to_idx does not match it near t={t_rel} µs "
                f"(index {i}); expected sorted times and ms_to_idx[ms] = first index with t >= ms * 1000"
            )
        return i

    def index_range(self, t0_us: int, t1_us: int) -> tuple[int, int]:
        """Event indices ``[i0, i1)`` of the absolute half-open window ``[t0_us, t1_us)``."""
        if t1_us < t0_us:
            raise ValueError(f"{self.path}: window end {t1_us} < start {t0_us}")
        if len(self) == 0:
            return 0, 0
        off = self.t_offset_us
        return self._search(int(t0_us) - off), self._search(int(t1_us) - off)

    # -------------------------------------------------------------- reading
    def read_range(self, i0: int, i1: int) -> Events:
        """Events with indices ``[i0, i1)`` as an :class:`Events` stream (absolute µs)."""
        h, w = self.sensor_size
        x = self._read("x", i0, i1)
        y = self._read("y", i0, i1)
        p = self._read("p", i0, i1)
        t = self._read_t(i0, i1)
        off = self.t_offset_us
        if t.size and not (-(2**63) <= int(t.min()) + off and int(t.max()) + off < 2**63):
            raise DataFormatError(
                f"{self.path}: events/t + t_offset ({off}) overflows the int64 µs range (events [{i0}, {i1}))"
            )
        t = t + np.int64(off)  # cast BEFORE adding
        if np.issubdtype(x.dtype, np.floating):
            x, y = x.astype(np.float32), y.astype(np.float32)
        else:
            for name, v, size in (("x", x, w), ("y", y, h)):  # check before the int32 cast (no wrap-around)
                if v.size and (int(v.min()) < 0 or int(v.max()) >= size):
                    k = int(np.argmax((v < 0) | (v >= size)))
                    raise DataFormatError(
                        f"{self.path}: events/{name}[{i0 + k}] = {int(v[k])}, expected 0 <= {name} < {size}"
                    )
            x, y = x.astype(np.int32), y.astype(np.int32)
        if self.meta["p_signed"]:  # ±1 stored (some third-party writers); 0 is read as -1
            bad = ~np.isin(p, (-1, 0, 1))
            if bad.any():
                k = int(np.argmax(bad))
                raise DataFormatError(f"{self.path}: events/p[{i0 + k}] = {p[k]}, expected -1, 0 or +1")
            pol = np.where(p > 0, 1, -1).astype(np.int8)
        else:
            if p.size and p.max() > 1:
                i = int(np.argmax(p > 1))
                raise DataFormatError(f"{self.path}: events/p[{i0 + i}] = {int(p[i])}, expected 0 or 1")
            pol = p.astype(np.int8) * 2 - 1
        try:
            return Events(
                x=torch.from_numpy(x),
                y=torch.from_numpy(y),
                t=torch.from_numpy(t),
                p=torch.from_numpy(pol),
                height=h,
                width=w,
            )
        except EventFormatError as e:
            raise DataFormatError(f"{self.path}: events [{i0}, {i1}) are invalid: {e}") from e

    def window(self, t0_us: int, t1_us: int) -> Events:
        """Events with absolute time in ``[t0_us, t1_us)`` (µs); reads only that part of the file.

        A window outside the recording gives an empty stream (not ``None`` as DSEC's slicer does).
        """
        i0, i1 = self.index_range(t0_us, t1_us)
        return self.read_range(i0, i1)

    def read_all(self) -> Events:
        """All events (loads the whole file)."""
        return self.read_range(0, len(self))

    def iter_windows(
        self, window_us: int, t_start_us: int | None = None, t_end_us: int | None = None
    ) -> Iterator[tuple[int, int, Events]]:
        """Stream tiling windows ``[t0, t0 + window_us)`` without loading the file.

        Yields:
            ``(t0_us, t1_us, events)`` from ``t_start_us`` (default first event) while ``t0`` is before
            ``t_end_us`` (default last event + 1).
        """
        if window_us <= 0:
            raise ValueError(f"window_us must be > 0, got {window_us}")
        if len(self) == 0:
            return
        t0 = self.t_start_us if t_start_us is None else int(t_start_us)
        end = self.t_end_us + 1 if t_end_us is None else int(t_end_us)
        while t0 < end:
            yield t0, t0 + window_us, self.window(t0, t0 + window_us)
            t0 += window_us

    def iter_chunks(self, chunk_events: int = 1_000_000) -> Iterator[Events]:
        """Stream the file in chunks of ``chunk_events`` consecutive events."""
        n = len(self)
        for i0 in range(0, n, chunk_events):
            yield self.read_range(i0, min(n, i0 + chunk_events))


def read_events(
    path: str | os.PathLike,
    t_start_us: int | None = None,
    t_end_us: int | None = None,
    sensor_size: tuple[int, int] | None = None,
) -> Events:
    """Read the events of ``[t_start_us, t_end_us)`` (absolute µs, ``t_offset`` added) from ``path``.

    ``None`` bounds mean the start/end of the recording. Only the requested part is read.
    """
    with EventReader(path, sensor_size=sensor_size) as reader:
        if len(reader) == 0:
            h, w = reader.sensor_size
            return Events.empty(h, w, coord_dtype=torch.int32)
        if t_start_us is None and t_end_us is None:
            return reader.read_all()
        t0 = reader.t_start_us if t_start_us is None else int(t_start_us)
        t1 = reader.t_end_us + 1 if t_end_us is None else int(t_end_us)
        if t1 < t0:
            raise ValueError(f"{path}: t_end_us={t1} < t_start_us={t0}")
        return reader.window(t0, t1)
