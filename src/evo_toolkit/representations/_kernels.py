"""Single-pass CPU kernels (numba) of the event representations; the torch code is the reference.

The torch implementations in :mod:`~evo_toolkit.representations.voxel`, ``histogram`` and
``time_surface`` are the reference (and the CUDA path). On CPU these kernels compute the same
results in one pass over the events, without the per-corner index/weight temporaries:

* **Voxel grids** add the torch path's float32 terms (the same operations and association). For
  integer pixels and the ``mvsec`` mode they also keep its *summation order*: events are taken chunk by
  chunk (``CHUNK_EVENTS``), and inside a chunk corner by corner, event by event. Every voxel therefore
  receives the same additions in the same order, so the un-normalised grid is bit for bit the torch
  path's. Rectified ``dsec`` grids (trilinear, eight corners) are filled event by event instead, all
  of an event's corners in a time bin at once. That reads and weighs each event once per bin instead
  of once per corner (about 2x faster), and it sums each voxel's terms in event order, not corner
  order. The values then agree to float32 rounding, within 1e-6 of the grid's largest magnitude, and
  a test pins this. As on CUDA, a voxel whose terms cancel to exactly 0 in one order but not in the
  other would change the non-zero set of the normalisation.
* **Work** comes in two steps per chunk: each event's terms (pixel index and float32 weights) are
  computed once, in blocks of events; then each (window, time bin) slab is filled from the terms of
  the events whose lower or upper temporal corner falls in it (a contiguous range: the events are
  sorted by time inside each window). Threads take whole blocks, then whole slabs, so no two threads
  write one voxel and each voxel still receives its additions in the same order: the result does not
  depend on the number of threads. When the times are not known to be sorted
  (``EVO_TOOLKIT_DISABLE_CHECKS``) they are checked first, and an unsorted stream takes one serial
  corner-major pass.
* **Normalisation** statistics follow :mod:`~evo_toolkit.representations._normstats` (float64, one
  fixed order: eight lanes per time bin, then the bins), taken slab by slab right after the slab is
  filled (it is still in cache); the torch path computes the same sums in the same order, so the
  normalised grid is bit for bit the torch path's where the un-normalised one is. The kernel path runs
  no multi-threaded torch op (those leave OpenMP threads spinning on the cores numba's threads need).
* **Histograms / time surfaces**: per-thread private counts (or latest timestamps) over contiguous
  event ranges, then a reduction. Counts are exact integers in float32 (below 2**24 events per
  pixel), latest timestamps are a max: both independent of the order. The time surface's decay
  is one more pass (:func:`time_decay`): the torch path's float32 steps, one output allocation
  instead of six intermediate maps (numba's ``exp`` is within 1-2 ulp of torch's).

* **Threads**: torch's intra-op count (:func:`num_threads`), through
  :func:`evo_toolkit.utils.numba_pool.parallel_region`: numba's OpenMP threading layer where it loads,
  one region at a time, and the serial kernels (same values) in a child forked after the pool started.

numba is imported lazily, on the first CPU call; the functions are compiled once per process (and
cached on disk, ``cache=True``, so later processes load them). Without numba, or with
``EVO_TOOLKIT_NUMBA=0``, the torch path is used.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np
import torch

from evo_toolkit.representations import _normstats
from evo_toolkit.utils.numba_pool import enabled, kernel_module, parallel_region, threads_for, torch_threads

__all__ = ["available", "num_threads"]

def available() -> bool:
    """True when the numba kernels can be used (numba importable and ``EVO_TOOLKIT_NUMBA`` not ``0``)."""
    return enabled() and _impl() is not None


def num_threads() -> int:
    """Threads the kernels use: torch's intra-op thread count (``torch.set_num_threads``)."""
    return torch_threads()


def _impl() -> ModuleType | None:
    """The numba kernels, built on first use (``None`` when numba is missing)."""
    return kernel_module("evo_toolkit.representations._numba_impl")


def _require() -> ModuleType:
    """The kernel module; callers check :func:`available` first, so a miss here is a bug."""
    impl = _impl()
    if impl is None:
        raise RuntimeError("the numba kernels are not available (numba missing or EVO_TOOLKIT_NUMBA=0)")
    return impl


def _threads(n_events: int, per_thread: int = 1 << 16) -> int:
    """Threads for ``n_events``: torch's count, at most one per ``per_thread`` events.

    Below ~64k events per thread a voxel grid's parallel region costs more than it saves; the
    histogram / time-surface scatter is so cheap (~1-2 ns per event) that its private buffers and
    reduction only pay from a few million events per thread.
    """
    return threads_for(n_events, per_thread)


def _np(x: torch.Tensor) -> np.ndarray:
    return x.detach().contiguous().numpy()


def _coords(c: torch.Tensor) -> np.ndarray:
    """Coordinates as float32 (rectified), int16 or int32 (integer pixels): one kernel signature each.

    int16 (the usual event dtype) and int32 are taken as they are, other integer dtypes become int32.
    A cast is numpy's (single-threaded): a multi-threaded torch op just before a numba parallel region
    leaves torch's OpenMP threads spinning on the cores numba's threads need.
    """
    a = _np(c)
    if c.is_floating_point():
        return a.astype(np.float32, copy=False)
    return a if a.dtype in (np.int16, np.int32) else a.astype(np.int32)


def first_invalid(
    x: torch.Tensor, y: torch.Tensor, t: torch.Tensor, offsets: torch.Tensor, height: int, width: int
) -> tuple[int, int, int]:
    """Index of the first event failing each check, -1 where none does: ``(x, y, t)``.

    ``x`` / ``y``: an integer coordinate outside the sensor (not checked for float coordinates); ``t``: a
    time below the previous event's inside one window. One pass (blocks of events per thread), no torch
    op (see the module notes on OpenMP threads).
    """
    impl = _require()
    rect = bool(x.is_floating_point())
    args = (_np(x), _np(y), _np(t), _np(offsets), int(height), int(width), not rect)  # native dtypes: exact
    with parallel_region(_threads(int(t.numel()))) as parallel:
        bx, by, bt = impl.first_invalid(*args, parallel)
    return int(bx), int(by), int(bt)


def voxel_grid(
    x: torch.Tensor,
    y: torch.Tensor,
    t: torch.Tensor,
    p: torch.Tensor,
    offsets: torch.Tensor,
    t_first: torch.Tensor,
    span: torch.Tensor,
    num_bins: int,
    height: int,
    width: int,
    mode: str,
    chunk: int,
    keys_sorted: bool,
    stats: bool = True,
) -> tuple[torch.Tensor, tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
    """Un-normalised voxel grids and their normalisation statistics when known.

    Bit for bit the torch path's, except rectified ``dsec`` grids (equal to float32 rounding, see the
    module notes).

    Sorted windows are done time bin by time bin (each bin of each window is one independent task:
    the events whose lower temporal corner falls in it are a contiguous range, and the bin's memory
    stays in cache while it is filled); an unsorted stream falls back to one serial corner-major pass.

    Args:
        x: ``(N,)`` integer or float32 column of each event.
        y: ``(N,)`` row, same dtype as ``x``.
        t: ``(N,)`` int64 µs.
        p: ``(N,)`` int8 polarity in {-1, +1}.
        offsets: ``(B + 1,)`` int64 CSR offsets.
        t_first: ``(B,)`` int64 first time of each window.
        span: ``(B,)`` float32 (``"dsec"``) or float64 (``"mvsec"``) time span, 1 where it is 0.
        num_bins: temporal bins ``C``.
        height: sensor rows ``H``.
        width: sensor columns ``W``.
        mode: ``"dsec"`` or ``"mvsec"``.
        chunk: events per chunk (the torch path's ``CHUNK_EVENTS``: its summation order).
        keys_sorted: the times are known to be sorted inside each window (checked upstream).
        stats: take the normalisation statistics of the sorted path's slabs while they are in cache.

    Returns:
        ``(B * C * H * W,)`` float32 grid and its per-slab statistics (``(B * C,)`` non-zero counts,
        float64 sums and sums of squares, see ``_normstats``), ``None`` when not computed.
    """
    impl = _require()
    n = int(t.numel())
    b = int(offsets.numel()) - 1
    size = b * num_bins * height * width
    rect = bool(x.is_floating_point())
    dsec = mode == "dsec"
    # one compiled signature per coordinate kind: int32 or float32 coordinates, float64 spans (a
    # float32 span is exact in float64 and is cast back to float32 inside the kernel)
    xs, ys = _coords(x), _coords(y)
    ts, ps, off, tf, sp = (_np(v) for v in (t, p, offsets, t_first, span.to(torch.float64)))
    c, h, w = int(num_bins), int(height), int(width)
    ev, win, geo = (xs, ys, ts, ps), (off, tf, sp), (c, h, w, dsec, rect)  # the kernels' packed arguments
    if n and not keys_sorted:
        keys_sorted = bool(impl.keys_sorted(ts, off, tf, sp, c, dsec, 0, n))
    if not keys_sorted:
        g = np.zeros(size, dtype=np.float32)
        for i0 in range(0, n, chunk):
            impl.splat_serial(ev, win, g, geo, i0, min(i0 + chunk, n))
        return torch.from_numpy(g), None
    g = np.empty(size, dtype=np.float32)  # every slab is zeroed by the first chunk's task
    out = None
    terms = impl.term_buffers(min(n, chunk), dsec and rect)  # reused by every chunk
    with parallel_region(_threads(n) if b * c > 1 else 1) as parallel:
        for i0 in range(0, max(n, 1), chunk):
            i1 = min(i0 + chunk, n)
            args = (ev, win, g, geo, i0, i1, i0 == 0, stats and i1 == n, terms)  # stats of the final grid
            out = (impl.slabs_parallel if parallel else impl.slabs_serial)(*args)
    return torch.from_numpy(g), (out if stats else None)


def normalize_(
    grids: torch.Tensor, stats: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
) -> torch.Tensor:
    """In-place non-zero normalisation of ``(B, C, H, W)`` float32 CPU grids, bit for bit the torch path's.

    Args:
        grids: contiguous float32 CPU grids (modified).
        stats: the per-slab statistics when already known (from :func:`voxel_grid`).
    """
    impl = _require()
    b, c = grids.shape[0], grids.shape[1]
    a = grids.view(-1).numpy()
    with parallel_region(_threads(a.size, per_thread=1 << 18)) as parallel:
        if stats is None:
            stats = impl.slab_stats(a, a.size // max(b * c, 1), parallel)
        counts, sums, squares = (torch.from_numpy(v) for v in stats)
        mean, std = _normstats.finish(counts, sums, squares, b, torch.float32)  # B * C elements: one thread
        impl.standardize(a.reshape(b, -1), mean.numpy().reshape(-1), std.numpy().reshape(-1), parallel)
    return grids


def pixel_scatter(
    x: torch.Tensor,
    y: torch.Tensor,
    t: torch.Tensor,
    p: torch.Tensor,
    offsets: torch.Tensor,
    height: int,
    width: int,
    latest: bool,
) -> torch.Tensor:
    """Per-(window, polarity, pixel) event counts (float32) or latest times (int64, ``INT64_MIN`` unseen).

    Float coordinates are truncated toward zero and events outside the sensor are dropped; channel 0
    holds the positive events, channel 1 the negative ones.

    Returns:
        ``(B * 2 * H * W,)`` float32 counts or int64 µs.
    """
    impl = _require()
    n = int(t.numel())
    nt = _threads(n, per_thread=1 << 22)
    xs, ys, ts, ps, off = _coords(x), _coords(y), _np(t), _np(p), _np(offsets)
    h, w = int(height), int(width)
    size = (off.shape[0] - 1) * 2 * h * w

    def empty(m: int) -> np.ndarray:  # counts start at 0, latest times at INT64_MIN (no event)
        return np.full(m, np.iinfo(np.int64).min, dtype=np.int64) if latest else np.zeros(m, np.float32)

    out = empty(size)
    with parallel_region(nt) as parallel:
        if parallel:
            layout = impl.private_layout(off, n, nt, 2 * h * w)
            impl.pixels_parallel(xs, ys, ts, ps, off, h, w, latest, layout, empty(int(layout[3][-1])), out)
        else:
            impl.pixels_serial(xs, ys, ts, ps, off, h, w, latest, out)
    return torch.from_numpy(out)


def time_decay(latest: torch.Tensor, t_ref: torch.Tensor, tau_us: float, per_window: int) -> torch.Tensor:
    """``exp(-(t_ref - latest) / tau_us)`` per entry of :func:`pixel_scatter`'s latest times, 0 where unseen.

    Args:
        latest: ``(B * per_window,)`` int64 µs, ``INT64_MIN`` for no event.
        t_ref: ``(B,)`` int64 µs, each window's reference time.
        tau_us: decay constant (> 0).
        per_window: entries per window (``2 * H * W``).

    Returns:
        ``(B * per_window,)`` float32: the time surface of the torch path (the age in float32 divided by
        ``-tau_us`` in float32), in one pass and one allocation instead of six; ``exp`` is numba's
        (within 1-2 ulp of torch's).
    """
    impl = _require()
    lat, ref = _np(latest), _np(t_ref.to(torch.int64))
    out = np.empty(lat.shape[0], dtype=np.float32)
    nt = _threads(lat.shape[0], per_thread=1 << 18)
    with parallel_region(nt) as parallel:
        decay = impl.decay_parallel if parallel else impl.decay_serial
        decay(lat, ref, np.float32(-tau_us), per_window, out)
    return torch.from_numpy(out)
