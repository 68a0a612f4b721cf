"""numba kernels behind :mod:`evo_toolkit.representations._kernels` (imported lazily; needs numba).

Every kernel has a serial driver (used with one thread: no thread pool is started, which keeps
forked data-loader workers safe) and a parallel driver over independent event ranges or output
blocks; both call the same per-range function, so they compute the same values.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from evo_toolkit.representations._numba_lanes import lanes8
from evo_toolkit.utils.numba_pool import prefer_openmp, serial_and_parallel

prefer_openmp()  # before numba's pool starts (see evo_toolkit.utils.numba_pool)

_F1 = np.float32(1.0)
_I64_MIN = np.iinfo(np.int64).min


# ------------------------------------------------------------------------------------------- checks
@njit(cache=True, nogil=True, error_model="numpy")
def _first_outside(v, size):  # noqa: ANN001, ANN202
    """First index with ``v`` outside ``[0, size)``, -1 if none (min/max first: a vectorised pass)."""
    if v.shape[0] == 0:
        return -1
    lo = v[0]
    hi = v[0]
    for i in range(v.shape[0]):
        lo = min(lo, v[i])
        hi = max(hi, v[i])
    if lo >= 0 and hi < size:
        return -1
    for i in range(v.shape[0]):
        if v[i] < 0 or v[i] >= size:
            return i
    return -1


@njit(cache=True, nogil=True, error_model="numpy")
def _is_window_start(off, i):  # noqa: ANN001, ANN202
    k = np.searchsorted(off, i, side="left")
    return k < off.shape[0] and off[k] == i


@njit(cache=True, nogil=True, error_model="numpy")
def _first_drop(t, off, a, b):  # noqa: ANN001, ANN202
    """First ``i`` in ``a:b`` (``a >= 1``) with ``t[i] < t[i - 1]`` that does not start a window, else -1."""
    drops = 0
    before, after = t[a - 1 : b - 1], t[a:b]  # views indexed from 0: no wrap-around code, so
    for i in range(after.shape[0]):  # this count (a loop without exits) is vectorised
        drops += after[i] < before[i]
    if drops:
        for i in range(a, b):
            if t[i] < t[i - 1] and not _is_window_start(off, i):
                return i
    return -1


_CHECK_BLOCK = 1 << 16


def _first_invalid_body(x, y, t, off, height, width, check_pixels):  # noqa: ANN001, ANN202
    n = t.shape[0]
    nblk = (n + _CHECK_BLOCK - 1) // _CHECK_BLOCK
    found = np.full((nblk, 3), -1, dtype=np.int64)
    for q in prange(nblk):
        a = q * _CHECK_BLOCK
        b = min(n, a + _CHECK_BLOCK)
        if check_pixels:
            bx = _first_outside(x[a:b], width)
            by = _first_outside(y[a:b], height)
            found[q, 0] = a + bx if bx >= 0 else -1
            found[q, 1] = a + by if by >= 0 else -1
        found[q, 2] = _first_drop(t, off, max(a, 1), b)
    out = np.full(3, -1, dtype=np.int64)
    for c in range(3):
        for q in range(nblk):
            if found[q, c] >= 0:
                out[c] = found[q, c]
                break
    return out


_invalid_serial, _invalid_parallel = serial_and_parallel(_first_invalid_body, "_invalid")


def first_invalid(x, y, t, off, height, width, check_pixels, parallel):  # noqa: ANN001, ANN201
    """First offending event of each check, -1 where there is none: ``(x, y, t)``.

    ``x`` / ``y``: first integer coordinate outside ``[0, W)`` / ``[0, H)`` (when ``check_pixels``);
    ``t``: first event whose time is below the previous event's in the same window. Blocks of events
    go to the threads; the first offender of the first block that has one is reported.
    """
    fn = _invalid_parallel if parallel else _invalid_serial
    bx, by, bt = fn(x, y, t, off, height, width, check_pixels)
    return bx, by, bt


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
def _terms_dsec(t, p, x, y, t0, sp, cm1, width, pix, w0, w1):  # noqa: ANN001, ANN202
    """Integer-pixel ``dsec`` terms of one window's events (contiguous views, one loop LLVM vectorises).

    ``w0`` / ``w1`` = ``p * (1 - |tc - t_norm|)`` for the lower / upper time corner ``tc``, in float32 as
    the torch path computes them; ``pix = y * W + x``.
    """
    for k in range(t.shape[0]):
        val = np.float32(p[k])
        tn = np.float32(np.float32(t[k] - t0) / sp) * cm1
        tc = np.trunc(tn)
        w0[k] = val * (_F1 - abs(tc - tn))
        w1[k] = val * (_F1 - abs((tc + _F1) - tn))
        pix[k] = y[k] * width + x[k]


@njit(cache=True, nogil=True, error_model="numpy")
def _terms_mvsec(t, p, x, y, t0, sp, num_bins, height, width, rect, pix, w0, w1):  # noqa: ANN001, ANN202
    """``mvsec`` terms of one window's events: ``p * (1 - frac)`` / ``p * frac`` (float64 time).

    ``pix``: the pixel ``(trunc(y), trunc(x))``, -1 for a rectified one outside the sensor.
    """
    for k in range(t.shape[0]):
        val = np.float32(p[k])
        ts = np.float64((t[k] - t0) * (num_bins - 1)) / sp
        frac = np.float32(ts - np.floor(ts))
        w0[k] = val * (_F1 - frac)
        w1[k] = val * frac
        if rect:
            xf = np.float32(x[k])
            yf = np.float32(y[k])
            inside = xf > -1.0 and xf < width and yf > -1.0 and yf < height
            pix[k] = np.int32(yf) * width + np.int32(xf) if inside else -1
        else:
            pix[k] = y[k] * width + x[k]


@njit(cache=True, nogil=True, error_model="numpy")
def _terms_trilinear(t, p, x, y, t0, sp, cm1, height, width, pix, tnorm, s0, s1, s2, s3):  # noqa: ANN001, ANN202
    """Rectified ``dsec`` terms of one window's events (one branch-free loop: LLVM vectorises it).

    ``tnorm``: float32 ``t_norm``. ``pix``: the flat index of the corner ``(trunc(y), trunc(x))``
    when all four pixel corners are on the sensor (then ``s0 .. s3`` hold the float32 ``(p * wx) * wy``
    of the corners ``(y0, x0), (y0, x0 + 1), (y0 + 1, x0), (y0 + 1, x0 + 1)``), -2 for an event with
    corners off the sensor (the slab pass weighs those one by one), -1 for one without a corner on it
    (also NaN coordinates).
    """
    lo = np.float32(-1.5)
    for k in range(t.shape[0]):
        tnorm[k] = np.float32(np.float32(t[k] - t0) / sp) * cm1
        xf = np.float32(x[k])
        yf = np.float32(y[k])
        near = xf > -2.0 and xf < width + 1.0 and yf > -2.0 and yf < height + 1.0
        # clamped into a range whose truncation equals that of every ``near`` value, so the casts
        # are defined for all inputs (the others are discarded by ``pix = -1``)
        x0 = np.int32(min(max(xf, lo), np.float32(width)))  # trunc toward zero, as Tensor.int()
        y0 = np.int32(min(max(yf, lo), np.float32(height)))
        val = np.float32(p[k])
        fx0 = np.float32(x0)
        fy0 = np.float32(y0)
        wx0 = _F1 - abs(fx0 - xf)
        wx1 = _F1 - abs((fx0 + _F1) - xf)
        wy0 = _F1 - abs(fy0 - yf)
        wy1 = _F1 - abs((fy0 + _F1) - yf)
        a = val * wx0
        b = val * wx1
        s0[k] = a * wy0
        s1[k] = b * wy0
        s2[k] = a * wy1
        s3[k] = b * wy1
        interior = x0 >= 0 and x0 + 1 < width and y0 >= 0 and y0 + 1 < height
        pix[k] = (y0 * width + x0) if (near and interior) else (-2 if near else -1)


@njit(cache=True, nogil=True, error_model="numpy")
def _prep(ev, win, geo, a, b, i0, pix, wa, wb):  # noqa: ANN001, ANN202
    """Terms of events ``a:b`` at ``e - i0``, window by window (see ``_terms_*``).

    Two-corner modes (integer-pixel ``dsec``, ``mvsec``): ``wa`` / ``wb[0]`` are the lower / upper
    time corner's terms. Rectified ``dsec``: ``wa`` is ``t_norm``, ``wb[0 .. 3]`` the four spatial terms.
    """
    if a >= b:
        return
    x, y, t, p = ev
    off, t_first, span = win
    num_bins, height, width, dsec, rect = geo
    cm1 = np.float32(num_bins - 1)
    wi = _window_of(off, a)
    while a < b:
        hi = min(b, off[wi + 1])
        if hi > a:
            t0 = t_first[wi]
            j0, j1 = a - i0, hi - i0
            tv, pv, xv, yv = t[a:hi], p[a:hi], x[a:hi], y[a:hi]
            if dsec and rect:
                _terms_trilinear(tv, pv, xv, yv, t0, np.float32(span[wi]), cm1, height, width, pix[j0:j1],
                                 wa[j0:j1], wb[0, j0:j1], wb[1, j0:j1], wb[2, j0:j1], wb[3, j0:j1])
            elif dsec:
                _terms_dsec(tv, pv, xv, yv, t0, np.float32(span[wi]), cm1, width,
                            pix[j0:j1], wa[j0:j1], wb[0, j0:j1])
            else:
                _terms_mvsec(tv, pv, xv, yv, t0, span[wi], num_bins, height, width, rect,
                             pix[j0:j1], wa[j0:j1], wb[0, j0:j1])
        a = hi
        wi += 1


@njit(cache=True, nogil=True, error_model="numpy")
def _trilinear_edge(x, y, p, e, grid, base, height, width, wt):  # noqa: ANN001, ANN202
    """Add event ``e``'s on-sensor pixel corners (some are off it) with time weight ``wt``."""
    xf = np.float32(x[e])
    yf = np.float32(y[e])
    val = np.float32(p[e])
    x0 = np.int64(xf)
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
def _slab_stats(a, lo, hi):  # noqa: ANN001, ANN202
    """(non-zero count, float64 sum, float64 sum of squares) of ``a[lo:hi]`` in ``_normstats``' order.

    Eight interleaved lanes (voxel ``i`` to lane ``(i - lo) % 8``), each summed in index order (one
    8-wide vector, :func:`~evo_toolkit.representations._numba_lanes.lanes8`), then the lanes in lane
    order. The squares of float32 values are exact in float64.
    """
    rows = (hi - lo) // 8
    c, s8, q8 = lanes8(a, lo, rows)
    s = np.array(s8)
    q = np.array(q8)
    m = lo + rows * 8
    for i in range(m, hi):  # the tail: lanes 0, 1, ... in order
        v = np.float64(a[i])
        s[i - m] += v
        q[i - m] += v * v
        c += v != 0
    ts = 0.0
    tq = 0.0
    for j in range(8):
        ts += s[j]
        tq += q[j]
    return c, ts, tq


@njit(cache=True, nogil=True, error_model="numpy")
def _stats_arrays(nslab):  # noqa: ANN001, ANN202
    """Zeroed per-slab statistics: ``(counts int64, sums float64, sums of squares float64)``."""
    return np.zeros(nslab, np.int64), np.zeros(nslab, np.float64), np.zeros(nslab, np.float64)


@njit(cache=True, nogil=True, error_model="numpy")
def _put_slab_stats(out, q, a, lo, hi):  # noqa: ANN001, ANN202
    """Store :func:`_slab_stats` of ``a[lo:hi]`` as slab ``q`` of ``out`` (from :func:`_stats_arrays`)."""
    counts, sums, squares = out
    counts[q], sums[q], squares[q] = _slab_stats(a, lo, hi)


@njit(cache=True, nogil=True, error_model="numpy")
def _slab(ev, i0, t0, sp, grid, geo, wi, k, lo0, hi0, lo1, terms):  # noqa: ANN001, ANN202
    """Fill time bin ``k`` of window ``wi`` from the precomputed ``terms`` (:func:`_prep`).

    ``ev = (x, y, t, p)``, ``geo = (num_bins, height, width, dsec, rect)``; ``terms[.][e - i0]`` belong to
    event ``e``. The lower-corner terms of events ``lo0:hi0`` (lower bin ``k``) and the upper-corner
    terms of events ``lo1:lo0`` (lower bin ``k - 1``). The two-corner modes go corner by corner in the
    torch path's order (bit for bit the torch path). Rectified ``dsec`` (trilinear) goes event by
    event: each event's four pixel corners at once, the same float32 terms summed in event order.
    """
    x, y, t, p = ev
    num_bins, height, width, dsec, rect = geo
    hw = height * width
    base = (wi * num_bins + k) * hw
    pix, wa, wb = terms
    # the term arrays are read through views indexed from 0: numba then emits no wrap-around code for
    # them (its index may be negative otherwise), which made these loops ~1.5x slower
    if dsec and rect:
        kf = np.float32(k)
        a, b = lo1 - i0, hi0 - i0
        pv, tv, s0, s1, s2, s3 = pix[a:b], wa[a:b], wb[0, a:b], wb[1, a:b], wb[2, a:b], wb[3, a:b]
        for j in range(pv.shape[0]):
            q = pv[j]
            if q == -1:
                continue
            wt = _F1 - abs(kf - tv[j])
            if q >= 0:
                g = base + q
                grid[g] += s0[j] * wt
                grid[g + 1] += s1[j] * wt
                grid[g + width] += s2[j] * wt
                grid[g + width + 1] += s3[j] * wt
            else:
                _trilinear_edge(x, y, p, lo1 + j, grid, base, height, width, wt)
        return
    lower_pix, lower_w = pix[lo0 - i0 : hi0 - i0], wa[lo0 - i0 : hi0 - i0]
    for j in range(lower_pix.shape[0]):
        q = lower_pix[j]
        if q >= 0:
            grid[base + q] += lower_w[j]
    upper_pix, upper_w = pix[lo1 - i0 : lo0 - i0], wb[0, lo1 - i0 : lo0 - i0]
    for j in range(upper_pix.shape[0]):
        q = upper_pix[j]
        if q >= 0:
            grid[base + q] += upper_w[j]


@njit(cache=True, nogil=True, error_model="numpy")
def _slab_task(ev, win, grid, geo, bounds, i0, terms, q, zero):  # noqa: ANN001, ANN202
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
    _slab(ev, i0, t_first[wi], span[wi], grid, geo, wi, k, lo0, hi0, lo1, terms)


@njit(cache=True, nogil=True, error_model="numpy")
def _all_bounds(t, off, t_first, span, num_bins, dsec, i0, i1):  # noqa: ANN001, ANN202
    nwin = off.shape[0] - 1
    bounds = np.empty((nwin, num_bins + 1), dtype=np.int64)
    for wi in range(nwin):
        a = min(max(off[wi], i0), i1)
        b = max(min(off[wi + 1], i1), a)
        _bin_bounds(t, t_first[wi], span[wi], num_bins, dsec, a, b, bounds[wi])
    return bounds


_PREP_BLOCK = 1 << 15


def _slabs(ev, win, grid, geo, i0, i1, zero, stats, terms):  # noqa: ANN001, ANN202
    """Events ``i0:i1`` (keys sorted) bin by bin; ``(B * C,)`` slab statistics if ``stats``.

    ``ev = (x, y, t, p)``, ``win = (offsets, t_first, span)``, ``geo = (C, H, W, dsec, rect)``,
    ``terms = (pix, wa, wb)``: the caller's buffers for at least ``i1 - i0`` events (:func:`term_buffers`).
    First each event's terms are computed once (in blocks of events); then each (window, bin) slab is
    filled (``zero`` clears it first: the first chunk, into ``np.empty``) and, with ``stats``, its
    count / sum / sum of squares taken while it is in cache. In parallel, both the event blocks and
    the slabs go to the threads: slabs share no voxel.
    """
    off, t_first, span = win
    num_bins, height, width, dsec, rect = geo
    n = i1 - i0
    pix, wa, wb = terms
    nblk = (n + _PREP_BLOCK - 1) // _PREP_BLOCK
    for blk in prange(nblk):
        a = i0 + blk * _PREP_BLOCK
        b = min(i1, a + _PREP_BLOCK)
        _prep(ev, win, geo, a, b, i0, pix, wa, wb)
    bounds = _all_bounds(ev[2], off, t_first, span, num_bins, dsec, i0, i1)
    nslab = (off.shape[0] - 1) * num_bins
    hw = height * width
    out = _stats_arrays(nslab if stats else 0)
    for q in prange(nslab):
        _slab_task(ev, win, grid, geo, bounds, i0, terms, q, zero)
        if stats:
            _put_slab_stats(out, q, grid, q * hw, (q + 1) * hw)
    return out


slabs_serial, slabs_parallel = serial_and_parallel(_slabs, "slabs")


def term_buffers(n: int, trilinear: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Buffers for ``n`` events' terms of :func:`_slabs`: ``pix (n,) int32``, ``wa (n,) float32``, ``wb``.

    ``wb`` is ``(4, n)`` float32 for rectified ``dsec`` (trilinear: 24 bytes per event in all), ``(1, n)``
    otherwise (12 bytes). Allocated by numpy, which asks the kernel for transparent huge pages on
    large buffers: numba's own allocations do not, and after other code has returned memory to the
    system, faulting in 4 KiB pages of fresh temporaries took about as long as the whole kernel.
    """
    return (
        np.empty(n, dtype=np.int32),
        np.empty(n, dtype=np.float32),
        np.empty((4 if trilinear else 1, n), dtype=np.float32),
    )


# ------------------------------------------------------------------------------------- normalisation
def _slab_stats_body(a, p):  # noqa: ANN001, ANN202
    nslab = a.shape[0] // p
    out = _stats_arrays(nslab)
    for q in prange(nslab):
        _put_slab_stats(out, q, a, q * p, (q + 1) * p)
    return out


_stats_serial, _stats_parallel = serial_and_parallel(_slab_stats_body, "_stats")


def slab_stats(a, p, parallel):  # noqa: ANN001, ANN201
    """Per-slab (``p`` voxels each) non-zero counts, float64 sums and sums of squares of flat ``a``."""
    return (_stats_parallel if parallel else _stats_serial)(a, p)


_BLOCK = 1 << 16


@njit(cache=True, nogil=True, error_model="numpy")
def _std_block(a, mu, sd):  # noqa: ANN001, ANN202
    z = np.float32(0.0)
    for k in range(a.shape[0]):
        v = a[k]
        a[k] = (v - mu) / sd if v != 0 else z


def _standardize_body(a, b, mean, std):  # noqa: ANN001, ANN202
    m = a.shape[0] // b
    nb = (m + _BLOCK - 1) // _BLOCK
    for q in prange(b * nb):
        r, s = q // nb, q % nb
        lo, hi = r * m + s * _BLOCK, r * m + min(m, (s + 1) * _BLOCK)
        _std_block(a[lo:hi], mean[r], std[r])


_standardize_serial, _standardize_parallel = serial_and_parallel(_standardize_body, "_standardize")


def standardize(a, mean, std, parallel):  # noqa: ANN001, ANN201
    """In place: ``a = (a - mean) / std`` where ``a != 0``, 0 elsewhere (float32, row ``r`` of ``(B, M)``)."""
    (_standardize_parallel if parallel else _standardize_serial)(a.reshape(-1), a.shape[0], mean, std)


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


_DBLOCK = 1 << 16


def _decay_body(latest, t_ref, neg_tau, hw2, out):  # noqa: ANN001, ANN202
    """``out[i] = exp(float32(t_ref[w] - latest[i]) / neg_tau)`` (0 where ``latest`` is ``INT64_MIN``).

    ``latest``: ``(B * hw2,)`` int64 µs; ``t_ref``: ``(B,)`` int64; ``neg_tau``: float32 ``-tau``; ``w``
    the window of entry ``i`` (``i // hw2``). The float32 steps of the torch path, in one pass.
    """
    n = latest.shape[0]
    zero = np.float32(0.0)
    for blk in prange((n + _DBLOCK - 1) // _DBLOCK):
        for i in range(blk * _DBLOCK, min(n, (blk + 1) * _DBLOCK)):
            v = latest[i]
            if v == _I64_MIN:
                out[i] = zero
            else:
                out[i] = np.exp(np.float32(t_ref[i // hw2] - v) / neg_tau)
    return out


decay_serial, decay_parallel = serial_and_parallel(_decay_body, "decay")
