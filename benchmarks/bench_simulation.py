"""Throughput of the event simulator against the straightforward per-pixel Python reference.

Input: a smooth texture translating at ``--speed`` px per frame, 8-bit frames at ``--rate-hz``
(1 kHz by default, the thesis' sampling rate). For each size the vectorised simulator
(``evo_toolkit.simulation.esim.simulate``) runs on the full frames on ``--device``; the per-pixel Python
reference (``simulate_reference``) runs on a small crop on the CPU (it is far too slow for full
frames) and its time is **scaled by the pixel count** to the full size. Both runs happen in this one
process; the ratio is printed. The crop run also checks that both give identical events.

Usage::

    python benchmarks/bench_simulation.py                       # CPU, 240x320 and 480x640
    python benchmarks/bench_simulation.py --device cuda --frames 200
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np
import torch

from evo_toolkit.simulation.esim import log_intensity, simulate, simulate_reference


def moving_texture(n: int, h: int, w: int, speed_px: float, seed: int = 0) -> torch.Tensor:
    """``(n, h, w)`` uint8 frames of a multi-frequency texture moving diagonally (CPU)."""
    g = torch.Generator().manual_seed(seed)
    freqs = torch.rand(6, 2, generator=g, dtype=torch.float64) * 0.3 + 0.02
    phases = torch.rand(6, generator=g, dtype=torch.float64) * 6.28
    yy, xx = torch.meshgrid(
        torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij"
    )
    out = torch.empty((n, h, w), dtype=torch.uint8)
    for i in range(n):
        u, v = xx + speed_px * i, yy + 0.5 * speed_px * i
        val = sum(torch.sin(f[0] * u + f[1] * v + p) for f, p in zip(freqs, phases))
        out[i] = (127.5 + 120.0 * val / 6.0).round().clamp(0, 255).to(torch.uint8)
    return out


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def bench_ours(
    frames: torch.Tensor, ts: np.ndarray, device: torch.device, repeats: int, **kw
) -> tuple[float, int]:
    frames = frames.to(device)
    simulate(frames[:3], ts[:3], **kw)  # warm-up (allocator, kernels)
    sync(device)
    best = float("inf")
    n_ev = 0
    for _ in range(repeats):
        t = time.perf_counter()
        ev = simulate(frames, ts, **kw)
        sync(device)
        best = min(best, time.perf_counter() - t)
        n_ev = len(ev)
    return best, n_ev


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N")
    ap.add_argument("--sizes", default="240x320,480x640", help="comma-separated HxW")
    ap.add_argument("--frames", type=int, default=40, help="frames per run (ours)")
    ap.add_argument("--rate-hz", type=float, default=1000.0, help="frame rate of the input")
    ap.add_argument("--speed", type=float, default=0.5, help="texture speed in px per frame")
    ap.add_argument("--cp", type=float, default=0.2)
    ap.add_argument("--cn", type=float, default=0.2)
    ap.add_argument("--refractory-us", type=int, default=0)
    ap.add_argument("--crop", default="24x32", help="HxW crop for the per-pixel Python reference")
    ap.add_argument("--ref-frames", type=int, default=20, help="frames for the reference run")
    ap.add_argument("--repeats", type=int, default=3, help="best of N timed runs (ours)")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch CPU threads (default 1, like the reference; 0: leave torch's default)",
    )
    ap.add_argument("--json", default=None, help="also write the result rows to this JSON file")
    args = ap.parse_args()
    rows = []
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    kw = dict(cp=args.cp, cn=args.cn, refractory_us=args.refractory_us)
    ch, cw = (int(v) for v in args.crop.lower().split("x"))
    desc = (
        torch.cuda.get_device_name(device)
        if device.type == "cuda"
        else f"CPU, {torch.get_num_threads()} threads"
    )
    print(f"device: {device} ({desc}); torch {torch.__version__}")
    print(
        f"input: moving texture, {args.speed} px/frame, {args.rate_hz:g} Hz, cp={args.cp} cn={args.cn} "
        f"refractory={args.refractory_us} us"
    )
    print(f"{'size':>9} {'impl':<44} {'frames/s':>10} {'Mev/s':>8} {'ev/frame':>9}")
    for size in args.sizes.split(","):
        h, w = (int(v) for v in size.lower().split("x"))
        n = args.frames
        ts = (np.arange(n) * round(1e6 / args.rate_hz)).astype(np.int64)
        frames = moving_texture(n, h, w, args.speed)
        t_ours, n_ours = bench_ours(frames, ts, device, args.repeats, **kw)
        fps_ours = (n - 1) / t_ours
        print(
            f"{size:>9} {'ours (vectorised, ' + str(device) + ')':<44} {fps_ours:>10.1f} "
            f"{n_ours / t_ours / 1e6:>8.3f} {n_ours / (n - 1):>9.0f}"
        )

        nr = min(args.ref_frames, n)
        crop = frames[:nr, :ch, :cw]
        logs = log_intensity(crop).numpy()
        t = time.perf_counter()
        ref = simulate_reference(logs, ts[:nr], args.cp, args.cn, args.refractory_us)
        t_ref_crop = time.perf_counter() - t
        ours_crop = simulate(crop, ts[:nr], **kw).to_numpy()
        same = all(np.array_equal(ours_crop[k].astype(np.int64), ref[k]) for k in "xytp")
        scale = (h * w) / (ch * cw)
        t_ref_full_per_frame = t_ref_crop / (nr - 1) * scale
        fps_ref = 1.0 / t_ref_full_per_frame
        ev_per_frame_ref = len(ref["t"]) / (nr - 1) * scale
        label = f"per-pixel Python ref ({ch}x{cw} crop, x{scale:.0f} scaled)"
        print(
            f"{size:>9} {label:<44} {fps_ref:>10.3f} {ev_per_frame_ref * fps_ref / 1e6:>8.4f} "
            f"{ev_per_frame_ref:>9.0f}"
        )
        print(
            f"{size:>9} ratio ours/ref (frames/s): {fps_ours / fps_ref:,.0f}x; crop events identical: {same}"
        )
        rows.append(
            {
                "benchmark": "simulation",
                "case": f"ESIM {size}, {n} frames",
                "ours": f"vectorised ({device})",
                "reference": "per-pixel Python (crop, scaled)",
                "ours_s": 1.0 / fps_ours,
                "ref_s": 1.0 / fps_ref,
                "ratio": fps_ours / fps_ref,
                "goal": None,
                "met": None,
                "note": f"s per frame; crop events identical: {same}",
            }
        )
    if args.json:
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(args.json)), suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump({"rows": rows}, f, indent=2)
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
