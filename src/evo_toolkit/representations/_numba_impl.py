"""numba kernels behind :mod:`evo_toolkit.representations._kernels` (imported lazily; needs numba).

Every kernel has a serial driver (used with one thread: no thread pool is started, which keeps
forked data-loader workers safe) and a parallel driver over independent event ranges or output
blocks; both call the same per-range function, so they compute the same values.
"""

from __future__ import annotations

import os
import types

import numba
import numpy as np
from numba import njit, prange

if "NUMBA_THREADING_LAYER" not in os.environ:
    # workqueue: no second OpenMP runtime beside torch's, fork-safe (calls are serialised by a lock)
    numba.config.THREADING_LAYER = "workqueue"

_F1 = np.float32(1.0)
_I64_MIN = np.iinfo(np.int64).min


def max_threads() -> int:
    """Largest thread count numba's pool offers."""
    return int(numba.config.NUMBA_NUM_THREADS)


def set_threads(n: int) -> None:
    """Threads of the next parallel region (numba's setting is per calling thread)."""
    numba.set_num_threads(max(1, min(int(n), max_threads())))


def _serial_and_parallel(fn, name: str):  # noqa: ANN001, ANN202
    """Compile ``fn`` twice: ``<name>_serial`` (its ``prange`` runs as ``range``) and ``<name>_parallel``.

    Each compiles its own copy of the Python function under its own name, so each keeps its own
    on-disk cache.
    """
    out = []
    for parallel in (False, True):
        label = f"{name}_{'parallel' if parallel else 'serial'}"
        copy = types.FunctionType(fn.__code__, fn.__globals__, label, fn.__defaults__, fn.__closure__)
        copy.__qualname__, copy.__doc__, copy.__module__ = label, fn.__doc__, fn.__module__
        out.append(njit(cache=True, nogil=True, error_model="numpy", parallel=parallel)(copy))
    return tuple(out)


@njit(cache=True, nogil=True, error_model="numpy")
def _count_block(a):  # noqa: ANN001, ANN202
    # whole views and range(len): non-negative indices, so LLVM vectorises (no branch per element)
    c = 0
    for k in range(a.shape[0]):
        c += a[k] != 0
    return c


# ----------------------------------------------------------------------------------------- voxel grids
@njit(cache=True, nogil=True, error_model="numpy")
def _window_of(off, e):  # noqa: ANN001, ANN202
    return np.searchsorted(off, e, side="right") - 1


@njit(cache=True, nogil=True, error_model="numpy")
def _key(t, off, t_first, span, num_bins, dsec, e, wi):  # noqa: ANN001, ANN202
    """(window, time bin of the lower temporal corner) of event ``e`` as one integer."""
    if dsec:
        tn = np.float32(np.float32(t[e] - t_first[wi]) / np.float32(span[wi])) * np.float32(num_bins - 1)
        k = np.int64(np.trunc(tn))
    else:
        ts = np.float64((t[e] - t_first[wi]) * (num_bins - 1)) / span[wi]
        k = np.int64(np.floor(ts))
    return wi * (num_bins + 2) + k


@njit(cache=True, nogil=True, error_model="numpy")
def _splat_range(ev, win, grid, geo, a, b, corner):  # noqa: ANN001, ANN202
    """Add corner ``corner`` of events ``a:b`` to ``grid`` (E-RAFT's float32 weights, in event order).

    ``ev = (x, y, t, p)``, ``win = (offsets, t_first, span)``, ``geo = (C, H, W, dsec, rect)``.
    """
    if a >= b:
        return
    x, y, t, p = ev
    off, t_first, span = win
    num_bins, height, width, dsec, rect = geo
    hw = height * width
    chw = num_bins * hw
    cm1 = np.float32(num_bins - 1)
    wi = _window_of(off, a)
    nxt = off[wi + 1]
    ti = corner & 1
    xi = corner >> 2
    yi = (corner >> 1) & 1
    for e in range(a, b):
        while e >= nxt:
            wi += 1
            nxt = off[wi + 1]
        base = wi * chw
        val = np.float32(p[e])
        if dsec:
            tn = np.float32(np.float32(t[e] - t_first[wi]) / np.float32(span[wi])) * cm1
            tc = np.trunc(tn) + np.float32(ti)
            if not (tc >= 0 and tc < num_bins):
                continue
            wt = _F1 - abs(tc - tn)
            if not rect:
                grid[base + np.int64(tc) * hw + np.int64(y[e]) * width + np.int64(x[e])] += val * wt
            else:
                xf = np.float32(x[e])
                xc = np.trunc(xf) + np.float32(xi)
                if not (xc >= 0 and xc < width):
                    continue
                yf = np.float32(y[e])
                yc = np.trunc(yf) + np.float32(yi)
                if not (yc >= 0 and yc < height):
                    continue
                wx = _F1 - abs(xc - xf)
                wy = _F1 - abs(yc - yf)
                idx = base + np.int64(tc) * hw + np.int64(yc) * width + np.int64(xc)
                grid[idx] += ((val * wx) * wy) * wt
        else:
            ts = np.float64((t[e] - t_first[wi]) * (num_bins - 1)) / span[wi]
            tis = np.floor(ts)
            frac = np.float32(ts - tis)
            tb = tis + ti
            if not (tb >= 0 and tb < num_bins):
                continue
            if rect:
                xs = np.trunc(np.float32(x[e]))
                ys = np.trunc(np.float32(y[e]))
                if not (xs >= 0 and xs < width and ys >= 0 and ys < height):
                    continue
                pix = np.int64(ys) * width + np.int64(xs)
            else:
                pix = np.int64(y[e]) * width + np.int64(x[e])
            src = val * (_F1 - frac) if ti == 0 else val * frac
            grid[base + np.int64(tb) * hw + pix] += src


@njit(cache=True, nogil=True, error_model="numpy")
def splat_serial(ev, win, grid, geo, i0, i1):  # noqa: ANN001, ANN201
    """All corners of events ``i0:i1``, corner-major (the torch path's ``index_add_`` order)."""
    for corner in range(8 if (geo[3] and geo[4]) else 2):
        _splat_range(ev, win, grid, geo, i0, i1, corner)


@njit(cache=True, nogil=True, error_model="numpy")
def keys_sorted(t, off, t_first, span, num_bins, dsec, a, b):  # noqa: ANN001, ANN201
    """True when the (window, lower time bin) keys of events ``a:b`` never decrease."""
    if a >= b:
        return True
    wi = _window_of(off, a)
    nxt = off[wi + 1]
    prev = np.int64(-(2**62))
    for e in range(a, b):
        while e >= nxt:
            wi += 1
            nxt = off[wi + 1]
        k = _key(t, off, t_first, span, num_bins, dsec, e, wi)
        if k < prev:
            return False
        prev = k
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def _bin_of(t, t0, sp, num_bins, dsec, e):  # noqa: ANN001, ANN202
    if dsec:
        tn = np.float32(np.float32(t[e] - t0) / np.float32(sp)) * np.float32(num_bins - 1)
        return np.int64(np.trunc(tn))
    ts = np.float64((t[e] - t0) * (num_bins - 1)) / sp
    return np.int64(np.floor(ts))


@njit(cache=True, nogil=True, error_model="numpy")
def _bin_bounds(t, t0, sp, num_bins, dsec, a, b, out):  # noqa: ANN001, ANN202
    """``out[k]`` = first event of ``a:b`` whose lower time bin is >= ``k`` (bins non-decreasing)."""
    for k in range(num_bins + 1):
        lo, hi = a, b
        while lo < hi:
            mid = (lo + hi) // 2
            if _bin_of(t, t0, sp, num_bins, dsec, mid) >= k:
                hi = mid
            else:
                lo = mid + 1
        out[k] = lo


@njit(cache=True, nogil=True, error_model="numpy")
def _trilinear_events(x, y, t, p, t0, sp, grid, num_bins, height, width, base, kf, a, b):  # noqa: ANN001, ANN202
    """Add events ``a:b`` to the time bin at ``grid[base:]``, whose index is ``kf``, with trilinear weights.

    Each term is E-RAFT's float32 ``((p * wx) * wy) * wt`` with ``wt = 1 - |kf - t_norm|``, as in the
    torch path; the events come one after the other (their four pixel corners together), so a voxel's
    terms are summed in event order, not corner by corner.
    """
    cm1 = np.float32(num_bins - 1)
    for e in range(a, b):
        xf = np.float32(x[e])
        yf = np.float32(y[e])
        if not (xf > -2.0 and xf < width + 1.0 and yf > -2.0 and yf < height + 1.0):
            continue  # also drops NaN before the integer casts
        tn = np.float32(np.float32(t[e] - t0) / np.float32(sp)) * cm1
        wt = _F1 - abs(kf - tn)
        val = np.float32(p[e])
        x0 = np.int64(xf)  # trunc toward zero, as Tensor.int()
        y0 = np.int64(yf)
        for yi in range(2):
            yc = y0 + yi
            if yc < 0 or yc >= height:
                continue
            wy = _F1 - abs(np.float32(yc) - yf)
            row = base + yc * width
            for xi in range(2):
                xc = x0 + xi
                if xc < 0 or xc >= width:
                    continue
                wx = _F1 - abs(np.float32(xc) - xf)
                grid[row + xc] += ((val * wx) * wy) * wt


@njit(cache=True, nogil=True, error_model="numpy")
def _slab(ev, t0, sp, grid, geo, wi, k, lo0, hi0, lo1, count):  # noqa: ANN001, ANN202
    """Fill time bin ``k`` of window ``wi``; returns its non-zero count when ``count``.

    ``ev = (x, y, t, p)`` are the event columns and ``geo = (num_bins, height, width, dsec, rect)``.
    Corners with t-offset 0 of events ``lo0:hi0`` (lower bin ``k``) and t-offset 1 of events
    ``lo1:lo0`` (lower bin ``k - 1``). Integer pixels and the ``mvsec`` mode go corner by corner in
    the torch path's order, so every voxel gets its additions in the same order (bit for bit the torch
    path). Rectified ``dsec`` (trilinear) goes event by event: each event's four pixel corners at once
    (:func:`_trilinear_events`), the same float32 terms summed in event order.
    """
    x, y, t, p = ev
    num_bins, height, width, dsec, rect = geo
    hw = height * width
    base = (wi * num_bins + k) * hw
    cm1 = np.float32(num_bins - 1)
    kf = np.float32(k)
    if dsec and rect:
        _trilinear_events(x, y, t, p, t0, sp, grid, num_bins, height, width, base, kf, lo1, hi0)
        return _count_block(grid[base : base + hw]) if count else 0
    for ti in range(2):
        a = lo0 if ti == 0 else lo1
        b = hi0 if ti == 0 else lo0
        for e in range(a, b):
            val = np.float32(p[e])
            if dsec:
                tn = np.float32(np.float32(t[e] - t0) / np.float32(sp)) * cm1
                grid[base + np.int64(y[e]) * width + np.int64(x[e])] += val * (_F1 - abs(kf - tn))
            else:
                ts = np.float64((t[e] - t0) * (num_bins - 1)) / sp
                frac = np.float32(ts - np.floor(ts))
                if rect:
                    xf = np.float32(x[e])
                    yf = np.float32(y[e])
                    if not (xf > -1.0 and xf < width and yf > -1.0 and yf < height):
                        continue
                    pix = np.int64(yf) * width + np.int64(xf)
                else:
                    pix = np.int64(y[e]) * width + np.int64(x[e])
                grid[base + pix] += val * (_F1 - frac) if ti == 0 else val * frac
    return _count_block(grid[base : base + hw]) if count else 0


@njit(cache=True, nogil=True, error_model="numpy")
def _slab_task(ev, win, grid, geo, bounds, q, zero, count):  # noqa: ANN001, ANN202
    """Slab ``q`` = (window ``q // C``, time bin ``q % C``): zeroed first if ``zero``, then filled."""
    off, t_first, span = win
    num_bins, height, width = geo[0], geo[1], geo[2]
    wi = q // num_bins
    k = q % num_bins
    if zero:
        hw = height * width
        grid[q * hw : (q + 1) * hw] = np.float32(0.0)
    bb = bounds[wi]
    lo0, hi0 = bb[k], bb[k + 1]
    lo1 = bb[k - 1] if k > 0 else lo0
    return _slab(ev, t_first[wi], span[wi], grid, geo, wi, k, lo0, hi0, lo1, count)


@njit(cache=True, nogil=True, error_model="numpy")
def _all_bounds(t, off, t_first, span, num_bins, dsec, i0, i1):  # noqa: ANN001, ANN202
    nwin = off.shape[0] - 1
    bounds = np.empty((nwin, num_bins + 1), dtype=np.int64)
    for wi in range(nwin):
        a = min(max(off[wi], i0), i1)
        b = max(min(off[wi + 1], i1), a)
        _bin_bounds(t, t_first[wi], span[wi], num_bins, dsec, a, b, bounds[wi])
    return bounds


def _slabs(ev, win, grid, geo, i0, i1, zero, count):  # noqa: ANN001, ANN202
    """Events ``i0:i1`` (keys sorted) bin by bin; the ``(B * C,)`` non-zero counts if ``count``.

    ``ev = (x, y, t, p)``, ``win = (offsets, t_first, span)``, ``geo = (C, H, W, dsec, rect)``;
    ``zero`` clears each slab before it is filled (a single chunk into ``np.empty``). In parallel, the
    (window, bin) slabs go to the threads: they share no voxel.
    """
    off, t_first, span = win
    num_bins, dsec = geo[0], geo[3]
    bounds = _all_bounds(ev[2], off, t_first, span, num_bins, dsec, i0, i1)
    counts = np.zeros((off.shape[0] - 1) * num_bins, dtype=np.int64)
    for q in prange(counts.shape[0]):
        counts[q] = _slab_task(ev, win, grid, geo, bounds, q, zero, count)
    return counts


slabs_serial, slabs_parallel = _serial_and_parallel(_slabs, "slabs")


# ------------------------------------------------------------------------------------- normalisation
_BLOCK = 1 << 16


@njit(cache=True, nogil=True, error_model="numpy")
def _sqdev_block(a, mu, out):  # noqa: ANN001, ANN202
    z = np.float32(0.0)
    for k in range(a.shape[0]):
        v = a[k]
        d = v - mu
        out[k] = d * d if v != 0 else z


@njit(cache=True, nogil=True, error_model="numpy")
def _std_block(a, mu, sd):  # noqa: ANN001, ANN202
    z = np.float32(0.0)
    for k in range(a.shape[0]):
        v = a[k]
        a[k] = (v - mu) / sd if v != 0 else z


@njit(cache=True, nogil=True, error_model="numpy")
def _rowwise(op, a, m, mean, std, out, q, nb):  # noqa: ANN001, ANN202
    """Block ``q`` of the ``(B, M)`` grid ``a`` (flat), ``nb`` blocks per row: op 0 count, 1 sq, 2 std."""
    r, s = q // nb, q % nb
    lo, hi = r * m + s * _BLOCK, r * m + min(m, (s + 1) * _BLOCK)
    if op == 0:
        return _count_block(a[lo:hi])
    if op == 1:
        _sqdev_block(a[lo:hi], mean[r], out[lo:hi])
    else:
        _std_block(a[lo:hi], mean[r], std[r])
    return 0


def _rows_body(op, a, b, mean, std, out):  # noqa: ANN001, ANN202
    m = a.shape[0] // b
    nb = (m + _BLOCK - 1) // _BLOCK
    part = np.zeros(b * nb, dtype=np.int64)
    for q in prange(b * nb):
        part[q] = _rowwise(op, a, m, mean, std, out, q, nb)
    return part.reshape(b, nb).sum(axis=1)


_rows_serial, _rows_parallel = _serial_and_parallel(_rows_body, "_rows")


def _rows(op, a, mean, std, out, parallel):  # noqa: ANN001, ANN202
    b = a.shape[0]
    flat = a.reshape(-1)
    return (_rows_parallel if parallel else _rows_serial)(op, flat, b, mean, std, out.reshape(-1))


def count_nonzero(a, parallel):  # noqa: ANN001, ANN201
    """``(B,)`` int64 non-zero count of each row of the float32 ``(B, M)`` array ``a``."""
    z = np.zeros(a.shape[0], dtype=np.float32)
    return _rows(0, a, z, z, a, parallel)


def squared_deviation(a, mean, out, parallel):  # noqa: ANN001, ANN201
    """``out = (a - mean)**2`` where ``a != 0``, else 0 (float32, row ``r`` uses ``mean[r]``)."""
    _rows(1, a, mean, mean, out, parallel)


def standardize(a, mean, std, parallel):  # noqa: ANN001, ANN201
    """In place: ``a = (a - mean) / std`` where ``a != 0``, 0 elsewhere (float32, per row)."""
    _rows(2, a, mean, std, a, parallel)


# ------------------------------------------------------------------------- histograms / time surfaces
@njit(cache=True, nogil=True, error_model="numpy")
def _pixel(x, y, height, width, e):  # noqa: ANN001, ANN202
    """Flat pixel index of event ``e`` (coordinates truncated toward zero), -1 outside the sensor."""
    xs = np.trunc(np.float64(x[e]))
    ys = np.trunc(np.float64(y[e]))
    if not (xs >= 0 and xs < width and ys >= 0 and ys < height):
        return np.int64(-1)
    return np.int64(ys) * width + np.int64(xs)


@njit(cache=True, nogil=True, error_model="numpy")
def _pixel_range(x, y, t, p, off, height, width, a, b, w0, out, latest):  # noqa: ANN001, ANN202
    """Events ``a:b`` per (window - ``w0``, polarity, pixel) into ``out``.

    Adds 1 (float32 counts), or keeps the latest time when ``latest`` (int64).
    """
    if a >= b:
        return
    hw = height * width
    wi = _window_of(off, a)
    nxt = off[wi + 1]
    for e in range(a, b):
        while e >= nxt:
            wi += 1
            nxt = off[wi + 1]
        pix = _pixel(x, y, height, width, e)
        if pix < 0:
            continue
        idx = (wi - w0) * 2 * hw + (hw if p[e] < 0 else 0) + pix
        if not latest:
            out[idx] += 1
        elif t[e] > out[idx]:
            out[idx] = t[e]


@njit(cache=True, nogil=True, error_model="numpy")
def pixels_serial(x, y, t, p, off, height, width, latest, out):  # noqa: ANN001, ANN201
    """Fill ``out`` (``(B * 2 * H * W,)``: float32 zeros for counts, int64 ``INT64_MIN`` for latest times)."""
    _pixel_range(x, y, t, p, off, height, width, 0, x.shape[0], 0, out, latest)


@njit(cache=True, nogil=True, error_model="numpy")
def private_layout(off, n, nt, hw2):  # noqa: ANN001, ANN201
    """Event ranges of ``nt`` threads, the windows each touches and its private buffer's place."""
    bounds = np.empty(nt + 1, dtype=np.int64)
    for j in range(nt + 1):
        bounds[j] = n * j // nt
    wa = np.zeros(nt, dtype=np.int64)
    wb = np.full(nt, -1, dtype=np.int64)
    start = np.zeros(nt + 1, dtype=np.int64)
    for j in range(nt):
        if bounds[j] < bounds[j + 1]:
            wa[j] = _window_of(off, bounds[j])
            wb[j] = _window_of(off, bounds[j + 1] - 1)
        start[j + 1] = start[j] + (wb[j] - wa[j] + 1) * hw2
    return bounds, wa, wb, start


_RBLOCK = 1 << 15


@njit(cache=True, nogil=True, error_model="numpy", parallel=True)
def pixels_parallel(x, y, t, p, off, height, width, latest, layout, buf, out):  # noqa: ANN001, ANN201
    """As :func:`pixels_serial` with the threads of ``layout`` (:func:`private_layout`).

    Each thread fills its part of the private buffers ``buf`` (initialised like ``out``); then a sum or a
    max into ``out`` (exact either way).
    """
    bounds, wa, wb, start = layout
    nt = wa.shape[0]
    hw2 = 2 * height * width
    nwin = off.shape[0] - 1
    for j in prange(nt):
        part = buf[start[j] : start[j + 1]]
        _pixel_range(x, y, t, p, off, height, width, bounds[j], bounds[j + 1], wa[j], part, latest)
    nblk = (hw2 + _RBLOCK - 1) // _RBLOCK
    for q in prange(nwin * nblk):
        r, s = q // nblk, q % nblk
        lo, hi = s * _RBLOCK, min(hw2, (s + 1) * _RBLOCK)
        for j in range(nt):
            if wa[j] <= r <= wb[j]:
                src = start[j] + (r - wa[j]) * hw2
                for k in range(lo, hi):
                    v = buf[src + k]
                    if not latest:
                        out[r * hw2 + k] += v
                    elif v > out[r * hw2 + k]:
                        out[r * hw2 + k] = v
