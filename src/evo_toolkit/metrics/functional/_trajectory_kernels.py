"""Optional numba kernels for the trajectory metrics on CPU (one pass over the poses or the pairs).

:mod:`evo_toolkit.metrics.functional.trajectory` computes the same quantities with torch (any
device); these kernels are used for float64 CPU tensors when numba imports (and
``EVO_TOOLKIT_NUMBA`` is not ``0``). Same formulas, so the values agree to float64 rounding.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import torch

_STATE: dict[str, Any] = {}


def available() -> bool:
    """True when numba can be used (importable, and ``EVO_TOOLKIT_NUMBA`` not ``0``)."""
    if os.environ.get("EVO_TOOLKIT_NUMBA", "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    if "impl" not in _STATE:
        try:
            _STATE["impl"] = _build()
        except ImportError:
            _STATE["impl"] = None
    return _STATE["impl"] is not None


def usable(*tensors: torch.Tensor) -> bool:
    """The kernels apply: CPU float64 tensors and numba available."""
    return all(t.device.type == "cpu" and t.dtype == torch.float64 for t in tensors) and available()


def _build() -> dict[str, Any]:
    from numba import njit

    @njit(cache=True, nogil=True, error_model="numpy")
    def se3_error(P):  # noqa: ANN001, ANN202
        n = P.shape[0]
        out = np.empty(n)
        for k in range(n):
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
            out[k] = e if total - total == 0.0 else np.inf  # NaN or inf anywhere -> inf (fails any tolerance)
        return out

    @njit(cache=True, nogil=True, error_model="numpy")
    def pair_errors(P, Q, ii, jj, rotation):  # noqa: ANN001, ANN202
        m = ii.shape[0]
        trans = np.empty(m)
        rot = np.empty(m if rotation else 0)
        ref = np.empty(m)
        ci = np.empty((3, 3))
        cj = np.empty((3, 3))
        for k in range(m):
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
                for a in range(3):
                    for b in range(3):  # C = R_Q R_P^T at i and at j
                        ci[a, b] = Q[i, a, 0] * P[i, b, 0] + Q[i, a, 1] * P[i, b, 1] + Q[i, a, 2] * P[i, b, 2]
                        cj[a, b] = Q[j, a, 0] * P[j, b, 0] + Q[j, a, 1] * P[j, b, 1] + Q[j, a, 2] * P[j, b, 2]
                tr = 0.0
                for a in range(3):
                    tr += ci[a, 0] * cj[a, 0] + ci[a, 1] * cj[a, 1] + ci[a, 2] * cj[a, 2]

                def mm(a, b):  # noqa: ANN001, ANN202  (M = C_i C_j^T)
                    return ci[a, 0] * cj[b, 0] + ci[a, 1] * cj[b, 1] + ci[a, 2] * cj[b, 2]

                v0, v1, v2 = mm(2, 1) - mm(1, 2), mm(0, 2) - mm(2, 0), mm(1, 0) - mm(0, 1)
                rot[k] = np.arctan2(0.5 * np.sqrt(v0 * v0 + v1 * v1 + v2 * v2), 0.5 * (tr - 1.0))
        return trans, rot, ref

    @njit(cache=True, nogil=True, error_model="numpy")
    def path_ids(steps, delta):  # noqa: ANN001, ANN202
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

    @njit(cache=True, nogil=True, error_model="numpy")
    def step_lengths(P):  # noqa: ANN001, ANN202
        n = P.shape[0]
        out = np.empty(max(n - 1, 0))
        for k in range(n - 1):
            d0 = P[k + 1, 0, 3] - P[k, 0, 3]
            d1 = P[k + 1, 1, 3] - P[k, 1, 3]
            d2 = P[k + 1, 2, 3] - P[k, 2, 3]
            out[k] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        return out

    @njit(cache=True, nogil=True, error_model="numpy")
    def position_moments(P, Q, n):  # noqa: ANN001, ANN202
        sx0 = sx1 = sx2 = sy0 = sy1 = sy2 = 0.0
        for k in range(n):
            sx0 += P[k, 0, 3]
            sx1 += P[k, 1, 3]
            sx2 += P[k, 2, 3]
            sy0 += Q[k, 0, 3]
            sy1 += Q[k, 1, 3]
            sy2 += Q[k, 2, 3]
        mx = np.array([sx0, sx1, sx2]) / n
        my = np.array([sy0, sy1, sy2]) / n
        c00 = c01 = c02 = c10 = c11 = c12 = c20 = c21 = c22 = var = 0.0
        for k in range(n):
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
        cov = np.array([[c00, c01, c02], [c10, c11, c12], [c20, c21, c22]]) / n
        return mx, my, cov, var / n

    @njit(cache=True, nogil=True, error_model="numpy")
    def aligned_errors(P, Q, R, t, s):  # noqa: ANN001, ANN202
        n = P.shape[0]
        out = np.empty(n)
        for k in range(n):
            sq = 0.0
            for a in range(3):  # (s p) R^T + t, the expression of _aligned_positions
                v = (s * P[k, 0, 3]) * R[a, 0] + (s * P[k, 1, 3]) * R[a, 1] + (s * P[k, 2, 3]) * R[a, 2]
                d = v + t[a] - Q[k, a, 3]
                sq += d * d
            out[k] = np.sqrt(sq)
        return out

    return {
        "se3_error": se3_error,
        "pair_errors": pair_errors,
        "path_ids": path_ids,
        "step_lengths": step_lengths,
        "position_moments": position_moments,
        "aligned_errors": aligned_errors,
    }


def se3_error(P: torch.Tensor) -> torch.Tensor:
    """``(N,)`` largest deviation of each pose from SE(3) (last row, ``R^T R - I``, ``det R - 1``)."""
    return torch.from_numpy(_STATE["impl"]["se3_error"](P.contiguous().numpy()))


def pair_errors(
    P: torch.Tensor, Q: torch.Tensor, pairs: torch.Tensor, rotation: bool
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """Translation error, rotation error (rad, ``None`` unless ``rotation``), reference motion per pair."""
    idx = pairs.to(torch.int64).contiguous().numpy()
    trans, rot, ref = _STATE["impl"]["pair_errors"](
        P.contiguous().numpy(), Q.contiguous().numpy(), idx[:, 0].copy(), idx[:, 1].copy(), rotation
    )
    return torch.from_numpy(trans), torch.from_numpy(rot) if rotation else None, torch.from_numpy(ref)


def step_lengths(P: torch.Tensor) -> np.ndarray:
    """``(N - 1,)`` distances between consecutive positions of ``(N, 4, 4)`` poses (m)."""
    return _STATE["impl"]["step_lengths"](P.contiguous().numpy())


def position_moments(
    P: torch.Tensor, Q: torch.Tensor, n: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, float]:
    """Means of the first ``n`` positions of ``P`` and ``Q``, their cross-covariance and ``P``'s variance.

    The inputs of :func:`~evo_toolkit.trajectory.align.umeyama_from_moments`: ``(3,)``, ``(3,)``,
    ``(3, 3)`` ``1/n sum (q_i - mq)(p_i - mp)^T`` and ``1/n sum |p_i - mp|^2``, in two passes.
    """
    mx, my, cov, var = _STATE["impl"]["position_moments"](P.contiguous().numpy(), Q.contiguous().numpy(), n)
    return torch.from_numpy(mx), torch.from_numpy(my), torch.from_numpy(cov), float(var)


def aligned_errors(
    P: torch.Tensor, Q: torch.Tensor, R: torch.Tensor, t: torch.Tensor, s: float
) -> torch.Tensor:
    """``(N,)`` distances ``|s R p_i + t - q_i|`` of the aligned estimate to the reference positions (m)."""
    p, q, r, tt = (v.contiguous().numpy() for v in (P, Q, R, t))
    return torch.from_numpy(_STATE["impl"]["aligned_errors"](p, q, r, tt, float(s)))


def path_ids(steps: np.ndarray, delta: float) -> np.ndarray:
    """Ids cut along the path: a new id where the length accumulated since the last one reaches ``delta``."""
    return _STATE["impl"]["path_ids"](np.ascontiguousarray(steps, dtype=np.float64), float(delta))
