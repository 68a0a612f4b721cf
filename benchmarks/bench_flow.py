"""E-RAFT inference throughput (pairs/s) of candidate execution paths vs a straightforward reference.

Reference (stated honestly): the authors' formulation run as is, float32 with the ``grid_sample``
correlation lookup. Candidates use the *same* model and weights and change one thing each:

* ``gather``: our gather-based correlation lookup (``corr_impl="gather"``); isolates the lookup.
* ``amp``: ``mixed_precision=True`` (autocast: bfloat16 on CPU, float16 on CUDA) with the reference lookup.

For each preset, size and candidate it prints pairs/s of both, the ratio candidate/reference (>1 =
candidate faster) and the maximum absolute difference of the final flows as a correctness check.

    python benchmarks/bench_flow.py                       # CPU, 240x320 and 480x640, both presets
    python benchmarks/bench_flow.py --device cuda --json out.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

from evo_toolkit.flow import ERAFT


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time(model: ERAFT, v0: torch.Tensor, v1: torch.Tensor, iters: int, repeats: int, warmup: int):
    device = v0.device
    with torch.inference_mode():
        for _ in range(warmup):
            out = model(v0, v1, iters=iters)
        _sync(device)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = model(v0, v1, iters=iters)
            _sync(device)
            times.append(time.perf_counter() - t0)
    return times, out[1][-1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--iters", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--sizes", default="240x320,480x640", help="comma-separated HxW")
    ap.add_argument("--presets", default="standard,small")
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--variants", default="gather,amp", help="comma-separated: gather, amp")
    ap.add_argument("--threads", type=int, default=0, help="torch.set_num_threads (0: leave)")
    ap.add_argument("--json", default=None, help="write results to this file")
    args = ap.parse_args()

    if args.threads > 0:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    rows = []
    gen = torch.Generator().manual_seed(0)
    variants = [v for v in args.variants.split(",") if v]
    for v in variants:
        if v not in ("gather", "amp"):
            raise SystemExit(f"unknown variant {v!r}; choose from gather, amp")
    for preset in args.presets.split(","):
        torch.manual_seed(0)
        ref = ERAFT(preset=preset).to(device).eval()  # type: ignore[arg-type]
        models = {}
        for v in variants:
            kw = {"corr_impl": "gather"} if v == "gather" else {"mixed_precision": True}
            m = ERAFT(preset=preset, **kw)  # type: ignore[arg-type]
            m.load_state_dict(ref.state_dict())
            models[v] = m.to(device).eval()
        for h, w in sizes:
            v0 = torch.randn(args.batch, 15, h, w, generator=gen).to(device)
            v1 = torch.randn(args.batch, 15, h, w, generator=gen).to(device)
            t_ref, f_ref = _time(ref, v0, v1, args.iters, args.repeats, args.warmup)
            med_ref = statistics.median(t_ref)
            for v, model in models.items():
                t_c, f_c = _time(model, v0, v1, args.iters, args.repeats, args.warmup)
                med_c = statistics.median(t_c)
                row = {
                    "preset": preset,
                    "variant": v,
                    "height": h,
                    "width": w,
                    "batch": args.batch,
                    "iters": args.iters,
                    "repeats": args.repeats,
                    "device": str(device),
                    "threads": torch.get_num_threads(),
                    "ref_s_per_call": med_ref,
                    "cand_s_per_call": med_c,
                    "ref_pairs_per_s": args.batch / med_ref,
                    "cand_pairs_per_s": args.batch / med_c,
                    "ratio": med_ref / med_c,
                    "max_abs_diff_px": float((f_ref.float() - f_c.float()).abs().max()),
                }
                rows.append(row)
                print(
                    f"{preset:8s} {h}x{w} iters={args.iters} {device}: reference(fp32, grid_sample) "
                    f"{row['ref_pairs_per_s']:.3f} pairs/s, {v} {row['cand_pairs_per_s']:.3f} pairs/s, "
                    f"ratio {row['ratio']:.2f}x, max|diff| {row['max_abs_diff_px']:.2e} px",
                    flush=True,
                )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
