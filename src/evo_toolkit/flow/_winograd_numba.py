"""numba kernels of the Winograd tile transforms (imported lazily by :mod:`.fastconv`).

Winograd's minimal filtering algorithms (Lavin & Gray, CVPR 2016) write a convolution as
``Y = A^T [(G g) * (B^T d)]`` per tile: transform the input tile (``B^T``), multiply elementwise with
the transformed filter, transform back (``A^T``). Summed over input channels, the elementwise products
become one matrix product per tile element, which :mod:`.fastconv` leaves to torch's GEMM. These
kernels do the input and output transforms.

* **F(2x2, 3x3)** for 3x3 convolutions (stride 1, zero padding 1): every 2x2 output block from the 4x4
  input tile around it, 16 multiplications per channel pair instead of 36.

  - :func:`input_tiles`: ``B^T d B`` of every tile of the padded input into ``(16, C, P)``, with
    ``P = B * ceil(H / 2) * ceil(W / 2)`` tiles (image-major, then tile rows, then tile columns);
  - :func:`output_tiles`: ``A^T m A`` of every tile of the ``(16, K, P)`` products into the
    ``(B, K, H, W)`` output, plus the bias, optionally through a ReLU.

  Its transform matrices hold only 0 and +-1, so both transforms are additions.
* **F(4, 5)** along one axis for 1x5 and 5x1 convolutions ('same' padding 2): 4 outputs from an
  8-sample tile, 8 multiplications per channel pair instead of 20 (``line_*`` kernels, tiles along W
  or along H; the output transform adds a given ``(B, K, H, W)`` map).

Each output value is computed by one thread, so the results do not depend on the thread count.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from evo_toolkit.utils.numba_pool import prefer_openmp, serial_and_parallel

prefer_openmp()  # before numba's pool starts (see evo_toolkit.utils.numba_pool)


def _input_body(xp, v):  # noqa: ANN001, ANN202
    """``xp``: (B, C, 2 th + 2, 2 tw + 2) float32, the zero-padded input; ``v``: (16, C, B th tw) out."""
    nb, nc, hp, wp = xp.shape
    th = (hp - 2) // 2
    tw = (wp - 2) // 2
    for bc in prange(nb * nc):
        b = bc // nc
        c = bc - b * nc
        img = xp[b, c]
        for i in range(th):
            r0 = img[2 * i]
            r1 = img[2 * i + 1]
            r2 = img[2 * i + 2]
            r3 = img[2 * i + 3]
            p0 = (b * th + i) * tw
            for j in range(tw):
                x = 2 * j
                # B^T along the columns of each tile row: (d0 - d2, d1 + d2, d2 - d1, d1 - d3)
                a0 = r0[x] - r0[x + 2]
                a1 = r0[x + 1] + r0[x + 2]
                a2 = r0[x + 2] - r0[x + 1]
                a3 = r0[x + 1] - r0[x + 3]
                b0 = r1[x] - r1[x + 2]
                b1 = r1[x + 1] + r1[x + 2]
                b2 = r1[x + 2] - r1[x + 1]
                b3 = r1[x + 1] - r1[x + 3]
                c0 = r2[x] - r2[x + 2]
                c1 = r2[x + 1] + r2[x + 2]
                c2 = r2[x + 2] - r2[x + 1]
                c3 = r2[x + 1] - r2[x + 3]
                e0 = r3[x] - r3[x + 2]
                e1 = r3[x + 1] + r3[x + 2]
                e2 = r3[x + 2] - r3[x + 1]
                e3 = r3[x + 1] - r3[x + 3]
                p = p0 + j
                # then along the rows
                v[0, c, p] = a0 - c0
                v[1, c, p] = a1 - c1
                v[2, c, p] = a2 - c2
                v[3, c, p] = a3 - c3
                v[4, c, p] = b0 + c0
                v[5, c, p] = b1 + c1
                v[6, c, p] = b2 + c2
                v[7, c, p] = b3 + c3
                v[8, c, p] = c0 - b0
                v[9, c, p] = c1 - b1
                v[10, c, p] = c2 - b2
                v[11, c, p] = c3 - b3
                v[12, c, p] = b0 - e0
                v[13, c, p] = b1 - e1
                v[14, c, p] = b2 - e2
                v[15, c, p] = b3 - e3
    return v


def _output_body(m, bias, relu, y):  # noqa: ANN001, ANN202
    """``m``: (16, K, B th tw) float32 products; ``bias``: (K,); ``y``: (B, K, H, W) out."""
    nb, nk, h, w = y.shape
    th = (h + 1) // 2
    tw = (w + 1) // 2
    zero = np.float32(0.0)
    for bk in prange(nb * nk):
        b = bk // nk
        k = bk - b * nk
        out = y[b, k]
        bk_bias = bias[k]
        for i in range(th):
            p0 = (b * th + i) * tw
            y0 = 2 * i
            for j in range(tw):
                p = p0 + j
                # A^T along the rows: (m0 + m1 + m2, m1 - m2 - m3) for each of the 4 columns
                s00 = m[0, k, p] + m[4, k, p] + m[8, k, p]
                s01 = m[1, k, p] + m[5, k, p] + m[9, k, p]
                s02 = m[2, k, p] + m[6, k, p] + m[10, k, p]
                s03 = m[3, k, p] + m[7, k, p] + m[11, k, p]
                s10 = m[4, k, p] - m[8, k, p] - m[12, k, p]
                s11 = m[5, k, p] - m[9, k, p] - m[13, k, p]
                s12 = m[6, k, p] - m[10, k, p] - m[14, k, p]
                s13 = m[7, k, p] - m[11, k, p] - m[15, k, p]
                # then along the columns
                o00 = s00 + s01 + s02 + bk_bias
                o01 = s01 - s02 - s03 + bk_bias
                o10 = s10 + s11 + s12 + bk_bias
                o11 = s11 - s12 - s13 + bk_bias
                if relu:
                    o00 = max(o00, zero)
                    o01 = max(o01, zero)
                    o10 = max(o10, zero)
                    o11 = max(o11, zero)
                x = 2 * j
                out[y0, x] = o00
                if x + 1 < w:
                    out[y0, x + 1] = o01
                if y0 + 1 < h:
                    out[y0 + 1, x] = o10
                    if x + 1 < w:
                        out[y0 + 1, x + 1] = o11
    return y


# --- F(4, 5) along one image axis: 8-sample tiles with a stride of 4, 4 outputs per tile -------------
# The input transform B^T and the output transform A^T of the interpolation points
# (0, 1, -1, 2, -2, 1/2, -1/2, inf), written out with the usual pairing of the symmetric rows;
# fastconv.LINE_POINTS holds the same points, fastconv.line_matrices the matrices, and the tests check
# the two against each other.


@njit(cache=True, nogil=True, inline="always")
def _line_tile(d0, d1, d2, d3, d4, d5, d6, d7):  # noqa: ANN001, ANN202
    """B^T of one tile: 8 samples -> 8 Winograd-domain values."""
    e = d2 + d6 - np.float32(4.25) * d4
    o = d1 + d5 - np.float32(4.25) * d3
    e2 = np.float32(0.25) * d2 - np.float32(1.25) * d4 + d6
    o2 = np.float32(0.5) * d1 - np.float32(2.5) * d3 + np.float32(2.0) * d5
    e3 = np.float32(4.0) * d2 - np.float32(5.0) * d4 + d6
    o3 = np.float32(2.0) * d1 - np.float32(2.5) * d3 + np.float32(0.5) * d5
    return (
        d6 - d0 + np.float32(5.25) * (d2 - d4),
        e + o,
        e - o,
        e2 + o2,
        e2 - o2,
        e3 + o3,
        e3 - o3,
        d7 - d1 + np.float32(5.25) * (d3 - d5),
    )


@njit(cache=True, nogil=True, inline="always")
def _line_untile(m0, m1, m2, m3, m4, m5, m6, m7):  # noqa: ANN001, ANN202
    """A^T of one tile: 8 products -> 4 outputs."""
    s1 = m1 + m2
    s2 = m3 + m4
    s3 = m5 + m6
    t1 = m1 - m2
    t2 = m3 - m4
    t3 = m5 - m6
    return (
        m0 + s1 + s2 + s3,
        t1 + np.float32(2.0) * t2 + np.float32(0.5) * t3,
        s1 + np.float32(4.0) * s2 + np.float32(0.25) * s3,
        t1 + np.float32(8.0) * t2 + np.float32(0.125) * t3 + m7,
    )


def _line_input_w_body(x, v):  # noqa: ANN001, ANN202
    """Tiles along W. ``x``: (B, C, H, W) float32; ``v``: (8, C, B H T) out, ``T = ceil(W / 4)``.

    Tile ``j`` of a row reads columns ``4 j - 2 .. 4 j + 5`` (zero outside the row: 'same' padding of 2).
    """
    nb, nc, h, w = x.shape
    nt = (w + 3) // 4
    for bc in prange(nb * nc):
        b = bc // nc
        c = bc - b * nc
        buf = np.zeros(4 * nt + 4, dtype=np.float32)
        for row in range(h):
            src = x[b, c, row]
            for i in range(w):
                buf[2 + i] = src[i]
            p0 = (b * h + row) * nt
            for j in range(nt):
                q = 4 * j
                t0, t1, t2, t3, t4, t5, t6, t7 = _line_tile(
                    buf[q], buf[q + 1], buf[q + 2], buf[q + 3], buf[q + 4], buf[q + 5], buf[q + 6], buf[q + 7]
                )
                p = p0 + j
                v[0, c, p] = t0
                v[1, c, p] = t1
                v[2, c, p] = t2
                v[3, c, p] = t3
                v[4, c, p] = t4
                v[5, c, p] = t5
                v[6, c, p] = t6
                v[7, c, p] = t7
    return v


def _line_input_h_body(x, v):  # noqa: ANN001, ANN202
    """Tiles along H. ``x``: (B, C, H, W) float32; ``v``: (8, C, B T W) out, ``T = ceil(H / 4)``.

    Tile ``i`` of a column reads rows ``4 i - 2 .. 4 i + 5`` (zero outside the image).
    """
    nb, nc, h, w = x.shape
    nt = (h + 3) // 4
    zero = np.zeros(w, dtype=np.float32)
    for bc in prange(nb * nc):
        b = bc // nc
        c = bc - b * nc
        img = x[b, c]
        for i in range(nt):
            y = 4 * i - 2
            r0 = img[y] if 0 <= y < h else zero
            r1 = img[y + 1] if 0 <= y + 1 < h else zero
            r2 = img[y + 2] if y + 2 < h else zero
            r3 = img[y + 3] if y + 3 < h else zero
            r4 = img[y + 4] if y + 4 < h else zero
            r5 = img[y + 5] if y + 5 < h else zero
            r6 = img[y + 6] if y + 6 < h else zero
            r7 = img[y + 7] if y + 7 < h else zero
            p0 = (b * nt + i) * w
            for col in range(w):
                t0, t1, t2, t3, t4, t5, t6, t7 = _line_tile(
                    r0[col], r1[col], r2[col], r3[col], r4[col], r5[col], r6[col], r7[col]
                )
                p = p0 + col
                v[0, c, p] = t0
                v[1, c, p] = t1
                v[2, c, p] = t2
                v[3, c, p] = t3
                v[4, c, p] = t4
                v[5, c, p] = t5
                v[6, c, p] = t6
                v[7, c, p] = t7
    return v


def _line_output_w_body(m, add, y):  # noqa: ANN001, ANN202
    """``m``: (8, K, B H T) products of tiles along W; ``add``, ``y``: (B, K, H, W); ``y = A^T m + add``."""
    nb, nk, h, w = y.shape
    nt = (w + 3) // 4
    for bk in prange(nb * nk):
        b = bk // nk
        k = bk - b * nk
        for row in range(h):
            out = y[b, k, row]
            extra = add[b, k, row]
            p0 = (b * h + row) * nt
            for j in range(nt):
                p = p0 + j
                o = _line_untile(
                    m[0, k, p],
                    m[1, k, p],
                    m[2, k, p],
                    m[3, k, p],
                    m[4, k, p],
                    m[5, k, p],
                    m[6, k, p],
                    m[7, k, p],
                )
                q = 4 * j
                out[q] = o[0] + extra[q]
                if q + 1 < w:
                    out[q + 1] = o[1] + extra[q + 1]
                if q + 2 < w:
                    out[q + 2] = o[2] + extra[q + 2]
                if q + 3 < w:
                    out[q + 3] = o[3] + extra[q + 3]
    return y


def _line_output_h_body(m, add, y):  # noqa: ANN001, ANN202
    """``m``: (8, K, B T W) products of tiles along H; ``add``, ``y``: (B, K, H, W); ``y = A^T m + add``."""
    nb, nk, h, w = y.shape
    nt = (h + 3) // 4
    for bk in prange(nb * nk):
        b = bk // nk
        k = bk - b * nk
        img = y[b, k]
        extra = add[b, k]
        for i in range(nt):
            p0 = (b * nt + i) * w
            y0 = 4 * i
            if y0 + 3 < h:  # a full tile of 4 rows
                for col in range(w):
                    p = p0 + col
                    o0, o1, o2, o3 = _line_untile(
                        m[0, k, p],
                        m[1, k, p],
                        m[2, k, p],
                        m[3, k, p],
                        m[4, k, p],
                        m[5, k, p],
                        m[6, k, p],
                        m[7, k, p],
                    )
                    img[y0, col] = o0 + extra[y0, col]
                    img[y0 + 1, col] = o1 + extra[y0 + 1, col]
                    img[y0 + 2, col] = o2 + extra[y0 + 2, col]
                    img[y0 + 3, col] = o3 + extra[y0 + 3, col]
                continue
            for col in range(w):  # the last, partial tile
                p = p0 + col
                o = _line_untile(
                    m[0, k, p],
                    m[1, k, p],
                    m[2, k, p],
                    m[3, k, p],
                    m[4, k, p],
                    m[5, k, p],
                    m[6, k, p],
                    m[7, k, p],
                )
                img[y0, col] = o[0] + extra[y0, col]
                if y0 + 1 < h:
                    img[y0 + 1, col] = o[1] + extra[y0 + 1, col]
                if y0 + 2 < h:
                    img[y0 + 2, col] = o[2] + extra[y0 + 2, col]
    return y


input_tiles_serial, input_tiles_parallel = serial_and_parallel(_input_body, "winograd_input")
output_tiles_serial, output_tiles_parallel = serial_and_parallel(_output_body, "winograd_output")
line_input_w_serial, line_input_w_parallel = serial_and_parallel(_line_input_w_body, "winograd_line_input_w")
line_input_h_serial, line_input_h_parallel = serial_and_parallel(_line_input_h_body, "winograd_line_input_h")
line_output_w_serial, line_output_w_parallel = serial_and_parallel(
    _line_output_w_body, "winograd_line_output_w"
)
line_output_h_serial, line_output_h_parallel = serial_and_parallel(
    _line_output_h_body, "winograd_line_output_h"
)
