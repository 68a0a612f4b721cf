"""Event representations: ours against straightforward torch probes and today's torch path, one run.

Cases (DSEC-size grids, 15 x 480 x 640, random sorted events in a 100 ms window):

* ``voxel int``: integer pixels, normalised. References: a **two-pass ``index_add_`` probe** (one
  ``index_add_`` per temporal corner, no normalisation: the least a torch user would write; goal
  >= 4x), our **torch path** (the reference implementation of the kernel, also the CUDA path) and
  **E-RAFT's construction** (8 masked ``put_`` passes + normalisation, written from its semantics).
* ``voxel rect``: rectified (float) pixels, trilinear, normalised. References: an **eight-pass
  ``index_add_`` probe** (goal >= 8x), the torch path and E-RAFT's construction.
* thread scaling of ours (1 and 2 threads, or ``--threads``, timed alternately), mvsec mode, a batched
  CSR call (``--windows`` windows), histograms and time surfaces against the torch path.

On CPU "ours" is the numba kernel; on CUDA it is the torch path (then the torch-path rows read ~1x).
Every case checks that ours equals the torch path (``max|diff|``, 0 = bit for bit).

    python benchmarks/bench_representations.py [--events 1000000] [--repeats 5] [--device cpu]
"""

from __future__ import annotations

import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import interleaved_best, machine, print_rows, row, write_json  # noqa: E402

from evo_toolkit.events import Events  # noqa: E402
from evo_toolkit.representations import (  # noqa: E402
    events_to_histogram,
    events_to_time_surface,
    events_to_voxel_grid,
    events_to_voxel_grid_batch,
)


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
    return Events.from_torch(x, y, t, p, height, width).to(device)


def _t_norm(ev: Events, num_bins: int) -> torch.Tensor:
    span = max(int(ev.t[-1] - ev.t[0]), 1)
    return (ev.t - ev.t[0]).to(torch.float32) / span * (num_bins - 1)


def probe_two_pass(ev: Events, num_bins: int) -> torch.Tensor:
    """Integer pixels: one ``index_add_`` per temporal corner, no normalisation."""
    c, h, w = num_bins, ev.height, ev.width
    grid = torch.zeros(c * h * w, dtype=torch.float32, device=ev.device)
    tn = _t_norm(ev, c)
    t0 = tn.long()
    pix = ev.y.long() * w + ev.x.long()
    val = ev.p.to(torch.float32)
    for k in (0, 1):
        tb = t0 + k
        wt = torch.where(tb < c, val * (1 - (tb - tn).abs()), torch.zeros((), device=ev.device))
        grid.index_add_(0, tb.clamp(max=c - 1) * (h * w) + pix, wt)
    return grid.view(c, h, w)


def probe_eight_pass(ev: Events, num_bins: int) -> torch.Tensor:
    """Rectified pixels: one ``index_add_`` per trilinear corner, no normalisation."""
    c, h, w = num_bins, ev.height, ev.width
    grid = torch.zeros(c * h * w, dtype=torch.float32, device=ev.device)
    tn = _t_norm(ev, c)
    x, y = ev.x, ev.y
    x0, y0, t0 = x.trunc(), y.trunc(), tn.trunc()
    val = ev.p.to(torch.float32)
    zero = torch.zeros((), device=ev.device)
    for dx in (0, 1):
        xl = x0 + dx
        wx = 1 - (xl - x).abs()
        for dy in (0, 1):
            yl = y0 + dy
            wxy = val * wx * (1 - (yl - y).abs())
            for dt in (0, 1):
                tl = t0 + dt
                ok = (xl >= 0) & (xl < w) & (yl >= 0) & (yl < h) & (tl < c)
                wt = torch.where(ok, wxy * (1 - (tl - tn).abs()), zero)
                idx = tl.clamp(max=c - 1) * (h * w) + yl.clamp(0, h - 1) * w + xl.clamp(0, w - 1)
                grid.index_add_(0, idx.long(), wt)
    return grid.view(c, h, w)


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


def _diff(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.float() - b.float()).abs().max()) if a.numel() else 0.0


def _torch_path(fn, *args, **kwargs):  # noqa: ANN001, ANN202
    """``fn`` with the numba kernels switched off (``EVO_TOOLKIT_NUMBA=0``): today's torch path."""
    old = os.environ.get("EVO_TOOLKIT_NUMBA")
    os.environ["EVO_TOOLKIT_NUMBA"] = "0"
    try:
        return fn(*args, **kwargs)
    finally:
        if old is None:
            del os.environ["EVO_TOOLKIT_NUMBA"]
        else:
            os.environ["EVO_TOOLKIT_NUMBA"] = old


def _voxel_case(ev: Events, c: int, rect: bool, mev: str, repeats: int, device: torch.device) -> list[dict]:
    def ours() -> torch.Tensor:
        return events_to_voxel_grid(ev, num_bins=c)

    def today() -> torch.Tensor:
        return _torch_path(events_to_voxel_grid, ev, num_bins=c)

    probe = probe_eight_pass if rect else probe_two_pass
    cpu: dict[str, float] = {}
    best = interleaved_best(
        {
            "ours": ours,
            "probe": lambda: probe(ev, c),
            "torch": today,
            "eraft": lambda: eraft_reference(ev, c),
        },
        repeats,
        device,
        cpu=cpu,
    )
    same = _diff(ours(), today())
    case = f"voxel {'rect trilinear' if rect else 'int'} {mev} {c}x{ev.height}x{ev.width} norm"
    note = f"ours {ev.t.numel() / best['ours'] / 1e6:.1f} Mev/s; max|diff| vs torch path {same:.1e}"
    probe_name = "eight-pass index_add_" if rect else "two-pass index_add_"
    mev_s = ev.t.numel() / best["ours"] / 1e6
    return [
        row(
            "representations",
            case,
            "ours",
            probe_name,
            best["ours"],
            best["probe"],
            goal=8.0 if rect else 4.0,
            note=note + " (probe: no normalisation)",
            mev_per_s=mev_s,
            cpu_ours_s=cpu["ours"],
            cpu_ref_s=cpu["probe"],
        ),
        row(
            "representations",
            case,
            "ours",
            "torch path (today)",
            best["ours"],
            best["torch"],
            note=note,
            cpu_ours_s=cpu["ours"],
            cpu_ref_s=cpu["torch"],
        ),
        row(
            "representations",
            case,
            "ours",
            "E-RAFT 8x put_",
            best["ours"],
            best["eraft"],
            note=f"max|diff| vs E-RAFT {_diff(ours(), eraft_reference(ev, c)):.1e}",
            cpu_ours_s=cpu["ours"],
            cpu_ref_s=cpu["eraft"],
        ),
    ]


def _pair(name: str, case: str, fn, repeats: int, device: torch.device, *args, **kwargs) -> dict:  # noqa: ANN001
    """Row of ``fn(*args)`` (ours) against the same call on the torch path, with the max difference."""
    cpu: dict[str, float] = {}
    best = interleaved_best(
        {"ours": lambda: fn(*args, **kwargs), "torch": lambda: _torch_path(fn, *args, **kwargs)},
        repeats,
        device,
        cpu=cpu,
    )
    d = _diff(fn(*args, **kwargs), _torch_path(fn, *args, **kwargs))
    return row(
        name,
        case,
        "ours",
        "torch path (today)",
        best["ours"],
        best["torch"],
        note=f"max|diff| {d:.1e}",
        cpu_ours_s=cpu["ours"],
        cpu_ref_s=cpu["torch"],
    )


def run(device: torch.device, events: int, repeats: int, windows: int, threads: list[int]) -> list[dict]:
    """All cases; returns result rows (see ``_common.row``)."""
    rows: list[dict] = []
    c, h, w = 15, 480, 640
    base_threads = torch.get_num_threads()
    mev = f"{events / 1e6:g}M ev"
    for rect in (False, True):
        kind = "rect" if rect else "int"
        ev = random_events(events, h, w, seed=events + rect, device=device, rectified=rect)
        rows += _voxel_case(ev, c, rect, mev, repeats, device)
        if device.type == "cpu":
            def at(nt: int, e: Events = ev):  # noqa: ANN202
                def call() -> torch.Tensor:
                    torch.set_num_threads(nt)  # the thread counts alternate like ours and a reference
                    return events_to_voxel_grid(e, c)

                return call

            best = interleaved_best({str(nt): at(nt) for nt in threads}, repeats, device)
            times = {nt: best[str(nt)] for nt in threads}
            torch.set_num_threads(base_threads)
            t1 = times[threads[0]]
            for nt in threads[1:]:
                rows.append(
                    row(
                        "representations",
                        f"voxel {kind} {mev} threads {threads[0]} -> {nt}",
                        f"ours {nt} threads",
                        f"ours {threads[0]} thread(s)",
                        times[nt],
                        t1,
                        note=f"{events / times[nt] / 1e6:.1f} vs {events / t1 / 1e6:.1f} Mev/s",
                    )
                )
        if not rect:
            rows.append(
                _pair(
                    "representations",
                    f"voxel int mvsec {mev}",
                    events_to_voxel_grid,
                    repeats,
                    device,
                    ev,
                    c,
                    mode="mvsec",
                )
            )
            off = torch.linspace(0, events, windows + 1).round().to(torch.int64).to(device)
            rows.append(
                _pair(
                    "representations",
                    f"voxel int CSR batch {windows} windows, {mev} in all",
                    events_to_voxel_grid_batch,
                    repeats,
                    device,
                    ev,
                    off,
                    c,
                )
            )
        rows.append(
            _pair(
                "representations", f"histogram {kind} {mev} 480x640", events_to_histogram, repeats, device, ev
            )
        )
        rows.append(
            _pair(
                "representations",
                f"time surface {kind} {mev} 480x640",
                events_to_time_surface,
                repeats,
                device,
                ev,
            )
        )
        del ev
    return rows


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--events", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=5, help="interleaved best-of repeats")
    ap.add_argument("--device", default="cpu", help="cpu | cuda")
    ap.add_argument("--windows", type=int, default=10, help="windows of the batched CSR case")
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts for the scaling rows")
    ap.add_argument("--json", default=None, help="write the results to this JSON file")
    args = ap.parse_args(argv)
    device = torch.device(args.device)
    info = machine(device)
    rows = run(device, args.events, args.repeats, args.windows, [int(v) for v in args.threads.split(",")])
    print_rows(rows)
    result = {"machine": info, "rows": rows}
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
