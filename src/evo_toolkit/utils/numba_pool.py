"""numba's parallel regions for the toolkit's CPU kernels: thread count, one lock, threading layer, forks.

Every numba kernel (voxel grids, histograms, the correlation lookup) enters its parallel region through
:func:`parallel_region`, so they share these rules:

* **Threads**: the caller passes the count (torch's intra-op count, see :func:`torch_threads`); one thread
  runs the serial compilation and starts no pool (safe in forked data-loader workers, which torch runs
  with one thread).
* **One region at a time**: numba's thread count is per calling thread, and its workqueue layer must
  not be entered by two threads at once.
* **Threading layer**: :func:`prefer_openmp` puts numba's OpenMP layer first where it loads (GNU libgomp
  on Linux). Measured on a 2-core machine: a voxel grid just after a torch op took 7.5-9 ms with it and
  13-18 ms with numba's workqueue, whose sleeping workers come back slowly after torch's threads ran.
  ``NUMBA_THREADING_LAYER`` / ``NUMBA_THREADING_LAYER_PRIORITY`` set by the user win.
* **Forks**: GNU OpenMP's pool does not survive ``fork`` (numba terminates a child that enters it). A
  child forked after the pool started runs the serial compilations, which compute the same values; a
  child started with ``spawn`` or ``forkserver`` is a fresh process with its own pool.

numba itself is imported only by the functions that need it.
"""

from __future__ import annotations

import importlib
import os
import threading
import types
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import ModuleType
from typing import Any

import torch

__all__ = [
    "enabled",
    "kernel_module",
    "parallel_region",
    "prefer_openmp",
    "serial_and_parallel",
    "threads_for",
    "torch_threads",
]

_STATE: dict[str, Any] = {}
_LOCK = threading.Lock()
_MODULES: dict[str, ModuleType | None] = {}
_IMPORT_LOCK = threading.Lock()


def _after_fork_in_child() -> None:
    """In a child forked after the OpenMP pool started: serial kernels only, and a fresh lock."""
    global _LOCK
    _LOCK = threading.Lock()  # a parent thread may have held it at the fork; the child has no such thread
    if _STATE.pop("pool_layer", None) == "omp":
        _STATE["serial_only"] = True


if hasattr(os, "register_at_fork"):  # POSIX
    os.register_at_fork(after_in_child=_after_fork_in_child)


def enabled() -> bool:
    """False when ``EVO_TOOLKIT_NUMBA`` is 0 / false / no / off: every kernel then takes its torch path."""
    return os.environ.get("EVO_TOOLKIT_NUMBA", "1").strip().lower() not in ("0", "false", "no", "off")


def kernel_module(name: str) -> ModuleType | None:
    """Import the numba kernel module ``name`` on first use (once per process); ``None`` without numba.

    The import compiles or loads the cached kernels, so it happens on the first CPU call, not when the
    toolkit is imported. ``EVO_TOOLKIT_NUMBA`` is the caller's to check (:func:`enabled`).
    """
    if name not in _MODULES:
        with _IMPORT_LOCK:
            if name not in _MODULES:
                try:
                    _MODULES[name] = importlib.import_module(name)
                except ImportError:
                    _MODULES[name] = None
    return _MODULES[name]


def prefer_openmp() -> None:
    """Put numba's OpenMP threading layer first (then TBB, then workqueue) unless the user chose one.

    Call before numba's pool starts (the kernel modules do at import); later calls change nothing.
    """
    if {"NUMBA_THREADING_LAYER", "NUMBA_THREADING_LAYER_PRIORITY"} & set(os.environ):
        return
    import numba

    numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]


def torch_threads() -> int:
    """The intra-op thread count of torch (``torch.set_num_threads``), at least 1."""
    return max(1, int(torch.get_num_threads()))


def max_threads() -> int:
    """The largest thread count numba's pool offers (``NUMBA_NUM_THREADS``)."""
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def threads_for(items: int, per_thread: int) -> int:
    """Threads for ``items`` units of work: torch's count, at most the pool's size and one per ``per_thread``.

    At least 1; the kernels' modules pass their own ``per_thread`` (below it a parallel region costs more
    than it saves).
    """
    return max(1, min(torch_threads(), max_threads(), int(items) // max(1, int(per_thread))))


@contextmanager
def parallel_region(nt: int) -> Iterator[bool]:
    """Enter numba's pool with ``nt`` threads; yields whether to run the parallel compilation.

    Yields ``False`` (no lock, no pool) for one thread and in a child forked after the OpenMP pool started.
    """
    if nt <= 1 or _STATE.get("serial_only", False):
        yield False
        return
    import numba

    with _LOCK:
        numba.set_num_threads(max(1, min(int(nt), max_threads())))  # starts numba's pool on first use
        if "pool_layer" not in _STATE:
            _STATE["pool_layer"] = str(numba.threading_layer())
        yield True


def serial_and_parallel(fn: Callable, name: str) -> tuple[Callable, Callable]:
    """Compile ``fn`` twice: ``<name>_serial`` (its ``prange`` runs as ``range``) and ``<name>_parallel``.

    Each compiles its own copy of the Python function under its own name, so each keeps its own
    on-disk cache (``cache=True``).
    """
    from numba import njit

    out = []
    for parallel in (False, True):
        label = f"{name}_{'parallel' if parallel else 'serial'}"
        copy = types.FunctionType(fn.__code__, fn.__globals__, label, fn.__defaults__, fn.__closure__)
        copy.__qualname__, copy.__doc__, copy.__module__ = label, fn.__doc__, fn.__module__
        out.append(njit(cache=True, nogil=True, error_model="numpy", parallel=parallel)(copy))
    return out[0], out[1]
