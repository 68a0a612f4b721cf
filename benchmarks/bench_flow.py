"""Flow inference: today's inference path against the reference forward, one run, equal outputs.

E-RAFT, for each case (the ``eraft-small`` CPU preset at 120x160, E-RAFT at 240x320 and at 480x640):

* ``pair``: one pair of voxel grids. Ours is ``ERAFT.forward(upsample="last")``: the context's share of
  the GRU gates is convolved once per forward, only the final iteration is upsampled, the correlation is
  scaled on the feature side and, on CPU, the encoders run channels-last, the feature encoder takes
  one grid at a time and the window lookup is the numba kernel (``corr_impl="auto"``). The reference
  is the forward before those changes, written out below from the same modules and weights
  (:func:`reference_forward`: NCHW encoders of the layers' own forwards, the two grids encoded as one
  batch, the volume divided by ``sqrt(D)`` after the product, the ``grid_sample`` lookup, every gate
  convolving ``cat(h, context, motion)`` at every iteration, every iteration upsampled).
* ``sequence``: ``--pairs`` consecutive windows of one sequence, time per pair. Ours adds a
  :class:`~evo_toolkit.flow.eraft.FeatureMemo`, so each window is encoded once, as
  :func:`~evo_toolkit.odometry.run_odometry` does. The reference runs the reference forward per pair.

EV-FlowNet (256x320): its forward, whose decoders convolve the four output phases of the upsampling
from the low-resolution map (``fastconv.upsample_conv2d``) and whose residual blocks run F(2x2, 3x3),
against the forward before (:func:`evflownet_reference_forward`: upsample, then convolve, every layer
its own ``nn.Conv2d``); and the frozen path (``predict_flow(frozen=True)``: traced, frozen, oneDNN with
pre-packed weights, which traces the reference ops) against the same reference.

Every call runs under ``torch.inference_mode``. Ours and the reference are timed alternately (best of
``--repeats`` at 480x640; the cheaper cases take 2-3x as many, see :func:`_repeat_factor`). Each row
gives the ratio and the largest absolute difference of the final flows (goal <= 1e-4 px).

    python benchmarks/bench_flow.py [--device cpu] [--iters 12] [--quick] [--threads N]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import interleaved_best, machine, print_rows, row, sync, write_json  # noqa: E402

from evo_toolkit.flow import ERAFT, EVFlowNet  # noqa: E402
from evo_toolkit.flow.eraft import FeatureMemo, pad_to_multiple  # noqa: E402
from evo_toolkit.flow.predict import FrozenFlow  # noqa: E402
from evo_toolkit.flow.raft.corr import coords_grid, corr_lookup  # noqa: E402
from evo_toolkit.flow.raft.upsample import convex_upsample  # noqa: E402

GOAL = 1.5
"""The issue's goal: >= 1.5x today's forward at equal outputs."""


def reference_forward(
    model: ERAFT, voxel_old: torch.Tensor, voxel_new: torch.Tensor, iters: int
) -> torch.Tensor:
    """The E-RAFT forward as it was before the speed work, from ``model``'s modules: the final upsampled flow.

    Float32, no autocast, context from the newer grid (E-RAFT's defaults, which the benchmark uses);
    the encoders run in NCHW with each layer's own forward (:func:`reference_encoder`).
    """
    x1, (pad_h, pad_w) = pad_to_multiple(voxel_old.contiguous())
    x2, _ = pad_to_multiple(voxel_new.contiguous())
    b = x1.shape[0]
    fmap1, fmap2 = reference_encoder(model.fnet, torch.cat([x1, x2], dim=0)).split([b, b], dim=0)
    _, d, h8, w8 = fmap1.shape
    volume = torch.matmul(fmap1.reshape(b, d, h8 * w8).transpose(1, 2), fmap2.reshape(b, d, h8 * w8))
    pyramid = [(volume / math.sqrt(d)).reshape(b * h8 * w8, 1, h8, w8)]
    for _ in range(model.corr_levels - 1):
        pyramid.append(F.avg_pool2d(pyramid[-1], 2, stride=2))
    net, inp = torch.split(reference_encoder(model.cnet, x2), [model.hidden_dim, model.context_dim], dim=1)
    net, inp = torch.tanh(net), torch.relu(inp)
    coords0 = coords_grid(b, h8, w8, device=x1.device)
    coords1 = coords0
    flow_up = coords0
    for _ in range(iters):
        corr = corr_lookup(pyramid, coords1, model.corr_radius, "grid_sample")
        net, mask, delta = model.update_block(net, inp, corr, coords1 - coords0)
        coords1 = coords1 + delta
        flow_up = convex_upsample(coords1 - coords0, mask, factor=8)
    return flow_up[..., pad_h:, pad_w:]


def reference_encoder(enc: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    """RAFT's ``BasicEncoder`` forward as the authors wrote it: NCHW, every layer's own module forward."""
    x = torch.relu(enc.norm1(enc.conv1(x)))
    for block in (*enc.layer1, *enc.layer2, *enc.layer3):
        y = torch.relu(block.norm1(block.conv1(x)))
        y = torch.relu(block.norm2(block.conv2(y)))
        if block.downsample is not None:
            x = block.downsample(x)
        x = torch.relu(x + y)
    return enc.conv2(x)


def _max_diff(a: list[torch.Tensor], b: list[torch.Tensor]) -> float:
    return max(float((x.float() - y.float()).abs().max()) for x, y in zip(a, b))


def _eraft_rows(
    label: str, preset: str, size: tuple[int, int], iters: int, pairs: int, repeats: int, device: torch.device
) -> list[dict]:
    torch.manual_seed(0)
    ours = ERAFT(preset=preset).to(device).eval()  # type: ignore[arg-type]
    gen = torch.Generator().manual_seed(0)
    grids = [torch.randn(1, 15, *size, generator=gen).to(device) for _ in range(pairs + 1)]
    v0, v1 = grids[0], grids[1]

    def ref_pair() -> list[torch.Tensor]:
        with torch.inference_mode():
            return [reference_forward(ours, v0, v1, iters)]

    def our_pair() -> list[torch.Tensor]:
        with torch.inference_mode():
            return ours(v0, v1, iters=iters, upsample="last")[1]

    def ref_sequence() -> list[torch.Tensor]:
        with torch.inference_mode():
            return [reference_forward(ours, a, b, iters) for a, b in zip(grids, grids[1:])]

    def our_sequence() -> list[torch.Tensor]:
        memo = FeatureMemo()
        with torch.inference_mode():
            return [
                ours(a, b, iters=iters, upsample="last", memo=memo)[1][-1] for a, b in zip(grids, grids[1:])
            ]

    case = f"{label} {size[0]}x{size[1]} iters {iters}"
    rows = []
    for kind, fn_ours, fn_ref, per in (
        ("pair", our_pair, ref_pair, 1),
        (f"sequence of {pairs} pairs, per pair", our_sequence, ref_sequence, pairs),
    ):
        cpu: dict[str, float] = {}
        best = interleaved_best({"ours": fn_ours, "reference": fn_ref}, repeats, device, cpu=cpu)
        diff = _max_diff(fn_ours(), fn_ref())
        rows.append(
            row(
                "flow",
                f"{case}: {kind}",
                "prepared GRU, last upsampled" + (" + feature memo" if per > 1 else ""),
                "forward before (batched encoder, reference GRU, all upsampled)",
                best["ours"] / per,
                best["reference"] / per,
                goal=GOAL,
                note=f"max|diff| {diff:.1e} px",
                max_abs_diff_px=diff,
                cpu_ours_s=cpu["ours"] / per,
                cpu_ref_s=cpu["reference"] / per,
            )
        )
    return rows


def evflownet_reference_forward(net: EVFlowNet, x: torch.Tensor) -> list[torch.Tensor]:
    """EV-FlowNet's forward as it was before the speed work, from ``net``'s layers: the four flows (px).

    Every decoder upsamples its input (bilinear x2) and convolves the upsampled map; every convolution
    is the layer's own ``nn.Conv2d`` forward.
    """

    def layer(module: torch.nn.Module, t: torch.Tensor) -> torch.Tensor:
        out = module.conv2d(t)
        if module.activation == "relu":
            return torch.relu(out)
        return torch.tanh(out) if module.activation == "tanh" else out

    unet = net.multires_unet
    skips = []
    for enc in unet.encoders:
        x = layer(enc, x)
        skips.append(x)
    for block in unet.resblocks:
        x = torch.relu(block.conv2(torch.relu(block.conv1(x))) + x)
    preds: list[torch.Tensor] = []
    for i, (dec, head) in enumerate(zip(unet.decoders, unet.preds)):
        x = torch.cat([x, skips[-1 - i]], dim=1)
        if i > 0:
            x = torch.cat([preds[-1], x], dim=1)
        x = layer(dec, F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False))
        preds.append(layer(head, x))
    h, w = x.shape[-2:]
    out = [p * net.flow_scaling for p in preds]
    if net.upsample_outputs:
        out = [p if p.shape[-2:] == (h, w) else F.interpolate(p, size=(h, w), mode="nearest") for p in out]
    return out


def _evflownet_rows(repeats: int, device: torch.device) -> list[dict]:
    torch.manual_seed(0)
    net = EVFlowNet().to(device).eval()
    x = torch.rand(1, 2, 256, 320, generator=torch.Generator().manual_seed(0)).to(device)

    def reference() -> list[torch.Tensor]:
        with torch.inference_mode():
            return [evflownet_reference_forward(net, x)[-1]]

    def forward() -> list[torch.Tensor]:
        with torch.inference_mode():
            return [net(x)[-1]]

    t0 = time.perf_counter()
    frozen = FrozenFlow(net, (x,))
    sync(device)
    build_s = time.perf_counter() - t0

    def traced() -> list[torch.Tensor]:
        return [frozen(x)[-1]]

    cpu: dict[str, float] = {}
    fns = {"ours": forward, "frozen": traced, "reference": reference}
    best = interleaved_best(fns, repeats, device, cpu=cpu)
    rows = []
    for key, label, note in (
        ("ours", "forward (fused upsampling, Winograd)", ""),
        ("frozen", "frozen (traced)", f"; one-time trace {build_s:.1f} s"),
    ):
        diff = _max_diff(fns[key](), reference())
        rows.append(
            row(
                "flow",
                "evflownet 256x320",
                label,
                "forward before (upsample, then convolve)",
                best[key],
                best["reference"],
                goal=GOAL if key == "ours" else None,
                note=f"max|diff| {diff:.1e} px{note}",
                max_abs_diff_px=diff,
                cpu_ours_s=cpu[key],
                cpu_ref_s=cpu["reference"],
                **({"build_s": build_s} if key == "frozen" else {}),
            )
        )
    return rows


def _repeat_factor(size: tuple[int, int]) -> int:
    """More repeats for the cheaper cases (x3 at up to 120x160, x2 up to 256x320, x1 above).

    A pair at 120x160 takes ~0.1 s: three repeats are too few samples for the best-of on a shared
    machine, while the 480x640 case (~3-4 s a pair) gets enough time with ``--repeats`` as given.
    """
    pixels = size[0] * size[1]
    return 3 if pixels <= 120 * 160 else 2 if pixels <= 256 * 320 else 1


def run(device: torch.device, iters: int, pairs: int, repeats: int, quick: bool) -> list[dict]:
    """The cases; result rows (see ``_common.row``)."""
    cases: list[tuple[str, str, tuple[int, int]]] = [
        ("eraft-small", "small", (120, 160)),
        ("eraft", "standard", (240, 320)),
    ]
    if not quick:
        cases.append(("eraft", "standard", (480, 640)))
    rows = []
    for label, preset, size in cases:
        rows += _eraft_rows(label, preset, size, iters, pairs, repeats * _repeat_factor(size), device)
    rows += _evflownet_rows(repeats * 2, device)
    return rows


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", help="cpu | cuda")
    ap.add_argument("--iters", type=int, default=12)
    ap.add_argument("--pairs", type=int, default=3, help="consecutive pairs of the sequence case")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved best-of repeats")
    ap.add_argument("--quick", action="store_true", help="leave out E-RAFT at 480x640 (slow on a CPU)")
    ap.add_argument("--threads", type=int, default=0, help="torch.set_num_threads (0: leave)")
    ap.add_argument("--json", default=None, help="write the results to this JSON file")
    args = ap.parse_args(argv)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    info = machine(device)
    rows = run(device, args.iters, args.pairs, args.repeats, args.quick)
    print_rows(rows)
    result = {"machine": info, "rows": rows}
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
