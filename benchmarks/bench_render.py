"""Throughput of the procedural renderer: fast path (baked textures) against the reference path.

For each size, one :class:`~evo_toolkit.simulation.sequence.SequenceRenderer` renders the same
``--frames`` consecutive 1 kHz timestamps three ways, in this one process:

* ``reference``: the first implementation (``render(..., reference=True)``: flat ray chunks,
  :meth:`Scene.intersect`, textures evaluated per primitive and ray);
* ``analytic``: the fast ray caster with per-ray textures (``bake_textures=False``);
* ``baked``: the fast path with noise textures from the scene's mip-mapped atlas
  (``bake_textures=True``; what :class:`SequenceRenderer` uses for sequences long enough to pay for
  the one-off bake).

It prints frames/s (best of ``--repeats``), the speed-up over the reference, the one-off atlas bake
time and size, and the image difference baked vs reference (mean / p99 / max abs on [0, 1]).
The renderer cache is off, so every frame is rendered.

Usage::

    python benchmarks/bench_render.py                      # 1 thread, 120x160 and 480x640
    python benchmarks/bench_render.py --threads 4 --json out.json
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from evo_toolkit.simulation.render import _footprint_per_m, render
from evo_toolkit.simulation.sequence import SequenceRenderer, SequenceSpec


def time_mode(r: SequenceRenderer, ts: list[int], repeats: int, **kw: bool) -> tuple[float, torch.Tensor]:
    """Best frames/s over ``repeats`` runs of rendering ``ts``; returns also the last images."""
    best = float("inf")
    imgs = torch.empty(0)
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = [render(r.scene, r.camera, r.pose(t).to(r.device), r.lighting.at(t), **kw) for t in ts]
        best = min(best, time.perf_counter() - t0)
        imgs = torch.stack([o["image"] for o in out])
    return len(ts) / best, imgs


def bench_size(h: int, w: int, frames: int, repeats: int, seed: int, device: str) -> dict[str, float]:
    spec = SequenceSpec("bench", seed, height=h, width=w, duration_s=1.0, speed="fast")
    r = SequenceRenderer(spec, device=device, cache_size=0)
    ts = [int(t) for t in r.render_timestamps_us[200 : 200 + frames]]
    t0 = time.perf_counter()
    atlas = r.scene.texture_atlas(_footprint_per_m(r.camera), r.device)
    bake_s = time.perf_counter() - t0
    fps_ref, img_ref = time_mode(r, ts, repeats, reference=True)
    fps_an, _ = time_mode(r, ts, repeats, bake_textures=False)
    fps_bk, img_bk = time_mode(r, ts, repeats, bake_textures=True)
    err = (img_bk - img_ref).abs().flatten()
    return {
        "height": h,
        "width": w,
        "frames": len(ts),
        "fps_reference": fps_ref,
        "fps_analytic": fps_an,
        "fps_baked": fps_bk,
        "speedup_baked": fps_bk / fps_ref,
        "speedup_analytic": fps_an / fps_ref,
        "bake_s": bake_s,
        "atlas_texels": atlas.num_texels,
        "atlas_mb": atlas.nbytes() / 2**20,
        "diff_mean": float(err.mean()),
        "diff_p99": float(err.quantile(0.99)) if err.numel() <= 16_000_000 else float("nan"),
        "diff_max": float(err.max()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="120x160,480x640", help="comma-separated HxW")
    ap.add_argument("--frames", default="20,3", help="frames per size (comma-separated, or one for all)")
    ap.add_argument("--repeats", type=int, default=2, help="best of N timed runs")
    ap.add_argument("--seed", type=int, default=3, help="sequence seed")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    frames = [int(f) for f in args.frames.split(",")]
    frames = frames * len(sizes) if len(frames) == 1 else frames
    results = []
    print(f"threads={torch.get_num_threads()} device={args.device} seed={args.seed}")
    hdr = "size       ref fps  analytic fps  baked fps  speed-up  bake s  atlas MB  diff mean / p99 / max"
    print(hdr)
    for (h, w), n in zip(sizes, frames):
        res = bench_size(h, w, n, args.repeats, args.seed, args.device)
        results.append(res)
        print(
            f"{h}x{w:<6} {res['fps_reference']:8.2f} {res['fps_analytic']:13.2f} {res['fps_baked']:10.2f}"
            f" {res['speedup_baked']:8.1f}x {res['bake_s']:7.2f} {res['atlas_mb']:9.1f}"
            f"  {res['diff_mean']:.4f} / {res['diff_p99']:.4f} / {res['diff_max']:.3f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"threads": args.threads, "device": args.device, "results": results}, f, indent=2)


if __name__ == "__main__":
    main()
