"""numba kernel of the correlation window lookup (imported lazily by :mod:`.corr`; needs numba).

For each query pixel and pyramid level it reads the integer ``(2r+2) x (2r+2)`` patch around the
scaled correspondence once and interpolates it separably: along x, then along y (every window cell of
one query shares the sub-pixel fraction, as in the ``"gather"`` lookup). Cells outside the map read 0
(``grid_sample``'s zero padding); a correspondence so far off the map that no cell reaches it gives
zeros, one that is not finite NaN (as ``grid_sample``). The window is written straight into the
``(B, L * (2r+1)**2, H, W)`` output in the reference's channel order (the first window index offsets
x). Queries go to the threads in blocks of 256; each output value is computed by one thread, so the
result does not depend on the thread count.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from evo_toolkit.utils.numba_pool import prefer_openmp, serial_and_parallel

prefer_openmp()  # before numba's pool starts (see evo_toolkit.utils.numba_pool)

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)


@njit(cache=True, nogil=True, error_model="numpy")
def _window(level, q, sx, sy, radius, out, base, hw, rows):  # noqa: ANN001, ANN202
    """Sample one level's window of query ``q`` at ``(sx, sy)`` into ``out[base + c * hw]``.

    ``level``: ``(N, Hl, Wl)`` float32; ``rows``: a ``(2r+2, 2r+1)`` float32 scratch of the x-interpolated
    patch rows.
    """
    k = 2 * radius + 1
    hl, wl = level.shape[1], level.shape[2]
    reach = np.float32(radius + 1)
    if not (np.isfinite(sx) and np.isfinite(sy)):  # as grid_sample: a NaN / inf correspondence gives NaN
        for c in range(k * k):
            out[base + c * hw] = np.float32(np.nan)
        return
    if not (sx > -reach - _F1 and sx < wl + reach and sy > -reach - _F1 and sy < hl + reach):
        for c in range(k * k):
            out[base + c * hw] = _F0  # no cell of the window on the map
        return
    fx0 = np.floor(sx)
    fy0 = np.floor(sy)
    fx = sx - fx0
    fy = sy - fy0
    gx = _F1 - fx
    gy = _F1 - fy
    x0 = np.int64(fx0) - radius
    y0 = np.int64(fy0) - radius
    m = level[q]
    for jj in range(k + 1):
        row = y0 + jj
        if row < 0 or row >= hl:
            for i in range(k):
                rows[jj, i] = _F0
            continue
        left = m[row, x0] if 0 <= x0 < wl else _F0
        for i in range(k):
            col = x0 + i + 1
            right = m[row, col] if 0 <= col < wl else _F0
            rows[jj, i] = left * gx + right * fx
            left = right
    for i in range(k):
        for j in range(k):
            out[base + (i * k + j) * hw] = rows[j, i] * gy + rows[j + 1, i] * fy


def _lookup_body(levels, cx, cy, radius, hw, out):  # noqa: ANN001, ANN202
    """All queries: ``levels`` a tuple of ``(N, Hl, Wl)``, ``cx`` / ``cy`` ``(N,)`` level-0 pixels."""
    n = cx.shape[0]
    k = 2 * radius + 1
    nl = len(levels)
    per_image = nl * k * k * hw
    blocks = (n + 255) // 256
    for blk in prange(blocks):
        rows = np.empty((k + 1, k), dtype=np.float32)
        for q in range(blk * 256, min(n, (blk + 1) * 256)):
            b = q // hw
            base = b * per_image + (q - b * hw)
            scale = _F1
            for lv in range(nl):
                at = base + lv * k * k * hw
                _window(levels[lv], q, cx[q] * scale, cy[q] * scale, radius, out, at, hw, rows)
                scale = scale * np.float32(0.5)  # exact: the level's pixel is 2**lv level-0 pixels
    return out


lookup_serial, lookup_parallel = serial_and_parallel(_lookup_body, "lookup")
