"""numba kernels behind :mod:`evo_toolkit.metrics.functional._trajectory_kernels` (imported lazily).

Poses are ``(N, 4, 4)`` float64 arrays. The per-pose passes work on fixed blocks of ``BLOCK`` poses:
a serial and a parallel driver (:func:`~evo_toolkit.utils.numba_pool.serial_and_parallel`) run the
same block function, and reductions combine the per-block results in block order, so the values do
not depend on the thread count.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from evo_toolkit.utils.numba_pool import prefer_openmp, serial_and_parallel

prefer_openmp()  # before numba's pool starts (see evo_toolkit.utils.numba_pool)

#: poses per block of the per-pose passes (a block's poses are 512 KiB: one thread's share in cache)
BLOCK = 4096


@njit(cache=True, nogil=True, inline="always")
def _blocks(n):  # noqa: ANN001, ANN202
    return (n + BLOCK - 1) // BLOCK


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _se3_error_of(P, k):  # noqa: ANN001, ANN202
    """Largest deviation of pose ``k`` from SE(3); ``inf`` when an entry is NaN or infinite."""
    e = max(abs(P[k, 3, 0]), abs(P[k, 3, 1]), abs(P[k, 3, 2]), abs(P[k, 3, 3] - 1.0))
    for a in range(3):
        for b in range(a, 3):
            d = P[k, 0, a] * P[k, 0, b] + P[k, 1, a] * P[k, 1, b] + P[k, 2, a] * P[k, 2, b]
            e = max(e, abs(d - (1.0 if a == b else 0.0)))
    det = (
        P[k, 0, 0] * (P[k, 1, 1] * P[k, 2, 2] - P[k, 2, 1] * P[k, 1, 2])
        - P[k, 0, 1] * (P[k, 1, 0] * P[k, 2, 2] - P[k, 2, 0] * P[k, 1, 2])
        + P[k, 0, 2] * (P[k, 1, 0] * P[k, 2, 1] - P[k, 2, 0] * P[k, 1, 1])
    )
    e = max(e, abs(det - 1.0))
    total = 0.0
    for a in range(4):
        for b in range(4):
            total += P[k, a, b]
    return e if total - total == 0.0 else np.inf  # NaN or inf anywhere -> inf (fails any tolerance)


def _se3_max_error(P):  # noqa: ANN001, ANN202
    n = P.shape[0]
    nb = _blocks(n)
    worst = np.zeros(max(nb, 1))
    for q in prange(nb):
        e = 0.0
        for k in range(q * BLOCK, min(n, (q + 1) * BLOCK)):
            e = max(e, _se3_error_of(P, k))
        worst[q] = e
    return worst.max()


def _position_sums(P, Q, n):  # noqa: ANN001, ANN202
    """``(blocks, 6)`` sums of the first ``n`` positions of P (columns 0-2) and Q (3-5), per block."""
    nb = _blocks(n)
    out = np.zeros((max(nb, 1), 6))
    for q in prange(nb):
        s0 = s1 = s2 = r0 = r1 = r2 = 0.0
        for k in range(q * BLOCK, min(n, (q + 1) * BLOCK)):
            s0 += P[k, 0, 3]
            s1 += P[k, 1, 3]
            s2 += P[k, 2, 3]
            r0 += Q[k, 0, 3]
            r1 += Q[k, 1, 3]
            r2 += Q[k, 2, 3]
        out[q, 0], out[q, 1], out[q, 2], out[q, 3], out[q, 4], out[q, 5] = s0, s1, s2, r0, r1, r2
    return out


def _centred_products(P, Q, n, mx, my):  # noqa: ANN001, ANN202
    """``(blocks, 10)`` per block: ``sum (q - my)(p - mx)^T`` row-major (0-8) and ``sum |p - mx|^2`` (9)."""
    nb = _blocks(n)
    out = np.zeros((max(nb, 1), 10))
    for q in prange(nb):
        c00 = c01 = c02 = c10 = c11 = c12 = c20 = c21 = c22 = var = 0.0
        for k in range(q * BLOCK, min(n, (q + 1) * BLOCK)):
            x0, x1, x2 = P[k, 0, 3] - mx[0], P[k, 1, 3] - mx[1], P[k, 2, 3] - mx[2]
            y0, y1, y2 = Q[k, 0, 3] - my[0], Q[k, 1, 3] - my[1], Q[k, 2, 3] - my[2]
            var += x0 * x0 + x1 * x1 + x2 * x2
            c00 += y0 * x0
            c01 += y0 * x1
            c02 += y0 * x2
            c10 += y1 * x0
            c11 += y1 * x1
            c12 += y1 * x2
            c20 += y2 * x0
            c21 += y2 * x1
            c22 += y2 * x2
        out[q, 0], out[q, 1], out[q, 2] = c00, c01, c02
        out[q, 3], out[q, 4], out[q, 5] = c10, c11, c12
        out[q, 6], out[q, 7], out[q, 8], out[q, 9] = c20, c21, c22, var
    return out


def _aligned_errors(P, Q, R, t, s):  # noqa: ANN001, ANN202
    n = P.shape[0]
    out = np.empty(n)
    for q in prange(_blocks(n)):
        for k in range(q * BLOCK, min(n, (q + 1) * BLOCK)):
            sq = 0.0
            for a in range(3):  # (s p) R^T + t, the expression of the torch path
                v = (s * P[k, 0, 3]) * R[a, 0] + (s * P[k, 1, 3]) * R[a, 1] + (s * P[k, 2, 3]) * R[a, 2]
                d = v + t[a] - Q[k, a, 3]
                sq += d * d
            out[k] = np.sqrt(sq)
    return out


def _step_lengths(P):  # noqa: ANN001, ANN202
    m = max(P.shape[0] - 1, 0)
    out = np.empty(m)
    for q in prange(_blocks(m)):
        for k in range(q * BLOCK, min(m, (q + 1) * BLOCK)):
            d0 = P[k + 1, 0, 3] - P[k, 0, 3]
            d1 = P[k + 1, 1, 3] - P[k, 1, 3]
            d2 = P[k + 1, 2, 3] - P[k, 2, 3]
            out[k] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return out


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _rotation_error_of(P, Q, i, j):  # noqa: ANN001, ANN202
    """Angle (rad) of ``M = C_i C_j^T``, ``C_k = R_Qk R_Pk^T``: the rotation error of pair ``(i, j)``."""
    ci = np.empty((3, 3))
    cj = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            ci[a, b] = Q[i, a, 0] * P[i, b, 0] + Q[i, a, 1] * P[i, b, 1] + Q[i, a, 2] * P[i, b, 2]
            cj[a, b] = Q[j, a, 0] * P[j, b, 0] + Q[j, a, 1] * P[j, b, 1] + Q[j, a, 2] * P[j, b, 2]
    tr = 0.0
    for a in range(3):
        tr += ci[a, 0] * cj[a, 0] + ci[a, 1] * cj[a, 1] + ci[a, 2] * cj[a, 2]
    m21 = ci[2, 0] * cj[1, 0] + ci[2, 1] * cj[1, 1] + ci[2, 2] * cj[1, 2]
    m12 = ci[1, 0] * cj[2, 0] + ci[1, 1] * cj[2, 1] + ci[1, 2] * cj[2, 2]
    m02 = ci[0, 0] * cj[2, 0] + ci[0, 1] * cj[2, 1] + ci[0, 2] * cj[2, 2]
    m20 = ci[2, 0] * cj[0, 0] + ci[2, 1] * cj[0, 1] + ci[2, 2] * cj[0, 2]
    m10 = ci[1, 0] * cj[0, 0] + ci[1, 1] * cj[0, 1] + ci[1, 2] * cj[0, 2]
    m01 = ci[0, 0] * cj[1, 0] + ci[0, 1] * cj[1, 1] + ci[0, 2] * cj[1, 2]
    v0, v1, v2 = m21 - m12, m02 - m20, m10 - m01
    return np.arctan2(0.5 * np.sqrt(v0 * v0 + v1 * v1 + v2 * v2), 0.5 * (tr - 1.0))


def _pair_errors(P, Q, ii, jj, rotation):  # noqa: ANN001, ANN202
    m = ii.shape[0]
    trans = np.empty(m)
    rot = np.empty(m if rotation else 0)
    ref = np.empty(m)
    for q in prange(_blocks(m)):
        for k in range(q * BLOCK, min(m, (q + 1) * BLOCK)):
            i, j = ii[k], jj[k]
            sq = 0.0
            sr = 0.0
            for a in range(3):
                dp = 0.0
                dq = 0.0
                for c in range(3):
                    dp += P[i, c, a] * (P[j, c, 3] - P[i, c, 3])
                    dq += Q[i, c, a] * (Q[j, c, 3] - Q[i, c, 3])
                sq += (dp - dq) * (dp - dq)
                sr += dq * dq
            trans[k] = np.sqrt(sq)
            ref[k] = np.sqrt(sr)
            if rotation:
                rot[k] = _rotation_error_of(P, Q, i, j)
    return trans, rot, ref


@njit(cache=True, nogil=True, error_model="numpy")
def path_ids(steps, delta):  # noqa: ANN001, ANN202
    """Ids cut along the path (sequential by nature: each cut depends on the previous one)."""
    ids = np.empty(steps.shape[0] + 1, dtype=np.int64)
    ids[0] = 0
    m = 1
    acc = 0.0
    for k in range(steps.shape[0]):
        acc += steps[k]
        if acc >= delta:
            ids[m] = k + 1
            m += 1
            acc = 0.0
    return ids[:m].copy()


se3_max_error_serial, se3_max_error_parallel = serial_and_parallel(_se3_max_error, "se3_max_error")
position_sums_serial, position_sums_parallel = serial_and_parallel(_position_sums, "position_sums")
centred_products_serial, centred_products_parallel = serial_and_parallel(
    _centred_products, "centred_products"
)
aligned_errors_serial, aligned_errors_parallel = serial_and_parallel(_aligned_errors, "aligned_errors")
step_lengths_serial, step_lengths_parallel = serial_and_parallel(_step_lengths, "step_lengths")
pair_errors_serial, pair_errors_parallel = serial_and_parallel(_pair_errors, "pair_errors")
