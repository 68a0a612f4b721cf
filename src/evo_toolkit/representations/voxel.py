"""Event voxel grids, exactly as E-RAFT builds them (DSEC: trilinear; MVSEC: linear in time).

E-RAFT (Gehrig et al., "E-RAFT: Dense Optical Flow from Event Cameras", 3DV 2021) feeds two voxel
grids of ``num_bins = 15`` channels to a RAFT-style network. This module reproduces its two
constructions to float rounding, batched over many windows with one scatter per chunk of events:

``mode="dsec"`` (E-RAFT's DSEC grids; ``docs/models.md`` §1):

* time normalised by the first and the last *event* of the window (not the window bounds):
  ``t_norm = (C - 1) * float32(t - t_first) / float32(t_last - t_first)``, in float32;
* value ``p`` in {-1, +1};
* trilinear splat: for the 8 corners ``xlim in {x0, x0 + 1}`` (``x0 = trunc(x)``, toward zero, as
  ``Tensor.int()`` does), ``ylim``, ``tlim``, weight
  ``p * (1 - |xlim - x|) * (1 - |ylim - y|) * (1 - |tlim - t_norm|)``; corners outside
  ``[0, W) x [0, H) x [0, C)`` are dropped. With integer pixel coordinates the x and y weights are
  exactly 1 and 0, so only the two time corners are splatted (same result, 4x less work).
  E-RAFT quirk kept on purpose: because of the truncation, a rectified coordinate in ``(-1, 0)``
  puts a *negative* weight ``x`` on pixel 1 (and one in ``(-2, -1)`` a negative weight on pixel 0);
* optional normalisation over the non-zero voxels (:func:`normalize_voxel_grid`).

``mode="mvsec"`` (E-RAFT's MVSEC grids, the construction of E2VID, Rebecq et al., CVPR 2019):
``ts = (C - 1) * (t - t_first) / (t_last - t_first)`` in float64, no spatial interpolation (pixel
``trunc(x), trunc(y)``), value split ``p * (1 - frac)`` to bin ``floor(ts)`` and ``p * frac`` to bin
``floor(ts) + 1``, same normalisation.

Numerics: the splat is one ``index_add_`` per chunk of up to ``CHUNK_EVENTS`` (4M) events with
E-RAFT's corner order and product association, so a window of one chunk reproduces E-RAFT's
un-normalised grid bit for bit (pinned by a test; on CPU the numba kernel does so for integer pixels,
and sums rectified pixels' identical terms in event order, equal to float32 rounding). Larger
windows, and CUDA (atomic adds in any order), sum in another order: values differ by float32
rounding, and a voxel whose contributions cancel to exactly 0 in one order but not in the other
enters or leaves the non-zero set of the normalisation (it then reads ``-mean/std``, ~1e-3, instead
of 0). The normalisation statistics are float64 sums in one fixed order, the same on the CPU kernel
and the torch path (:mod:`~evo_toolkit.representations._normstats`); E-RAFT's float32 ``mean()`` and
float64-accumulated ``std()`` of the non-zero voxels agree with them to float32 rounding.

Deviations from E-RAFT (only where E-RAFT's output is undefined or crashes):

* A window whose events all share one timestamp (in particular a single event): E-RAFT's DSEC code
  divides 0 by 0 and casts NaN to int (a zero grid on CPU, NaN on CUDA). We put every event at
  ``t_norm = 0`` (E2VID's ``deltaT = 1`` rule, which E-RAFT's MVSEC path uses). After
  normalisation one event at an integer pixel still gives a zero grid, as in E-RAFT: a single non-zero
  voxel has no unbiased std, so only the mean is subtracted.
* ``mode="mvsec"`` with pixels outside the sensor: E2VID indexes out of range; we drop them.
* An empty window gives a zero grid (E-RAFT crashes on ``t[-1]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from torch import nn

from evo_toolkit.events import Events
from evo_toolkit.representations import _kernels, _normstats
from evo_toolkit.representations._batch import CHUNK_EVENTS, FlatBatch, flatten_windows, pixel_index
from evo_toolkit.utils.checks import check_shape, checks_enabled

VoxelMode = Literal["dsec", "mvsec"]

__all__ = [
    "VoxelGrid",
    "events_to_voxel_grid",
    "events_to_voxel_grid_batch",
    "normalize_voxel_grid",
]


def _check_options(num_bins: int, mode: str) -> None:
    if isinstance(num_bins, bool) or not isinstance(num_bins, int) or num_bins < 1:
        raise ValueError(f"num_bins must be an int >= 1, got {num_bins!r}")
    if mode not in ("dsec", "mvsec"):
        raise ValueError(f"mode must be 'dsec' or 'mvsec', got {mode!r}")


def normalize_voxel_grid(voxel: torch.Tensor) -> torch.Tensor:
    """Normalise each grid over its non-zero voxels, as E-RAFT does.

    For every grid (the last three dimensions), the non-zero voxels ``v`` become
    ``(v - mean) / std`` with the unbiased standard deviation (torch's default). When ``std`` is 0 or
    undefined (a single non-zero voxel) only the mean is subtracted. Zeros stay zero, and a grid that
    is all zeros is returned unchanged.

    Args:
        voxel: ``(*, C, H, W)`` floating tensor (not modified).

    Returns:
        ``(*, C, H, W)`` new tensor of the same dtype and device.

    Raises:
        ShapeError: fewer than three dimensions.
        TypeError: not a floating tensor.

    Example:
        >>> v = torch.zeros(1, 2, 2); v[0, 0, 0] = 3.0; v[0, 1, 1] = 1.0
        >>> normalize_voxel_grid(v).flatten().tolist()
        [0.7071067690849304, 0.0, 0.0, -0.7071067690849304]
    """
    check_shape(voxel, "* C H W", "voxel")
    if not voxel.is_floating_point():
        raise TypeError(f"voxel: expected a floating tensor, got {voxel.dtype}")
    out = voxel.clone(memory_format=torch.contiguous_format)
    if out.numel():
        _normalize_(out.view(-1, *voxel.shape[-3:]))
    return out


def _normalize_(grids: torch.Tensor) -> torch.Tensor:
    """In-place non-zero normalisation of ``(B, C, H, W)`` (the caller owns ``grids``, contiguous).

    float32 CPU grids go through the numba kernel (same values, bit for bit), others through
    :func:`_normalize_torch_`.
    """
    if grids.device.type == "cpu" and grids.dtype == torch.float32 and grids.is_contiguous() and (
            _kernels.available()):
        return _kernels.normalize_(grids)
    return _normalize_torch_(grids)


def _normalize_torch_(grids: torch.Tensor) -> torch.Tensor:
    """The torch reference of :func:`_normalize_` (any device and floating dtype).

    The statistics are those of :mod:`~evo_toolkit.representations._normstats` (float64, one fixed
    summation order), the standardisation ``(v - mean) / std`` is in the grids' dtype.
    """
    b = grids.shape[0]
    v = grids.view(b, -1)
    stats = _normstats.slab_sums_torch(grids.view(b * grids.shape[1], -1))
    mean, std = _normstats.finish(*stats, b, v.dtype)
    nz = v != 0
    v.sub_(mean).div_(std).masked_fill_(~nz, 0.0)
    return grids


def _axis_corners(
    c: torch.Tensor, size: int, index_dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor]:
    """Corner indices ``(2, N)`` (clamped into range) and linear weights ``(2, N)`` (0 outside ``[0, size)``).

    ``c0 = trunc(c)`` (E-RAFT's ``.int()``), weights ``1 - |c0 - c|`` and ``1 - |c0 + 1 - c|``.
    Corner-major layout: the broadcasts below then run over the long contiguous event axis.
    """
    c0 = torch.trunc(c)
    corners = torch.stack((c0, c0 + 1))
    w = 1 - (corners - c).abs()
    valid = (corners >= 0) & (corners < size)
    w = torch.where(valid, w, torch.zeros((), dtype=w.dtype, device=w.device))
    return corners.clamp_(0, size - 1).to(index_dtype), w


def _window_terms(
    fb: FlatBatch, i0: int, i1: int, t_first: torch.Tensor, span: torch.Tensor, cells: int,
    index_dtype: torch.dtype,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | int]:
    """Per-event ``t - t_first`` (int64), the window's span and the flat offset of its grid."""
    t = fb.t[i0:i1]
    if fb.num_windows == 1:
        return t - t_first[0], span[0], 0
    win = fb.window_index(i0, i1)
    return t - t_first[win], span[win], (win * cells).to(index_dtype)


def _scatter_dsec(fb: FlatBatch, grid: torch.Tensor, num_bins: int, i0: int, i1: int,
                  t_first: torch.Tensor, span: torch.Tensor, index_dtype: torch.dtype) -> None:
    """Splat events ``i0:i1`` into the flat ``grid`` (``B * C * H * W``) with E-RAFT's DSEC weights."""
    h, w, c = fb.height, fb.width, num_bins
    hw = h * w
    dt, span_e, grid_off = _window_terms(fb, i0, i1, t_first, span, c * hw, index_dtype)
    # float32 exactly as E-RAFT: (t - t0) cast to float32, divided by float32(t_last - t0), times (C - 1)
    t_norm = dt.to(torch.float32) / span_e * (c - 1)
    value = fb.p[i0:i1].to(torch.float32)
    it, wt = _axis_corners(t_norm, c, index_dtype)
    it = it * hw + grid_off
    if not fb.is_rectified:
        # integer pixels: x/y weights are exactly 1 (corner x0) and 0 (corner x0 + 1)
        pix = fb.y[i0:i1].to(index_dtype) * w + fb.x[i0:i1].to(index_dtype)
        idx = it + pix
        src = value * wt
    else:
        ix, wx = _axis_corners(fb.x[i0:i1], w, index_dtype)
        iy, wy = _axis_corners(fb.y[i0:i1], h, index_dtype)
        # E-RAFT's association ((value * wx) * wy) * wt and its corner order (x outer, then y, then t)
        vxy = (value * wx)[:, None, :] * wy[None, :, :]
        src = vxy[:, :, None, :] * wt[None, None, :, :]
        idx = (ix[:, None, :] + iy[None, :, :] * w)[:, :, None, :] + it[None, None, :, :]
    grid.index_add_(0, idx.reshape(-1), src.reshape(-1))


def _scatter_mvsec(fb: FlatBatch, grid: torch.Tensor, num_bins: int, i0: int, i1: int,
                   t_first: torch.Tensor, span: torch.Tensor, index_dtype: torch.dtype) -> None:
    """Splat events ``i0:i1`` with E2VID's temporal-linear weights (float64 time, integer pixels)."""
    h, w, c = fb.height, fb.width, num_bins
    hw = h * w
    dt, span_e, grid_off = _window_terms(fb, i0, i1, t_first, span, c * hw, index_dtype)
    ts = (dt * (c - 1)).to(torch.float64) / span_e
    tis = torch.floor(ts)
    frac = (ts - tis).to(torch.float32)
    value = fb.p[i0:i1].to(torch.float32)
    src = torch.stack((value * (1.0 - frac), value * frac))
    bins = torch.stack((tis, tis + 1))
    ok = (bins >= 0) & (bins < c)
    pix, inside = pixel_index(fb, i0, i1)
    if inside is not None:
        ok &= inside
    src = torch.where(ok, src, torch.zeros((), dtype=src.dtype, device=src.device))
    idx = bins.clamp_(0, c - 1).to(index_dtype) * hw + (pix.to(index_dtype) + grid_off)
    grid.index_add_(0, idx.reshape(-1), src.reshape(-1))


def _voxel_from_flat(fb: FlatBatch, num_bins: int, normalize: bool, mode: str) -> torch.Tensor:
    """Voxel grids ``(B, C, H, W)``: the numba kernel on CPU (when available), else the torch path."""
    if fb.device.type == "cpu" and _kernels.available():
        return _voxel_from_flat_numba(fb, num_bins, normalize, mode)
    return _voxel_from_flat_torch(fb, num_bins, normalize, mode)


def _time_terms(fb: FlatBatch, mode: str) -> tuple[torch.Tensor, torch.Tensor]:
    """``(B,)`` first event time of each window and its span (float32 for dsec, float64 for mvsec; 1 if 0)."""
    t_first, t_last = fb.first_last_t()
    span_i = t_last - t_first
    span = span_i.to(torch.float32 if mode == "dsec" else torch.float64)
    span = torch.where(span_i == 0, torch.ones_like(span), span)  # all events at one time -> t_norm 0
    return t_first, span


def _voxel_from_flat_numba(fb: FlatBatch, num_bins: int, normalize: bool, mode: str) -> torch.Tensor:
    """Single-pass CPU kernel: the torch path's terms, in its order but for rectified ``dsec``."""
    b, c, h, w = fb.num_windows, num_bins, fb.height, fb.width
    t_first, span = _time_terms(fb, mode)
    grid, stats = _kernels.voxel_grid(fb.x, fb.y, fb.t, fb.p, fb.offsets, t_first, span, c, h, w, mode,
                                      CHUNK_EVENTS, keys_sorted=checks_enabled(), stats=normalize)
    grid = grid.view(b, c, h, w)
    if normalize:
        _kernels.normalize_(grid, stats)
    return grid


def _voxel_from_flat_torch(fb: FlatBatch, num_bins: int, normalize: bool, mode: str) -> torch.Tensor:
    """The torch path (any device; the reference of the CPU kernel)."""
    b, c, h, w = fb.num_windows, num_bins, fb.height, fb.width
    grid = torch.zeros(b * c * h * w, dtype=torch.float32, device=fb.device)
    n = fb.num_events
    if n:
        t_first, span = _time_terms(fb, mode)
        scatter = _scatter_dsec if mode == "dsec" else _scatter_mvsec
        index_dtype = torch.int32 if grid.numel() < 2**31 else torch.int64
        for i0 in range(0, n, CHUNK_EVENTS):
            scatter(fb, grid, c, i0, min(i0 + CHUNK_EVENTS, n), t_first, span, index_dtype)
    grid = grid.view(b, c, h, w)
    if normalize:
        _normalize_torch_(grid)
    return grid


def events_to_voxel_grid(
    events: Events, num_bins: int = 15, normalize: bool = True, mode: VoxelMode = "dsec"
) -> torch.Tensor:
    """Build E-RAFT's voxel grid of one window of events.

    See the module docstring for the exact construction (trilinear in x, y, t for ``"dsec"``;
    linear in time for ``"mvsec"``) and the documented deviations.

    Args:
        events: the window's events, sorted by time; integer or rectified float32 coordinates
            (float coordinates outside the sensor are dropped corner by corner, as in E-RAFT).
        num_bins: number of temporal bins ``C`` (E-RAFT: 15).
        normalize: normalise the non-zero voxels to zero mean and unit (unbiased) std.
        mode: ``"dsec"`` (E-RAFT's DSEC loader) or ``"mvsec"`` (E-RAFT's MVSEC loader / E2VID).

    Returns:
        ``(C, H, W)`` float32 on the events' device; all zeros for an empty window.

    Raises:
        EventFormatError: wrong field dtypes, integer coordinates outside the sensor, timestamps
            that decrease (the last two checks are skipped with ``EVO_TOOLKIT_DISABLE_CHECKS=1``).
        ValueError: ``num_bins < 1`` or an unknown ``mode``.

    Example:
        >>> ev = Events.from_numpy(x=[0, 1], y=[0, 0], t=[0, 10], p=[1, -1], height=1, width=2)
        >>> events_to_voxel_grid(ev, num_bins=2, normalize=False).tolist()
        [[[1.0, 0.0]], [[0.0, -1.0]]]
    """
    _check_options(num_bins, mode)
    fb = flatten_windows(events, None, "events")
    return _voxel_from_flat(fb, num_bins, normalize, mode)[0]


def events_to_voxel_grid_batch(
    events: Events | Sequence[Events],
    offsets: torch.Tensor | None = None,
    num_bins: int = 15,
    normalize: bool = True,
    mode: VoxelMode = "dsec",
) -> torch.Tensor:
    """Voxel grids of ``B`` windows at once (one scatter per chunk of events, no loop over windows).

    Each window is normalised in time by its own first and last event and normalised in value on its
    own, so the result equals stacking :func:`events_to_voxel_grid` over the windows.

    Args:
        events: one stream holding the ``B`` windows back to back (with ``offsets``), or a list of
            ``B`` windows of one sensor.
        offsets: ``(B + 1,)`` int64 CSR offsets: window ``b`` is ``events[offsets[b]:offsets[b+1]]``.
            Timestamps need to be sorted only inside each window.
        num_bins: number of temporal bins ``C``.
        normalize: per-window non-zero normalisation (see :func:`normalize_voxel_grid`).
        mode: ``"dsec"`` or ``"mvsec"`` (see the module docstring).

    Returns:
        ``(B, C, H, W)`` float32 on the events' device (zero grids for empty windows).

    Raises:
        EventFormatError: bad dtypes or offsets (not starting at 0, not ending at ``N``, decreasing),
            integer coordinates outside the sensor, timestamps decreasing inside a window.
        ShapeError: ``offsets`` not of shape ``(B + 1,)``.
        ValueError: ``num_bins < 1`` or an unknown ``mode``.

    Example:
        >>> ev = Events.from_numpy(x=[0, 1, 1], y=[0, 0, 0], t=[0, 10, 20], p=[1, -1, 1], height=1, width=2)
        >>> events_to_voxel_grid_batch(ev, torch.tensor([0, 2, 3]), num_bins=2, normalize=False).shape
        torch.Size([2, 2, 1, 2])
    """
    _check_options(num_bins, mode)
    fb = flatten_windows(events, offsets, "events")
    return _voxel_from_flat(fb, num_bins, normalize, mode)


class VoxelGrid(nn.Module):
    """E-RAFT's voxel grid as a module (see :func:`events_to_voxel_grid`).

    Args:
        num_bins: number of temporal bins ``C`` (E-RAFT: 15).
        normalize: non-zero mean/std normalisation per window.
        mode: ``"dsec"`` (trilinear, E-RAFT's DSEC loader) or ``"mvsec"`` (linear in time).

    Shape:
        - Input: one :class:`Events` window -> output ``(C, H, W)``; an :class:`Events` stream with
          ``offsets`` ``(B + 1,)`` or a list of ``B`` windows -> output ``(B, C, H, W)``.
        - Output: float32 on the events' device.

    Example:
        >>> ev = Events.from_numpy(x=[0, 1], y=[0, 0], t=[0, 10], p=[1, -1], height=1, width=2)
        >>> VoxelGrid(num_bins=2)(ev).shape
        torch.Size([2, 1, 2])
    """

    def __init__(self, num_bins: int = 15, normalize: bool = True, mode: VoxelMode = "dsec") -> None:
        super().__init__()
        _check_options(num_bins, mode)
        self.num_bins = num_bins
        self.normalize = normalize
        self.mode = mode

    def extra_repr(self) -> str:
        """Configuration shown in ``repr``."""
        return f"num_bins={self.num_bins}, normalize={self.normalize}, mode={self.mode!r}"

    def forward(self, events: Events | Sequence[Events], offsets: torch.Tensor | None = None) -> torch.Tensor:
        """Voxelise one window, or ``B`` windows (list, or stream + ``offsets``)."""
        if isinstance(events, Events) and offsets is None:
            return events_to_voxel_grid(events, self.num_bins, self.normalize, self.mode)
        return events_to_voxel_grid_batch(events, offsets, self.num_bins, self.normalize, self.mode)
