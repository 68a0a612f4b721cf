"""Voxel-grid throughput: evo_toolkit vs a straightforward E-RAFT-semantics reference, same run.

Builds DSEC-style voxel grids (trilinear, normalised, ``--bins`` x ``--height`` x ``--width``) from
random sorted events with rectified (float) coordinates, and reports events/s for

* ``ours``: :func:`evo_toolkit.representations.events_to_voxel_grid`;
* ``eraft_ref``: E-RAFT's published semantics (``utils/dsec_utils.py VoxelGrid.convert``): eight
  masked corner passes, each accumulated with ``put_(index[mask], weights[mask], accumulate=True)``
  (E-RAFT calls ``put_``, which is ``index_put_`` on the flattened grid), written here from the spec.
  It is already vectorised over events, so the ratio measures the layout and op count, not
  "python vs torch";
* ``python_loop``: a per-event python loop, timed on a subsample of ``--loop-events`` events and
  **extrapolated** to the full count (clearly labelled).

Usage::

    python benchmarks/bench_representations.py --events 1000000 10000000 --repeats 3 --device cpu
    python benchmarks/bench_representations.py --json results.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable

import torch

from evo_toolkit.events import Events
from evo_toolkit.representations import events_to_voxel_grid


def random_events(
    n: int, height: int, width: int, seed: int, device: torch.device, rectified: bool
) -> Events:
    """``n`` sorted events in a 100 ms window; rectified coordinates uniform in ``[-0.5, W - 0.5)``."""
    gen = torch.Generator().manual_seed(seed)
    t = torch.sort(torch.randint(0, 100_000, (n,), generator=gen)).values
    p = (torch.randint(0, 2, (n,), generator=gen, dtype=torch.int8) * 2 - 1).to(torch.int8)
    if rectified:
        x = torch.rand(n, generator=gen) * width - 0.5
        y = torch.rand(n, generator=gen) * height - 0.5
    else:
        x = torch.randint(0, width, (n,), generator=gen, dtype=torch.int16)
        y = torch.randint(0, height, (n,), generator=gen, dtype=torch.int16)
    ev = Events.from_torch(x, y, t, p, height, width)
    return ev.to(device)


def eraft_reference(ev: Events, num_bins: int) -> torch.Tensor:
    """E-RAFT DSEC semantics: float32 time normalisation, 8 masked corner passes with accumulate-put."""
    c, h, w = num_bins, ev.height, ev.width
    grid = torch.zeros(c * h * w, dtype=torch.float32, device=ev.device)
    x, y = ev.x.to(torch.float32), ev.y.to(torch.float32)
    tt = (ev.t - ev.t[0]).to(torch.float32)
    tt = tt / tt[-1]
    t_norm = (c - 1) * (tt - tt[0]) / (tt[-1] - tt[0])
    x0, y0, t0 = x.int(), y.int(), t_norm.int()
    value = ev.p.to(torch.float32)
    for xlim in (x0, x0 + 1):
        for ylim in (y0, y0 + 1):
            for tlim in (t0, t0 + 1):
                mask = (xlim < w) & (xlim >= 0) & (ylim < h) & (ylim >= 0) & (tlim >= 0) & (tlim < c)
                wgt = value * (1 - (xlim - x).abs()) * (1 - (ylim - y).abs()) * (1 - (tlim - t_norm).abs())
                index = h * w * tlim.long() + w * ylim.long() + xlim.long()
                grid.put_(index[mask], wgt[mask], accumulate=True)
    grid = grid.view(c, h, w)
    nz = torch.nonzero(grid, as_tuple=True)
    if nz[0].numel() > 0:
        mean, std = grid[nz].mean(), grid[nz].std()
        grid[nz] = (grid[nz] - mean) / std if std > 0 else grid[nz] - mean
    return grid


def python_loop(ev: Events, num_bins: int) -> list[float]:
    """Per-event python loop (un-normalised splat only; the normalisation is not timed here)."""
    c, h, w = num_bins, ev.height, ev.width
    grid = [0.0] * (c * h * w)
    xs, ys, ts, ps = ev.x.tolist(), ev.y.tolist(), ev.t.tolist(), ev.p.tolist()
    t_first, span = ts[0], (ts[-1] - ts[0]) or 1
    for xe, ye, te, pe in zip(xs, ys, ts, ps):
        tn = (c - 1) * (te - t_first) / span
        x0, y0, t0 = math.trunc(xe), math.trunc(ye), math.trunc(tn)
        for xl in (x0, x0 + 1):
            wx = pe * (1 - abs(xl - xe))
            for yl in (y0, y0 + 1):
                wxy = wx * (1 - abs(yl - ye))
                for tl in (t0, t0 + 1):
                    if 0 <= xl < w and 0 <= yl < h and 0 <= tl < c:
                        grid[tl * h * w + yl * w + xl] += wxy * (1 - abs(tl - tn))
    return grid


def timeit(fn: Callable[[], object], repeats: int, device: torch.device) -> tuple[float, float]:
    """Median wall time and median process CPU time (s) over ``repeats`` runs after one warm-up run.

    The CPU time (all threads of this process) is less sensitive to other jobs sharing the machine.
    """
    def sync() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    fn()
    sync()
    wall, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        sync()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--events", type=int, nargs="+", default=[1_000_000, 10_000_000])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--bins", type=int, default=15)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--coords", choices=["rectified", "integer"], default="rectified")
    ap.add_argument("--loop-events", type=int, default=20_000, help="subsample size of the python loop")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    ap.add_argument("--json", default=None, help="write the results to this JSON file")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    rows = []
    for n in args.events:
        rectified = args.coords == "rectified"
        ev = random_events(n, args.height, args.width, seed=n, device=device, rectified=rectified)
        ours_out = events_to_voxel_grid(ev, num_bins=args.bins)
        ref_out = eraft_reference(ev, args.bins)
        max_diff = float((ours_out - ref_out).abs().max())
        del ours_out, ref_out
        t_ours, c_ours = timeit(lambda ev=ev: events_to_voxel_grid(ev, num_bins=args.bins),
                                args.repeats, device)
        t_ref, c_ref = timeit(lambda ev=ev: eraft_reference(ev, args.bins), args.repeats, device)
        sub = ev[: min(n, args.loop_events)].to("cpu")
        t0 = time.perf_counter()
        python_loop(sub, args.bins)
        t_loop_sub = time.perf_counter() - t0
        loop_eps = len(sub) / t_loop_sub
        rows.append({
            "events": n, "ours_s": t_ours, "eraft_ref_s": t_ref,
            "ours_events_per_s": n / t_ours, "eraft_ref_events_per_s": n / t_ref,
            "speedup_vs_eraft_ref": t_ref / t_ours,
            "ours_cpu_s": c_ours, "eraft_ref_cpu_s": c_ref, "cpu_time_ratio_vs_eraft_ref": c_ref / c_ours,
            "python_loop_events_per_s_on_subsample": loop_eps, "python_loop_subsample": len(sub),
            "python_loop_s_extrapolated": n / loop_eps,
            "speedup_vs_python_loop_extrapolated": (n / loop_eps) / t_ours,
            "max_abs_diff_vs_eraft_ref": max_diff,
        })
        del ev
    result = {
        "benchmark": "voxel grid (E-RAFT DSEC construction, normalised)",
        "grid": [args.bins, args.height, args.width], "coords": args.coords, "device": str(device),
        "torch": torch.__version__, "threads": torch.get_num_threads(),
        "cpu": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
        "gpu": torch.cuda.get_device_name(device) if device.type == "cuda" else None,
        "repeats": args.repeats, "rows": rows,
    }
    head = (f"{'events':>10} | {'ours ev/s':>11} | {'E-RAFT ref ev/s':>15} | {'ratio':>6} | "
            f"{'cpu-time ratio':>14} | {'py loop ev/s*':>13} | {'ratio*':>7} | {'max|diff|':>9}")
    print(f"voxel grid {args.bins}x{args.height}x{args.width}, {args.coords} coords, device={device}, "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads, median of {args.repeats}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['events']:>10} | {r['ours_events_per_s']:>11.3g} | {r['eraft_ref_events_per_s']:>15.3g} | "
              f"{r['speedup_vs_eraft_ref']:>5.2f}x | {r['cpu_time_ratio_vs_eraft_ref']:>13.2f}x | "
              f"{r['python_loop_events_per_s_on_subsample']:>13.3g} | "
              f"{r['speedup_vs_python_loop_extrapolated']:>6.0f}x | {r['max_abs_diff_vs_eraft_ref']:>9.2e}")
    print(f"* python loop timed on the first {args.loop_events} events only and extrapolated linearly to the "
          "full count (splat only, no normalisation)")
    print("max|diff|: ours vs the reference after normalisation; a cell whose contributions cancel to "
          "exactly 0 in one summation order and not in the other shows up as |mean/std|")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average (1 min) at the end: {load:.2f} on {os.cpu_count()} cores")
    result["load_average_1min"] = load
    if args.json:
        d = os.path.dirname(os.path.abspath(args.json))
        fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump(result, f, indent=2)
        os.replace(tmp, args.json)
    return result


if __name__ == "__main__":
    main()
