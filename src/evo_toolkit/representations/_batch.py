"""Private helpers: turn an :class:`Events` stream (+ CSR offsets) or a list of windows into flat tensors.

Every representation in this package works on a *batch of windows* stored CSR style: one
concatenated stream and ``offsets`` of shape ``(B + 1,)`` (int64), the events of window ``b`` being
``offsets[b]:offsets[b + 1]``. A single window is the batch with ``offsets = [0, N]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from evo_toolkit.events import Events
from evo_toolkit.representations import _kernels
from evo_toolkit.utils.checks import checks_enabled
from evo_toolkit.utils.errors import EventFormatError, ShapeError

#: Events processed per scatter call. Bounds the temporaries (about 8 corners x (int32 index + float32
#: weight) = 64 bytes per event, ~270 MB per chunk) while keeping a typical DSEC 100 ms window in one
#: chunk, so that on CPU the accumulation order (hence every float32 rounding) equals E-RAFT's.
CHUNK_EVENTS = 1 << 22


@dataclass(frozen=True)
class FlatBatch:
    """A batch of event windows as flat tensors (internal).

    Attributes:
        x, y: ``(N,)`` coordinates (integer or float32, as in :class:`Events`).
        t: ``(N,)`` int64 µs.
        p: ``(N,)`` int8 in {-1, +1}.
        offsets: ``(B + 1,)`` int64 CSR offsets on the events' device.
        counts: ``B`` python ints, events per window.
        height, width: sensor size.
    """

    x: torch.Tensor
    y: torch.Tensor
    t: torch.Tensor
    p: torch.Tensor
    offsets: torch.Tensor
    counts: list[int]
    height: int
    width: int

    @property
    def num_windows(self) -> int:
        """``B``."""
        return len(self.counts)

    @property
    def num_events(self) -> int:
        """``N``."""
        return int(self.t.numel())

    @property
    def device(self) -> torch.device:
        """Device of the event tensors."""
        return self.t.device

    @property
    def is_rectified(self) -> bool:
        """True for float (sub-pixel) coordinates."""
        return self.x.is_floating_point()

    def window_index(self, start: int = 0, stop: int | None = None) -> torch.Tensor:
        """``(stop - start,)`` int64 window id of the events ``start:stop``."""
        stop = self.num_events if stop is None else stop
        if self.num_windows == 1:
            return torch.zeros(stop - start, dtype=torch.int64, device=self.device)
        counts = torch.tensor(self.counts, dtype=torch.int64, device=self.device)
        ids = torch.repeat_interleave(
            torch.arange(self.num_windows, device=self.device), counts, output_size=self.num_events
        )
        return ids[start:stop]

    def first_last_t(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B,)`` int64 times of the first and the last event of each window (0 for empty windows)."""
        n = self.num_events
        if n == 0:
            z = torch.zeros(self.num_windows, dtype=torch.int64, device=self.device)
            return z, z.clone()
        first = self.t[self.offsets[:-1].clamp(max=n - 1)]
        last = self.t[(self.offsets[1:] - 1).clamp(min=0)]
        empty = self.offsets[1:] == self.offsets[:-1]
        return first.masked_fill(empty, 0), last.masked_fill(empty, 0)


def _check_events_fields(ev: Events, name: str) -> None:
    """Cheap dtype checks (no data access) for streams built with ``validate=False``."""
    if not isinstance(ev, Events):
        raise EventFormatError(f"{name}: expected an evo_toolkit.events.Events, got {type(ev).__name__}")
    ev.check_dtypes(name)


def _check_offsets(offsets: torch.Tensor, n: int) -> list[int]:
    if not isinstance(offsets, torch.Tensor):
        raise ShapeError(f"offsets: expected a (B+1,) int64 tensor, got {type(offsets).__name__}")
    if offsets.dim() != 1 or offsets.numel() < 2:
        raise ShapeError(f"offsets: expected shape (B+1,) with B >= 1, got {tuple(offsets.shape)}")
    if offsets.dtype != torch.int64:
        raise EventFormatError(f"offsets: expected int64, got {offsets.dtype}")
    off = offsets.tolist()
    if off[0] != 0 or off[-1] != n:
        raise EventFormatError(f"offsets: must start at 0 and end at the number of events {n}, got "
                               f"[{off[0]}, ..., {off[-1]}]")
    counts = [b - a for a, b in zip(off[:-1], off[1:])]
    if min(counts) < 0:
        i = counts.index(min(counts))
        raise EventFormatError(f"offsets: must be non-decreasing, offsets[{i + 1}] = {off[i + 1]} < "
                               f"offsets[{i}] = {off[i]}")
    return counts


def flatten_windows(
    events: Events | Sequence[Events], offsets: torch.Tensor | None = None, name: str = "events"
) -> FlatBatch:
    """Bring the accepted inputs into one :class:`FlatBatch`.

    Args:
        events: one stream (a single window when ``offsets`` is None, else ``B`` windows), or a
            list of ``B`` windows of one sensor (concatenated here; mixed integer/float coordinates
            are promoted to float32).
        offsets: ``(B + 1,)`` int64 CSR offsets into ``events`` (only with a single stream).
        name: argument name for the error messages.

    Raises:
        EventFormatError: wrong dtypes, sensor sizes that differ, bad offsets, integer coordinates
            outside the sensor, timestamps that decrease inside a window.
        ShapeError: ``offsets`` of the wrong shape.
    """
    if isinstance(events, Events):
        _check_events_fields(events, name)
        n = len(events)
        if offsets is None:
            counts = [n]
            off = torch.tensor([0, n], dtype=torch.int64, device=events.device)
        else:
            counts = _check_offsets(offsets, n)
            off = offsets.to(events.device)
        fb = FlatBatch(events.x, events.y, events.t, events.p, off, counts, events.height, events.width)
    else:
        if offsets is not None:
            raise EventFormatError(f"{name}: offsets are only accepted with a single Events stream, "
                                   "not with a list of windows")
        windows = list(events)
        if not windows:
            raise EventFormatError(f"{name}: expected at least one window, got an empty list")
        for i, ev in enumerate(windows):
            _check_events_fields(ev, f"{name}[{i}]")
        h, w = windows[0].height, windows[0].width
        for i, ev in enumerate(windows):
            if (ev.height, ev.width) != (h, w):
                raise EventFormatError(f"{name}[{i}]: sensor size {(ev.height, ev.width)} differs from "
                                       f"{name}[0]'s {(h, w)}")
            if ev.device != windows[0].device:
                raise EventFormatError(f"{name}[{i}]: on {ev.device}, {name}[0] on {windows[0].device}")
        if any(ev.is_rectified for ev in windows):
            xs = [ev.x.to(torch.float32) for ev in windows]
            ys = [ev.y.to(torch.float32) for ev in windows]
        else:
            xs = [ev.x.to(torch.int32) for ev in windows]
            ys = [ev.y.to(torch.int32) for ev in windows]
        counts = [len(ev) for ev in windows]
        dev = windows[0].device
        off = torch.zeros(len(counts) + 1, dtype=torch.int64)
        off[1:] = torch.cumsum(torch.tensor(counts, dtype=torch.int64), 0)
        fb = FlatBatch(torch.cat(xs), torch.cat(ys), torch.cat([ev.t for ev in windows]),
                       torch.cat([ev.p for ev in windows]), off.to(dev), counts, h, w)
    if checks_enabled():
        _check_data(fb, name)
    return fb


def _check_data(fb: FlatBatch, name: str) -> None:
    """Data-dependent checks: integer coordinates in range, time sorted inside each window."""
    n = fb.num_events
    if n == 0:
        return
    if fb.device.type == "cpu" and _kernels.available():
        bad = dict(zip(("x", "y", "t"), _kernels.first_invalid(fb.x, fb.y, fb.t, fb.offsets, fb.height,
                                                                fb.width)))
    else:
        bad = _first_invalid_torch(fb)
    for field, v, size in (("x", fb.x, fb.width), ("y", fb.y, fb.height)):
        i = bad[field]
        if i >= 0:
            dim = "width" if field == "x" else "height"
            raise EventFormatError(f"{name}.{field}[{i}] = {int(v[i])} outside the sensor: expected "
                                   f"0 <= {field} < {dim} = {size}")
    i = bad["t"]
    if i >= 0:
        raise EventFormatError(f"{name}.t[{i}] = {int(fb.t[i])} < {name}.t[{i - 1}] = "
                               f"{int(fb.t[i - 1])}: timestamps must be sorted non-decreasing inside "
                               "each window")


def _first_invalid_torch(fb: FlatBatch) -> dict[str, int]:
    """The torch version of ``_kernels.first_invalid`` (any device): first bad ``x``, ``y``, ``t`` or -1."""
    n = fb.num_events
    bad = {"x": -1, "y": -1, "t": -1}
    if not fb.is_rectified:
        for field, v, size in (("x", fb.x, fb.width), ("y", fb.y, fb.height)):
            lo, hi = torch.aminmax(v)
            if int(lo) < 0 or int(hi) >= size:
                bad[field] = int(torch.nonzero((v < 0) | (v >= size))[0])
    if n > 1:
        dec = fb.t[1:] < fb.t[:-1]
        if fb.num_windows > 1:
            # a decrease across a window boundary is allowed (windows may come from different streams)
            starts = fb.offsets[1:-1]
            starts = starts[(starts > 0) & (starts < n)] - 1
            dec[starts] = False
        if bool(dec.any()):
            bad["t"] = int(torch.nonzero(dec)[0]) + 1
    return bad


def pixel_index(fb: FlatBatch, i0: int, i1: int) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Flat pixel index ``y * W + x`` (int64) of events ``i0:i1`` and their in-sensor mask.

    Integer coordinates are used as they are (the mask is ``None``: all inside, checked upstream).
    Float coordinates are truncated toward zero (``Tensor.long()``, as event_flow and E2VID do)
    and pixels outside the sensor are flagged ``False`` (their index is clamped to a valid one).
    """
    x, y = fb.x[i0:i1], fb.y[i0:i1]
    if not fb.is_rectified:
        return y.to(torch.int64) * fb.width + x.to(torch.int64), None
    xs, ys = torch.trunc(x), torch.trunc(y)
    inside = (xs >= 0) & (xs < fb.width) & (ys >= 0) & (ys < fb.height)
    xs = xs.clamp_(0, fb.width - 1).to(torch.int64)
    ys = ys.clamp_(0, fb.height - 1).to(torch.int64)
    return ys * fb.width + xs, inside
