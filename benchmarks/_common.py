"""Shared helpers of the benchmarks: interleaved best-of timing, machine description, result rows.

Every benchmark times *ours* and its *reference* alternately in one process (this machine is shared
and noisy: alternating exposes both to the same load; the best of the repeats is the least disturbed
run; the garbage collector runs between the timed calls, not inside them) and reports
``ratio = reference time / our time`` (> 1: ours is faster).

Each timed call starts after a short untimed pause (:data:`SETTLE_S`). After a multi-threaded torch
op, torch's OpenMP worker threads keep spinning for a few milliseconds before they sleep; a call timed
right after one would share its cores with them (we measured up to 2x on a 2-core machine for a numba
kernel timed after a torch reference). The pause lets every call start on idle cores, whichever
contender ran before it.
"""

from __future__ import annotations

import gc
import json
import os
import platform
import tempfile
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

SETTLE_S = 0.03
"""Untimed pause before each timed call (s): longer than OpenMP's spin-wait after a parallel region."""


def sync(device: torch.device) -> None:
    """Wait for queued CUDA work (no-op on CPU)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def interleaved_best(
    fns: dict[str, Callable[[], object]],
    repeats: int,
    device: torch.device,
    warmup: int = 1,
    inner: dict[str, int] | None = None,
    cpu: dict[str, float] | None = None,
) -> dict[str, float]:
    """Best wall time (s) of each callable, the callables run in turn ``repeats`` times after ``warmup``.

    ``inner[name]`` times that callable this many times per round (for a fast callable beside a slow
    reference: more samples of the fast one at no extra cost of the slow one). ``cpu``, if given,
    receives the best process CPU time (s, all threads) of each callable: on a loaded machine the
    wall time of a single-threaded run grows with the other jobs, its CPU time much less.
    """
    if cpu is None:
        cpu = {}
    for _ in range(warmup):
        for fn in fns.values():
            fn()
            sync(device)
    best = {name: float("inf") for name in fns}
    cpu.update({name: float("inf") for name in fns})
    for _ in range(repeats):
        for name, fn in fns.items():
            for _ in range((inner or {}).get(name, 1)):
                sync(device)
                gc.collect()  # untimed; then no collection inside the timed call (as timeit does)
                time.sleep(SETTLE_S)  # untimed: the previous call's thread pools go idle (module notes)
                gc.disable()
                try:
                    c0, t0 = time.process_time(), time.perf_counter()
                    fn()
                    sync(device)
                    best[name] = min(best[name], time.perf_counter() - t0)
                    cpu[name] = min(cpu[name], time.process_time() - c0)
                finally:
                    gc.enable()
    return best


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else ``platform.processor()``."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine(device: torch.device) -> dict[str, Any]:
    """Machine, thread count and library versions of this run."""
    try:
        import numba

        numba_version = numba.__version__
    except ImportError:
        numba_version = None
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return {
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "device": str(device),
        "gpu": torch.cuda.get_device_name(device) if device.type == "cuda" else None,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "numba": numba_version,
        "load_average_1min_at_start": load,
    }


def row(
    benchmark: str,
    case: str,
    ours: str,
    reference: str,
    ours_s: float,
    ref_s: float,
    goal: float | None = None,
    note: str = "",
    **extra: Any,
) -> dict[str, Any]:
    """One result: ``ratio = ref_s / ours_s``; ``goal`` is the ratio aimed at (``met`` says if reached)."""
    ratio = ref_s / ours_s if ours_s > 0 else float("inf")
    cpu_o, cpu_r = extra.pop("cpu_ours_s", None), extra.pop("cpu_ref_s", None)
    out = {
        "benchmark": benchmark,
        "case": case,
        "ours": ours,
        "reference": reference,
        "ours_s": ours_s,
        "ref_s": ref_s,
        "ratio": ratio,
        "goal": goal,
        "met": None if goal is None else bool(ratio >= goal),
        "note": note,
        "cpu_ours_s": cpu_o,
        "cpu_ref_s": cpu_r,
        "cpu_ratio": cpu_r / cpu_o if cpu_o and cpu_r else None,
    }
    out.update(extra)
    return out


def print_rows(rows: list[dict[str, Any]]) -> None:
    """Human-readable table of ``rows`` on stdout."""
    for r in rows:
        goal = "" if r["goal"] is None else f" (goal >= {r['goal']:g}x: {'met' if r['met'] else 'NOT met'})"
        print(
            f"{r['benchmark']:<16} {r['case']:<44} ours {r['ours_s'] * 1e3:9.2f} ms  {r['reference']:<24} "
            f"{r['ref_s'] * 1e3:10.2f} ms  ratio {r['ratio']:7.2f}x "
            f"(CPU time {_fmt(r.get('cpu_ratio'))}){goal}  {r['note']}",
            flush=True,
        )


def _fmt(ratio: float | None) -> str:
    return "-" if ratio is None else f"{ratio:.2f}x"


def write_json(path: str, payload: dict[str, Any]) -> None:
    """Write ``payload`` to ``path`` atomically (temporary file, then rename)."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(payload, f, indent=2)
    os.replace(tmp, path)
