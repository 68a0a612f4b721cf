"""Optional numba kernels for the trajectory metrics on CPU (one pass over the poses or the pairs).

:mod:`evo_toolkit.metrics.functional.trajectory` computes the same quantities with torch (any
device); these kernels are used for float64 CPU tensors when numba imports (and
``EVO_TOOLKIT_NUMBA`` is not ``0``). Same formulas, so the values agree to float64 rounding.

Threads: torch's intra-op count (:func:`~evo_toolkit.utils.numba_pool.torch_threads`), one per
``PER_THREAD`` poses or pairs at most; the passes work on fixed blocks of poses and reduce the
blocks in order, so one thread and many give the same values. The kernels themselves live in
:mod:`evo_toolkit.metrics.functional._trajectory_numba`, imported (compiled or loaded from numba's
cache) on first use.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np
import torch

from evo_toolkit.utils.numba_pool import enabled, kernel_module, parallel_region, threads_for

#: poses (or pairs) per thread of the compute-bound passes (the SE(3) check, the pair errors)
PER_THREAD = 16384
#: the same for the passes that read three numbers per pose and do little with them (sums, aligned
#: errors, step lengths). Measured on 2 cores (AMD EPYC, 100k poses, in L3): their second thread made
#: them slower (aligned errors 0.68 ms on one thread, 1.3-2.0 ms on two; the SE(3) check 1.08 -> 0.68 ms)
PER_THREAD_STREAMING = 1 << 20


def _impl() -> ModuleType | None:
    return kernel_module("evo_toolkit.metrics.functional._trajectory_numba")


def available() -> bool:
    """True when numba can be used (importable, and ``EVO_TOOLKIT_NUMBA`` not ``0``)."""
    return enabled() and _impl() is not None


def usable(*tensors: torch.Tensor) -> bool:
    """The kernels apply: CPU float64 tensors and numba available."""
    return all(t.device.type == "cpu" and t.dtype == torch.float64 for t in tensors) and available()


def _np(x: torch.Tensor) -> np.ndarray:
    return x.detach().contiguous().numpy()


def _run(name: str, n: int, *args, per_thread: int | None = None):  # noqa: ANN002, ANN202
    """Call kernel ``name`` (its serial or parallel driver, by the thread count for ``n`` items).

    ``per_thread``: items per thread (default :data:`PER_THREAD_STREAMING`).
    """
    impl = _impl()
    nt = threads_for(n, PER_THREAD_STREAMING if per_thread is None else per_thread)
    with parallel_region(nt) as parallel:
        return getattr(impl, f"{name}_{'parallel' if parallel else 'serial'}")(*args)


def se3_max_error(P: torch.Tensor) -> float:
    """Largest deviation of any ``(N, 4, 4)`` pose from SE(3): last row, ``R^T R - I``, ``det R - 1``.

    ``inf`` when an entry is NaN or infinite; 0 for no poses.
    """
    return float(_run("se3_max_error", P.shape[0], _np(P), per_thread=PER_THREAD))


def pair_errors(
    P: torch.Tensor, Q: torch.Tensor, pairs: torch.Tensor, rotation: bool
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """Translation error, rotation error (rad, ``None`` unless ``rotation``), reference motion per pair."""
    idx = pairs.to(torch.int64).contiguous().numpy()
    trans, rot, ref = _run(
        "pair_errors",
        idx.shape[0],
        _np(P),
        _np(Q),
        idx[:, 0].copy(),
        idx[:, 1].copy(),
        rotation,
        per_thread=PER_THREAD if rotation else None,
    )
    return torch.from_numpy(trans), torch.from_numpy(rot) if rotation else None, torch.from_numpy(ref)


def step_lengths(P: torch.Tensor) -> np.ndarray:
    """``(N - 1,)`` distances between consecutive positions of ``(N, 4, 4)`` poses (m)."""
    return _run("step_lengths", P.shape[0], _np(P))


def position_moments(
    P: torch.Tensor, Q: torch.Tensor, n: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, float]:
    """Means of the first ``n`` positions of ``P`` and ``Q``, their cross-covariance and ``P``'s variance.

    The inputs of :func:`~evo_toolkit.trajectory.align.umeyama_from_moments`: ``(3,)``, ``(3,)``,
    ``(3, 3)`` ``1/n sum (q_i - mq)(p_i - mp)^T`` and ``1/n sum |p_i - mp|^2``, in two passes (the
    means, then the centred products).
    """
    p, q = _np(P), _np(Q)
    sums = _run("position_sums", n, p, q, int(n)).sum(axis=0) / n
    mx, my = sums[:3].copy(), sums[3:].copy()
    prod = _run("centred_products", n, p, q, int(n), mx, my).sum(axis=0) / n
    return (
        torch.from_numpy(mx),
        torch.from_numpy(my),
        torch.from_numpy(prod[:9].reshape(3, 3).copy()),
        float(prod[9]),
    )


def aligned_errors(
    P: torch.Tensor, Q: torch.Tensor, R: torch.Tensor, t: torch.Tensor, s: float
) -> torch.Tensor:
    """``(N,)`` distances ``|s R p_i + t - q_i|`` of the aligned estimate to the reference positions (m)."""
    return torch.from_numpy(_run("aligned_errors", P.shape[0], _np(P), _np(Q), _np(R), _np(t), float(s)))


def path_ids(steps: np.ndarray, delta: float) -> np.ndarray:
    """Ids cut along the path: a new id where the length accumulated since the last one reaches ``delta``."""
    return _impl().path_ids(np.ascontiguousarray(steps, dtype=np.float64), float(delta))
