"""Per-polarity event counts: EV-FlowNet's 2-channel input.

tudelft/event_flow (``dataloader/encodings.py events_to_channels``, used by its EV-FlowNet with
``encoding: cnt``) stacks ``[positive count, negative count]``, both >= 0, at pixel
``(y.long(), x.long())``. We keep that channel order and the truncation of float coordinates;
pixels outside the sensor are dropped (event_flow would index out of range).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from evo_toolkit.events import Events
from evo_toolkit.representations import _kernels
from evo_toolkit.representations._batch import CHUNK_EVENTS, FlatBatch, flatten_windows, pixel_index

__all__ = ["EventHistogram", "events_to_histogram", "events_to_histogram_batch"]


def _histogram_from_flat(fb: FlatBatch) -> torch.Tensor:
    """``(B, 2, H, W)`` counts: the numba kernel on CPU (when available), else the torch path."""
    if fb.device.type == "cpu" and _kernels.available():
        out = _kernels.pixel_scatter(fb.x, fb.y, fb.t, fb.p, fb.offsets, fb.height, fb.width, latest=False)
        return out.view(fb.num_windows, 2, fb.height, fb.width)
    return _histogram_from_flat_torch(fb)


def _histogram_from_flat_torch(fb: FlatBatch) -> torch.Tensor:
    """The torch path (any device; the reference of the CPU kernel)."""
    b, h, w = fb.num_windows, fb.height, fb.width
    hw = h * w
    out = torch.zeros(b * 2 * hw, dtype=torch.float32, device=fb.device)
    for i0 in range(0, fb.num_events, CHUNK_EVENTS):
        i1 = min(i0 + CHUNK_EVENTS, fb.num_events)
        pix, inside = pixel_index(fb, i0, i1)
        neg = (fb.p[i0:i1] < 0).to(torch.int64)
        idx = fb.window_index(i0, i1) * (2 * hw) + neg * hw + pix
        src = torch.ones(i1 - i0, dtype=torch.float32, device=fb.device) if inside is None else inside.to(
            torch.float32)
        out.scatter_add_(0, idx, src)
    return out.view(b, 2, h, w)


def events_to_histogram(events: Events) -> torch.Tensor:
    """Count the events of each polarity at each pixel (EV-FlowNet's ``event_cnt`` input).

    Args:
        events: one window; integer or float32 coordinates (float ones are truncated toward zero,
            pixels outside the sensor are dropped).

    Returns:
        ``(2, H, W)`` float32 counts: channel 0 = positive events, channel 1 = negative events
        (both >= 0), on the events' device. Zeros for an empty window.

    Raises:
        EventFormatError: wrong field dtypes or integer coordinates outside the sensor.

    Example:
        >>> ev = Events.from_numpy(x=[0, 0, 1], y=[0, 0, 0], t=[0, 1, 2], p=[1, 1, -1], height=1, width=2)
        >>> events_to_histogram(ev).tolist()
        [[[2.0, 0.0]], [[0.0, 1.0]]]
    """
    return _histogram_from_flat(flatten_windows(events, None, "events"))[0]


def events_to_histogram_batch(
    events: Events | Sequence[Events], offsets: torch.Tensor | None = None
) -> torch.Tensor:
    """Per-polarity counts of ``B`` windows at once (see :func:`events_to_histogram`).

    Args:
        events: one stream with ``offsets``, or a list of ``B`` windows of one sensor.
        offsets: ``(B + 1,)`` int64 CSR offsets into ``events``.

    Returns:
        ``(B, 2, H, W)`` float32.

    Raises:
        EventFormatError: bad dtypes or offsets, integer coordinates outside the sensor.
        ShapeError: ``offsets`` not of shape ``(B + 1,)``.
    """
    return _histogram_from_flat(flatten_windows(events, offsets, "events"))


class EventHistogram(nn.Module):
    """Per-polarity event counts as a module (see :func:`events_to_histogram`).

    Shape:
        - Input: one :class:`Events` window -> ``(2, H, W)``; a stream with ``offsets`` ``(B + 1,)``
          or a list of ``B`` windows -> ``(B, 2, H, W)``.
        - Output: float32 counts, channel 0 positive, channel 1 negative.

    Example:
        >>> ev = Events.from_numpy(x=[0], y=[0], t=[0], p=[-1], height=1, width=1)
        >>> EventHistogram()(ev).flatten().tolist()
        [0.0, 1.0]
    """

    def forward(self, events: Events | Sequence[Events], offsets: torch.Tensor | None = None) -> torch.Tensor:
        """Count one window, or ``B`` windows (list, or stream + ``offsets``)."""
        if isinstance(events, Events) and offsets is None:
            return events_to_histogram(events)
        return events_to_histogram_batch(events, offsets)
