"""Flow inference: today's inference path against the reference forward, one run, equal outputs.

E-RAFT, for each case (the ``eraft-small`` CPU preset at 120x160, E-RAFT at 240x320 and at 480x640):

* ``pair``: one pair of voxel grids. Ours is ``ERAFT.forward(upsample="last")``: the context's share of
  the GRU gates is convolved once per forward, and only the final iteration is upsampled. The reference
  is the forward before those changes (``update_impl="reference"``: every gate convolves
  ``cat(h, context, motion)`` at every iteration, every iteration upsampled), with the same weights.
* ``sequence``: ``--pairs`` consecutive windows of one sequence, time per pair. Ours adds a
  :class:`~evo_toolkit.flow.eraft.FeatureMemo`, so each window is encoded once, as
  :func:`~evo_toolkit.odometry.run_odometry` does. The reference runs the reference forward per pair.

EV-FlowNet (256x320): the frozen path (``predict_flow(frozen=True)``: traced, frozen, oneDNN with
pre-packed weights) against its module forward.

Every call runs under ``torch.inference_mode``. Ours and the reference are timed alternately (best of
``--repeats``). Each row gives the ratio and the largest absolute difference of the final flows
(goal <= 1e-4 px).

    python benchmarks/bench_flow.py [--device cpu] [--iters 12] [--quick] [--threads N]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import interleaved_best, machine, print_rows, row, sync, write_json  # noqa: E402

from evo_toolkit.flow import ERAFT, EVFlowNet  # noqa: E402
from evo_toolkit.flow.eraft import FeatureMemo  # noqa: E402
from evo_toolkit.flow.predict import FrozenFlow  # noqa: E402

GOAL = 1.5
"""The issue's goal: >= 1.5x today's forward at equal outputs."""


def _max_diff(a: list[torch.Tensor], b: list[torch.Tensor]) -> float:
    return max(float((x.float() - y.float()).abs().max()) for x, y in zip(a, b))


def _eraft_rows(
    label: str, preset: str, size: tuple[int, int], iters: int, pairs: int, repeats: int, device: torch.device
) -> list[dict]:
    torch.manual_seed(0)
    ours = ERAFT(preset=preset).to(device).eval()  # type: ignore[arg-type]
    reference = ERAFT(preset=preset, update_impl="reference").to(device).eval()  # type: ignore[arg-type]
    reference.load_state_dict(ours.state_dict())
    gen = torch.Generator().manual_seed(0)
    grids = [torch.randn(1, 15, *size, generator=gen).to(device) for _ in range(pairs + 1)]
    v0, v1 = grids[0], grids[1]

    def ref_pair() -> list[torch.Tensor]:
        with torch.inference_mode():
            return [reference(v0, v1, iters=iters)[1][-1]]

    def our_pair() -> list[torch.Tensor]:
        with torch.inference_mode():
            return ours(v0, v1, iters=iters, upsample="last")[1]

    def ref_sequence() -> list[torch.Tensor]:
        with torch.inference_mode():
            return [reference(a, b, iters=iters)[1][-1] for a, b in zip(grids, grids[1:])]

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
                "forward before (reference GRU, all upsampled)",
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


def _evflownet_row(repeats: int, device: torch.device) -> dict:
    torch.manual_seed(0)
    net = EVFlowNet().to(device).eval()
    x = torch.rand(1, 2, 256, 320, generator=torch.Generator().manual_seed(0)).to(device)

    def reference() -> list[torch.Tensor]:
        with torch.inference_mode():
            return [net(x)[-1]]

    t0 = time.perf_counter()
    frozen = FrozenFlow(net, (x,))
    sync(device)
    build_s = time.perf_counter() - t0

    def ours() -> list[torch.Tensor]:
        return [frozen(x)[-1]]

    cpu: dict[str, float] = {}
    best = interleaved_best({"ours": ours, "reference": reference}, repeats, device, cpu=cpu)
    diff = _max_diff(ours(), reference())
    return row(
        "flow",
        "evflownet 256x320",
        "frozen (traced)",
        "forward (today)",
        best["ours"],
        best["reference"],
        goal=GOAL,
        note=f"max|diff| {diff:.1e} px; one-time trace {build_s:.1f} s",
        max_abs_diff_px=diff,
        cpu_ours_s=cpu["ours"],
        cpu_ref_s=cpu["reference"],
        build_s=build_s,
    )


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
        rows += _eraft_rows(label, preset, size, iters, pairs, repeats, device)
    rows.append(_evflownet_row(repeats, device))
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
