"""Exponential-decay time surfaces, one channel per polarity.

The time surface of Lagorce et al. (HOTS, TPAMI 2017) in its common dense form: for every pixel
and polarity, ``exp(-(t_ref - t_last) / tau)`` where ``t_last`` is the time of the most recent event
of that polarity at that pixel and ``t_ref`` the reference time of the window (by default its last
event); 0 where the pixel saw no event of that polarity. Values lie in ``(0, 1]``.
Float coordinates are truncated toward zero and pixels outside the sensor are dropped, as in
:mod:`evo_toolkit.representations.histogram`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from evo_toolkit.events import Events
from evo_toolkit.representations import _kernels
from evo_toolkit.representations._batch import CHUNK_EVENTS, FlatBatch, flatten_windows, pixel_index
from evo_toolkit.utils.errors import ShapeError

__all__ = ["TimeSurface", "events_to_time_surface", "events_to_time_surface_batch"]

_NONE = torch.iinfo(torch.int64).min  # "no event yet" marker of the latest-timestamp map


def _check_tau(tau_us: float) -> float:
    if isinstance(tau_us, bool) or not isinstance(tau_us, (int, float)) or not tau_us > 0:
        raise ValueError(f"tau_us must be a positive number of microseconds, got {tau_us!r}")
    return float(tau_us)


def _latest_times(fb: FlatBatch) -> torch.Tensor:
    """``(B * 2 * H * W,)`` int64 time of the latest event per (window, polarity, pixel), ``_NONE`` if none.

    The numba kernel on CPU (when available), else :func:`_latest_times_torch` (the reference).
    """
    if fb.device.type == "cpu" and _kernels.available():
        return _kernels.pixel_scatter(fb.x, fb.y, fb.t, fb.p, fb.offsets, fb.height, fb.width, latest=True)
    return _latest_times_torch(fb)


def _latest_times_torch(fb: FlatBatch) -> torch.Tensor:
    """The torch path of :func:`_latest_times` (any device)."""
    b, h, w = fb.num_windows, fb.height, fb.width
    hw = h * w
    total = b * 2 * hw
    latest = torch.full((total + 1,), _NONE, dtype=torch.int64, device=fb.device)  # last slot: dropped events
    for i0 in range(0, fb.num_events, CHUNK_EVENTS):
        i1 = min(i0 + CHUNK_EVENTS, fb.num_events)
        pix, inside = pixel_index(fb, i0, i1)
        neg = (fb.p[i0:i1] < 0).to(torch.int64)
        idx = fb.window_index(i0, i1) * (2 * hw) + neg * hw + pix
        if inside is not None:
            idx = torch.where(inside, idx, torch.full_like(idx, total))
        latest.scatter_reduce_(0, idx, fb.t[i0:i1], reduce="amax", include_self=True)
    return latest[:total]


def _time_surface_from_flat(
    fb: FlatBatch, tau_us: float, t_ref_us: int | torch.Tensor | None
) -> torch.Tensor:
    b, h, w = fb.num_windows, fb.height, fb.width
    latest = _latest_times(fb).view(b, 2 * h * w)
    _, t_last = fb.first_last_t()
    if t_ref_us is None:
        t_ref = t_last
    else:
        t_ref = torch.as_tensor(t_ref_us, dtype=torch.int64, device=fb.device).reshape(-1)
        if t_ref.numel() not in (1, b):
            raise ShapeError(f"t_ref_us: expected one time or shape ({b},), got {tuple(t_ref.shape)}")
        t_ref = t_ref.expand(b)
        nonempty = torch.tensor([c > 0 for c in fb.counts], device=fb.device)
        late = nonempty & (t_last > t_ref)
        if bool(late.any()):
            i = int(torch.nonzero(late)[0])
            raise ValueError(f"t_ref_us: window {i} has events up to {int(t_last[i])} µs, after its "
                             f"reference time {int(t_ref[i])} µs (t_ref_us must be >= the last event)")
    if fb.device.type == "cpu" and _kernels.available():
        return _kernels.time_decay(latest.view(-1), t_ref, tau_us, 2 * h * w).view(b, 2, h, w)
    seen = latest != _NONE
    age = (t_ref[:, None] - torch.where(seen, latest, t_ref[:, None])).to(torch.float32)
    surf = torch.exp(age / -tau_us)
    surf = torch.where(seen, surf, torch.zeros((), dtype=surf.dtype, device=surf.device))
    return surf.view(b, 2, h, w)


def events_to_time_surface(
    events: Events, tau_us: float = 50_000.0, t_ref_us: int | None = None
) -> torch.Tensor:
    """Exponential-decay time surface of one window (one channel per polarity).

    Args:
        events: one window; integer or float32 coordinates.
        tau_us: decay constant in microseconds (> 0).
        t_ref_us: reference time in µs (e.g. the window end); default the window's last event.
            Must not be earlier than the last event.

    Returns:
        ``(2, H, W)`` float32 in ``[0, 1]``: channel 0 positive, channel 1 negative events,
        ``exp(-(t_ref - t_last) / tau_us)`` where a pixel saw an event, 0 elsewhere.

    Raises:
        ValueError: ``tau_us <= 0`` or ``t_ref_us`` before the last event.
        EventFormatError: wrong field dtypes or integer coordinates outside the sensor.

    Example:
        >>> ev = Events.from_numpy(x=[0, 1], y=[0, 0], t=[0, 100], p=[1, -1], height=1, width=2)
        >>> [round(v, 4) for v in events_to_time_surface(ev, tau_us=100.0).flatten().tolist()]
        [0.3679, 0.0, 0.0, 1.0]
    """
    fb = flatten_windows(events, None, "events")
    return _time_surface_from_flat(fb, _check_tau(tau_us), t_ref_us)[0]


def events_to_time_surface_batch(
    events: Events | Sequence[Events],
    offsets: torch.Tensor | None = None,
    tau_us: float = 50_000.0,
    t_ref_us: int | torch.Tensor | None = None,
) -> torch.Tensor:
    """Time surfaces of ``B`` windows at once (see :func:`events_to_time_surface`).

    Args:
        events: one stream with ``offsets``, or a list of ``B`` windows of one sensor.
        offsets: ``(B + 1,)`` int64 CSR offsets into ``events``.
        tau_us: decay constant in microseconds (> 0).
        t_ref_us: one reference time for all windows, or ``(B,)`` int64 µs; default each window's
            last event.

    Returns:
        ``(B, 2, H, W)`` float32.

    Raises:
        ValueError: ``tau_us <= 0`` or a reference time before its window's last event.
        EventFormatError: bad dtypes or offsets, integer coordinates outside the sensor.
        ShapeError: ``offsets`` not of shape ``(B + 1,)``, or ``t_ref_us`` neither one time nor ``(B,)``.
    """
    fb = flatten_windows(events, offsets, "events")
    return _time_surface_from_flat(fb, _check_tau(tau_us), t_ref_us)


class TimeSurface(nn.Module):
    """Exponential-decay time surface as a module (see :func:`events_to_time_surface`).

    Args:
        tau_us: decay constant in microseconds (> 0).

    Shape:
        - Input: one :class:`Events` window -> ``(2, H, W)``; a stream with ``offsets`` ``(B + 1,)``
          or a list of ``B`` windows -> ``(B, 2, H, W)``. Optional ``t_ref_us`` as in the function.
        - Output: float32 in ``[0, 1]``, channel 0 positive, channel 1 negative.

    Example:
        >>> ev = Events.from_numpy(x=[0], y=[0], t=[5], p=[1], height=1, width=1)
        >>> TimeSurface(tau_us=10.0)(ev).flatten().tolist()
        [1.0, 0.0]
    """

    def __init__(self, tau_us: float = 50_000.0) -> None:
        super().__init__()
        self.tau_us = _check_tau(tau_us)

    def extra_repr(self) -> str:
        """Configuration shown in ``repr``."""
        return f"tau_us={self.tau_us}"

    def forward(
        self,
        events: Events | Sequence[Events],
        offsets: torch.Tensor | None = None,
        t_ref_us: int | torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Time surface of one window, or of ``B`` windows (list, or stream + ``offsets``)."""
        if isinstance(events, Events) and offsets is None:
            t_ref = t_ref_us if t_ref_us is None or isinstance(t_ref_us, int) else int(t_ref_us)
            return events_to_time_surface(events, self.tau_us, t_ref)
        return events_to_time_surface_batch(events, offsets, self.tau_us, t_ref_us)
