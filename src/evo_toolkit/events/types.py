"""The :class:`Events` container: a validated struct of arrays ``x, y, t, p`` plus the sensor size.

Conventions (``docs/conventions.md``): ``x`` = column, ``y`` = row, integer (raw sensor) or float32
(rectified, sub-pixel) coordinates; ``t`` int64 microseconds, sorted non-decreasing; ``p`` int8 in
{-1, +1}; sensor size always ``(height, width)``. Dataset encodings (p in {0, 1}, seconds,
``t_offset``) are converted once, in the readers, never here.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from evo_toolkit.utils.errors import EventFormatError

_INT_DTYPES = (torch.int8, torch.int16, torch.int32, torch.int64, torch.uint8)


def _as_tensor(a: np.ndarray | torch.Tensor | Sequence, field: str) -> torch.Tensor:
    if isinstance(a, torch.Tensor):
        return a
    arr = np.asarray(a)
    if arr.dtype == np.uint16:  # torch has limited uint16 support: widen losslessly
        arr = arr.astype(np.int32)
    elif arr.dtype == np.uint32:
        arr = arr.astype(np.int64)
    elif arr.dtype == np.uint64:
        if arr.size and int(arr.max()) > np.iinfo(np.int64).max:
            raise EventFormatError(f"events.{field}: uint64 values exceed the int64 range")
        arr = arr.astype(np.int64)
    elif arr.dtype == object:
        raise EventFormatError(f"events.{field}: expected a numeric array, got dtype=object")
    return torch.from_numpy(np.ascontiguousarray(arr))


@dataclass(frozen=True, eq=False)
class Events:
    """A stream of events from one sensor of size ``(height, width)``.

    Args:
        x: ``(N,)`` column coordinates: an integer tensor (raw pixels, must lie in ``[0, width)``)
            or float32 (rectified, sub-pixel; must be finite and may fall outside the sensor, where
            representations drop them, as E-RAFT does).
        y: ``(N,)`` row coordinates, same dtype rules as ``x`` (``[0, height)`` when integer).
        t: ``(N,)`` int64 timestamps in microseconds, sorted non-decreasing.
        p: ``(N,)`` int8 polarities in {-1, +1}.
        height: sensor height in pixels.
        width: sensor width in pixels.
        validate: run the checks (default). Internal fast paths that slice already validated
            streams pass ``False``.

    Raises:
        EventFormatError: naming the field and, where it applies, the first offending index.

    Example:
        >>> ev = Events.from_numpy(x=[1, 2], y=[0, 3], t=[10, 20], p=[1, -1], height=4, width=4)
        >>> len(ev), ev.t_start_us, ev.t_end_us
        (2, 10, 20)
    """

    x: torch.Tensor
    y: torch.Tensor
    t: torch.Tensor
    p: torch.Tensor
    height: int
    width: int
    validate: bool = True

    def __post_init__(self) -> None:
        if self.validate:
            self._check()

    # ------------------------------------------------------------------ validation
    def check_dtypes(self, name: str = "events") -> None:
        """Cheap dtype checks that read no data (for streams built with ``validate=False``).

        Raises:
            EventFormatError: ``t`` not int64, ``p`` not int8, ``x``/``y`` dtypes that differ or are
                neither integer nor float32 (the message starts with ``name``).
        """
        if self.t.dtype != torch.int64:
            raise EventFormatError(f"{name}.t: expected int64 microseconds, got {self.t.dtype}")
        if self.p.dtype != torch.int8:
            raise EventFormatError(f"{name}.p: expected int8 in {{-1, +1}}, got {self.p.dtype}")
        if self.x.dtype != self.y.dtype:
            raise EventFormatError(f"{name}.x/y: dtypes differ ({self.x.dtype} vs {self.y.dtype})")
        if self.x.dtype not in _INT_DTYPES and self.x.dtype != torch.float32:
            raise EventFormatError(f"{name}.x: expected an integer dtype or float32, got {self.x.dtype}")

    def _check(self) -> None:
        h, w = self.height, self.width
        if not (isinstance(h, int) and isinstance(w, int)) or h <= 0 or w <= 0:
            raise EventFormatError(f"events: height and width must be positive ints, got ({h!r}, {w!r})")
        fields = {"x": self.x, "y": self.y, "t": self.t, "p": self.p}
        for name, v in fields.items():
            if not isinstance(v, torch.Tensor):
                raise EventFormatError(f"events.{name}: expected a torch.Tensor, got {type(v).__name__}")
            if v.dim() != 1:
                raise EventFormatError(f"events.{name}: expected shape (N,), got {tuple(v.shape)}")
        n = self.t.numel()
        for name, v in fields.items():
            if v.numel() != n:
                lengths = {k: int(u.numel()) for k, u in fields.items()}
                raise EventFormatError(f"events.{name}: field lengths differ {lengths}")
        devices = {v.device for v in fields.values()}
        if len(devices) > 1:
            raise EventFormatError(f"events: fields live on different devices {devices}")
        self.check_dtypes()
        if n == 0:
            return
        bad_p = (self.p != 1) & (self.p != -1)
        if bool(bad_p.any()):
            i = int(torch.nonzero(bad_p)[0])
            raise EventFormatError(f"events.p[{i}] = {int(self.p[i])}: polarity must be -1 or +1")
        if n > 1:
            dec = self.t[1:] < self.t[:-1]
            if bool(dec.any()):
                i = int(torch.nonzero(dec)[0]) + 1
                raise EventFormatError(
                    f"events.t[{i}] = {int(self.t[i])} < events.t[{i - 1}] = {int(self.t[i - 1])}: "
                    "timestamps must be sorted non-decreasing"
                )
        for name, v, size in (("x", self.x, w), ("y", self.y, h)):
            if v.dtype == torch.float32:
                finite = torch.isfinite(v)
                if not bool(finite.all()):
                    i = int(torch.nonzero(~finite)[0])
                    raise EventFormatError(f"events.{name}[{i}] = {float(v[i])}: coordinates must be finite")
            else:
                out = (v < 0) | (v >= size)
                if bool(out.any()):
                    i = int(torch.nonzero(out)[0])
                    dim = "width" if name == "x" else "height"
                    raise EventFormatError(
                        f"events.{name}[{i}] = {int(v[i])} outside the sensor: expected 0 <= {name} < "
                        f"{dim} = {size}"
                    )

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_numpy(
        cls,
        x: np.ndarray | Sequence,
        y: np.ndarray | Sequence,
        t: np.ndarray | Sequence,
        p: np.ndarray | Sequence,
        height: int,
        width: int,
        polarity: Literal["pm1", "01"] = "pm1",
    ) -> Events:
        """Build from numpy arrays (or sequences).

        Args:
            x: ``(N,)`` column coordinates; floating arrays become float32 (rectified), integer arrays
                keep an integer dtype.
            y: ``(N,)`` row coordinates, same rules as ``x``.
            t: ``(N,)`` integer microseconds (floating input is rejected: convert seconds in the
                reader with an explicit rounding rule).
            p: ``(N,)`` polarities, encoded as ``polarity`` says: ``"pm1"`` for {-1, +1} or
                ``"01"`` for {0, 1} (0 becomes -1).
            height: sensor height in pixels.
            width: sensor width in pixels.
            polarity: the encoding of ``p``.

        Raises:
            EventFormatError: bad dtype, length, order, range or polarity value.
        """
        tx, ty = _as_tensor(x, "x"), _as_tensor(y, "y")
        if tx.is_floating_point() or ty.is_floating_point():
            tx, ty = tx.to(torch.float32), ty.to(torch.float32)
        else:
            tx, ty = tx.to(torch.int32) if tx.dtype == torch.uint8 else tx, ty
            ty = ty.to(tx.dtype)
        tt = _as_tensor(t, "t")
        if tt.is_floating_point():
            raise EventFormatError(
                "events.t: expected integer microseconds, got floating values "
                "(convert seconds to µs in the reader)"
            )
        tt = tt.to(torch.int64)
        tp = _as_tensor(p, "p")
        return cls.from_torch(tx, ty, tt, tp, height, width, polarity=polarity)

    @classmethod
    def from_torch(
        cls,
        x: torch.Tensor,
        y: torch.Tensor,
        t: torch.Tensor,
        p: torch.Tensor,
        height: int,
        width: int,
        polarity: Literal["pm1", "01"] = "pm1",
    ) -> Events:
        """Build from torch tensors; ``t`` is cast to int64 and ``p`` to int8 (see :meth:`from_numpy`)."""
        if polarity not in ("pm1", "01"):
            raise EventFormatError(f"polarity encoding must be 'pm1' or '01', got {polarity!r}")
        if t.is_floating_point():
            raise EventFormatError("events.t: expected integer microseconds, got a floating tensor")
        if p.is_floating_point():
            bad = p != torch.round(p)
            if bool(bad.any()):
                i = int(torch.nonzero(bad)[0])
                raise EventFormatError(f"events.p[{i}] = {float(p[i])}: polarity must be an integer value")
        if polarity == "01":
            bad = (p != 0) & (p != 1)
            if bool(bad.any()):
                i = int(torch.nonzero(bad)[0])
                raise EventFormatError(
                    f"events.p[{i}] = {p[i].item()}: with polarity='01' values must be 0 or 1"
                )
            p = p.to(torch.int8) * 2 - 1
        else:
            p = p.to(torch.int8) if p.dtype != torch.int8 else p
            # values outside {-1, +1} are reported by the validator (int8 casting keeps small ints exact)
        return cls(x=x, y=y, t=t.to(torch.int64), p=p.to(torch.int8), height=int(height), width=int(width))

    @classmethod
    def from_structured(
        cls, array: np.ndarray, height: int, width: int, polarity: Literal["pm1", "01", "auto"] = "auto"
    ) -> Events:
        """Build from a numpy structured array with fields ``x, y, t, p``.

        ``polarity="auto"`` reads {0, 1} as 0 -> -1 and {-1, +1} as is (an array holding only 1s is
        read as all positive under both encodings).
        """
        names = array.dtype.names or ()
        missing = [f for f in ("x", "y", "t", "p") if f not in names]
        if missing:
            raise EventFormatError(f"structured events: missing fields {missing}, have {list(names)}")
        p = np.asarray(array["p"])
        if polarity == "auto":
            polarity = "01" if p.size and (p == 0).any() else "pm1"
        return cls.from_numpy(array["x"], array["y"], array["t"], p, height, width, polarity=polarity)

    @classmethod
    def empty(
        cls,
        height: int,
        width: int,
        coord_dtype: torch.dtype = torch.int16,
        device: torch.device | str | None = None,
    ) -> Events:
        """An empty stream (N = 0) for a sensor of size ``(height, width)``."""
        z = torch.zeros(0, dtype=coord_dtype, device=device)
        return cls(
            x=z,
            y=z.clone(),
            t=torch.zeros(0, dtype=torch.int64, device=device),
            p=torch.zeros(0, dtype=torch.int8, device=device),
            height=height,
            width=width,
        )

    # ------------------------------------------------------------------ basic properties
    def __len__(self) -> int:
        return int(self.t.numel())

    def __repr__(self) -> str:
        span = f"t=[{self.t_start_us}, {self.t_end_us}] µs" if len(self) else "empty"
        return (
            f"Events(n={len(self)}, size=({self.height}, {self.width}), {span}, "
            f"coords={self.x.dtype}, device={self.device})"
        )

    @property
    def device(self) -> torch.device:
        """Device of the tensors."""
        return self.t.device

    @property
    def is_rectified(self) -> bool:
        """True for float (sub-pixel) coordinates."""
        return self.x.dtype == torch.float32

    @property
    def sensor_size(self) -> tuple[int, int]:
        """``(height, width)``."""
        return (self.height, self.width)

    @property
    def t_start_us(self) -> int:
        """Timestamp of the first event (µs); raises on an empty stream."""
        if not len(self):
            raise EventFormatError("events: an empty stream has no start time")
        return int(self.t[0])

    @property
    def t_end_us(self) -> int:
        """Timestamp of the last event (µs, inclusive); raises on an empty stream."""
        if not len(self):
            raise EventFormatError("events: an empty stream has no end time")
        return int(self.t[-1])

    def _replace(self, x: torch.Tensor, y: torch.Tensor, t: torch.Tensor, p: torch.Tensor) -> Events:
        return Events(x=x, y=y, t=t, p=p, height=self.height, width=self.width, validate=False)

    # ------------------------------------------------------------------ slicing
    def __getitem__(self, index: slice) -> Events:
        """Slice by event index (``ev[i0:i1]``; steps other than 1 are rejected: order must be kept)."""
        if not isinstance(index, slice) or index.step not in (None, 1):
            raise TypeError("Events supports only contiguous slices ev[i0:i1]")
        return self._replace(self.x[index], self.y[index], self.t[index], self.p[index])

    def index_range(self, t0_us: int, t1_us: int) -> tuple[int, int]:
        """Indices ``(i0, i1)`` of the events with ``t0_us <= t < t1_us`` (binary search)."""
        if t1_us < t0_us:
            raise ValueError(f"slice_time: t1_us={t1_us} < t0_us={t0_us}")
        bounds = torch.tensor([int(t0_us), int(t1_us)], dtype=torch.int64, device=self.t.device)
        i0, i1 = torch.searchsorted(self.t, bounds, right=False).tolist()
        return int(i0), int(i1)

    def slice_time(self, t0_us: int, t1_us: int) -> Events:
        """Events in the half-open window ``[t0_us, t1_us)`` (µs), found by binary search.

        Example:
            >>> ev = Events.from_numpy([0, 1, 2], [0, 0, 0], [5, 10, 15], [1, 1, -1], 1, 3)
            >>> ev.slice_time(10, 15).t.tolist()
            [10]
        """
        i0, i1 = self.index_range(t0_us, t1_us)
        return self[i0:i1]

    def to(self, device: torch.device | str) -> Events:
        """Copy to ``device`` (no validation repeated)."""
        return self._replace(self.x.to(device), self.y.to(device), self.t.to(device), self.p.to(device))

    def to_numpy(self) -> dict[str, np.ndarray]:
        """Plain numpy arrays ``{"x", "y", "t", "p"}`` (CPU copies)."""
        return {k: getattr(self, k).detach().cpu().numpy() for k in ("x", "y", "t", "p")}

    def shift_time(self, dt_us: int) -> Events:
        """Return a copy with ``t + dt_us`` (new object; the caller's stream is untouched)."""
        return self._replace(self.x, self.y, self.t + int(dt_us), self.p)

    @staticmethod
    def concat(streams: Sequence[Events]) -> Events:
        """Concatenate streams of one sensor in time order.

        Raises:
            EventFormatError: for different sensor sizes, mixed coordinate dtypes, or streams that
                overlap in time (a later stream starting before the previous one ends).
        """
        if not streams:
            raise ValueError("Events.concat: need at least one stream")
        h, w = streams[0].height, streams[0].width
        for i, s in enumerate(streams):
            if (s.height, s.width) != (h, w):
                raise EventFormatError(
                    f"Events.concat: stream {i} has size {(s.height, s.width)}, expected {(h, w)}"
                )
            if s.x.dtype != streams[0].x.dtype:
                raise EventFormatError(
                    f"Events.concat: stream {i} coords {s.x.dtype} != {streams[0].x.dtype}"
                )
        nonempty = [s for s in streams if len(s)]
        for a, b in zip(nonempty, nonempty[1:]):
            if b.t_start_us < a.t_end_us:
                raise EventFormatError(
                    f"Events.concat: a stream starts at {b.t_start_us} µs before the previous ends at "
                    f"{a.t_end_us} µs (streams must be in time order)"
                )
        cat = torch.cat
        return Events(
            x=cat([s.x for s in streams]),
            y=cat([s.y for s in streams]),
            t=cat([s.t for s in streams]),
            p=cat([s.p for s in streams]),
            height=h,
            width=w,
            validate=False,
        )

    # ------------------------------------------------------------------ windows
    def iter_time_windows(
        self,
        window_us: int,
        stride_us: int | None = None,
        t_start_us: int | None = None,
        t_end_us: int | None = None,
    ) -> Iterator[tuple[int, int, Events]]:
        """Iterate over fixed-duration windows ``[t0, t0 + window_us)``.

        Args:
            window_us: window length (µs, > 0).
            stride_us: step between window starts (default ``window_us``: tiling windows).
            t_start_us: first window start (default: the first event's time).
            t_end_us: windows start before this time (default: last event time + 1, so every event
                lies in some window when ``stride_us == window_us``).

        Yields:
            ``(t0_us, t1_us, events)``; empty windows are yielded too (as empty streams).
        """
        if window_us <= 0:
            raise ValueError(f"window_us must be > 0, got {window_us}")
        stride = window_us if stride_us is None else int(stride_us)
        if stride <= 0:
            raise ValueError(f"stride_us must be > 0, got {stride}")
        if not len(self) and (t_start_us is None or t_end_us is None):
            return
        start = self.t_start_us if t_start_us is None else int(t_start_us)
        end = self.t_end_us + 1 if t_end_us is None else int(t_end_us)
        t0 = start
        while t0 < end:
            t1 = t0 + window_us
            yield t0, t1, self.slice_time(t0, t1)
            t0 += stride

    def iter_count_windows(self, count: int, stride: int | None = None) -> Iterator[Events]:
        """Iterate over windows of ``count`` consecutive events (the last one may be shorter).

        Args:
            count: events per window (> 0).
            stride: step in events between window starts (default ``count``: tiling).
        """
        if count <= 0:
            raise ValueError(f"count must be > 0, got {count}")
        step = count if stride is None else int(stride)
        if step <= 0:
            raise ValueError(f"stride must be > 0, got {step}")
        n = len(self)
        for i0 in range(0, n, step):
            yield self[i0 : min(i0 + count, n)]
