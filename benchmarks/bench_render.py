"""Throughput of the procedural renderer: fast path (baked textures) against the reference path.

For each size, one :class:`~evo_toolkit.simulation.sequence.SequenceRenderer` renders the same
``--frames`` consecutive 1 kHz timestamps three ways, in this one process:

* ``reference``: the first implementation (``render(..., reference=True)``: flat ray chunks,
  :meth:`Scene.intersect`, textures evaluated per primitive and ray);
* ``analytic``: the fast ray caster with per-ray textures (``bake_textures=False``);
* ``baked``: the fast path with noise textures from the scene's mip-mapped atlas
  (``bake_textures=True``; what :class:`SequenceRenderer` uses for sequences long enough to pay for
  the one-off bake).

It prints frames/s (best of ``--repeats`` runs, the three modes interleaved so that load changes
on a shared machine hit all of them), the speed-up over the reference, the one-off atlas bake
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


def time_once(r: SequenceRenderer, ts: list[int], **kw: bool) -> tuple[float, torch.Tensor]:
    """Seconds to render ``ts`` once (renderer cache off), and the images."""
    t0 = time.perf_counter()
    out = [render(r.scene, r.camera, r.pose(t).to(r.device), r.lighting.at(t), **kw)["image"] for t in ts]
    return time.perf_counter() - t0, torch.stack(out)


def bench_size(h: int, w: int, frames: int, repeats: int, seed: int, device: str) -> dict[str, float]:
    spec = SequenceSpec("bench", seed, height=h, width=w, duration_s=1.0, speed="fast")
    r = SequenceRenderer(spec, device=device, cache_size=0)
    ts = [int(t) for t in r.render_timestamps_us[200 : 200 + frames]]
    t0 = time.perf_counter()
    atlas = r.scene.texture_atlas(_footprint_per_m(r.camera), r.device)
    bake_s = time.perf_counter() - t0
    modes = {"reference": {"reference": True}, "analytic": {}, "baked": {"bake_textures": True}}
    best = dict.fromkeys(modes, float("inf"))
    images: dict[str, torch.Tensor] = {}
    for _ in range(repeats):  # interleaved, so that load changes on a shared machine hit all modes
        for name, kw in modes.items():
            dt, images[name] = time_once(r, ts, **kw)
            best[name] = min(best[name], dt)
    fps = {name: len(ts) / best[name] for name in modes}
    err = (images["baked"] - images["reference"]).abs().flatten()
    return {
        "height": h,
        "width": w,
        "frames": len(ts),
        "fps_reference": fps["reference"],
        "fps_analytic": fps["analytic"],
        "fps_baked": fps["baked"],
        "speedup_baked": fps["baked"] / fps["reference"],
        "speedup_analytic": fps["analytic"] / fps["reference"],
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
    ap.add_argument("--repeats", type=int, default=3, help="best of N interleaved timed runs")
    ap.add_argument("--seeds", default="3,11", help="comma-separated sequence seeds (one scene each)")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    frames = [int(f) for f in args.frames.split(",")]
    frames = frames * len(sizes) if len(frames) == 1 else frames
    results = []
    print(f"threads={torch.get_num_threads()} device={args.device}")
    print("seed size       ref fps  analytic fps  baked fps  speed-up  bake s  atlas MB  diff mean/p99/max")
    for seed in (int(v) for v in args.seeds.split(",")):
        for (h, w), n in zip(sizes, frames):
            res = {"seed": seed, **bench_size(h, w, n, args.repeats, seed, args.device)}
            results.append(res)
            _print_row(res)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"threads": args.threads, "device": args.device, "results": results}, f, indent=2)


def _print_row(res: dict[str, float]) -> None:
    h, w = int(res["height"]), int(res["width"])
    print(
        f"{int(res['seed']):<4} {h}x{w:<6} {res['fps_reference']:8.2f} {res['fps_analytic']:13.2f}"
        f" {res['fps_baked']:10.2f}"
        f" {res['speedup_baked']:8.1f}x {res['bake_s']:7.2f} {res['atlas_mb']:9.1f}"
        f"  {res['diff_mean']:.4f} / {res['diff_p99']:.4f} / {res['diff_max']:.3f}"
    )


if __name__ == "__main__":
    main()
