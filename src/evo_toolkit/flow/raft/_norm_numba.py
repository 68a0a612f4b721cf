"""numba kernel behind :func:`evo_toolkit.flow.raft.encoders.instance_norm_` (imported lazily).

One image's channels-last activations are a (P, C) float32 matrix (P = H W pixels). The statistics are
summed over fixed blocks of pixels in float64 and the blocks reduced in order, so the values do not
depend on the thread count; the normalisation (and ReLU) is written back in place.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from evo_toolkit.utils.numba_pool import prefer_openmp, serial_and_parallel

prefer_openmp()  # before numba's pool starts (see evo_toolkit.utils.numba_pool)

#: pixels per block of the statistics pass
BLOCK = 1024


@njit(cache=True, nogil=True, inline="always")
def _blocks(n):  # noqa: ANN001, ANN202
    return (n + BLOCK - 1) // BLOCK


def _sums(x):  # noqa: ANN001, ANN202
    """``(blocks, 2, C)`` float64 per-block sums of ``x`` and ``x^2`` over the pixels of (P, C) ``x``."""
    n, c = x.shape
    nb = _blocks(n)
    out = np.zeros((max(nb, 1), 2, c))
    for q in prange(nb):
        s = out[q, 0]
        s2 = out[q, 1]
        for i in range(q * BLOCK, min(n, (q + 1) * BLOCK)):
            for k in range(c):
                v = np.float64(x[i, k])
                s[k] += v
                s2[k] += v * v
    return out


def _normalise(x, mean, rstd, relu):  # noqa: ANN001, ANN202
    """``x <- (x - mean) * rstd`` per channel (then ``max(., 0)`` with ``relu``), in place."""
    n, c = x.shape
    zero = np.float32(0.0)
    for q in prange(_blocks(n)):
        for i in range(q * BLOCK, min(n, (q + 1) * BLOCK)):
            for k in range(c):
                v = (x[i, k] - mean[k]) * rstd[k]
                x[i, k] = max(v, zero) if relu else v


sums_serial, sums_parallel = serial_and_parallel(_sums, "sums")
normalise_serial, normalise_parallel = serial_and_parallel(_normalise, "normalise")
