"""Flow inference: the frozen path (``predict_flow(frozen=True)``) against today's forward, one run.

* reference: the module's ``forward`` as it is (float32, ``grid_sample`` correlation lookup) under
  ``torch.inference_mode``: today's code path, unchanged;
* ours: :class:`evo_toolkit.flow.predict.FrozenFlow` of the same model and weights (traced, frozen,
  ``optimize_for_inference``: batch norms folded, oneDNN convolutions with pre-packed weights). Its
  one-time build (trace) is reported separately.

Both are timed alternately (best of ``--repeats``); each row gives the ratio and the maximum absolute
difference of the final flows (goal <= 1e-4 px). Default cases: the CPU presets (``eraft-small`` at
120x160, EV-FlowNet at 256x320) and E-RAFT at 240x320; ``--full`` adds E-RAFT at 480x640 (slow on CPU).

    python benchmarks/bench_flow.py [--device cpu] [--iters 12] [--full]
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
from evo_toolkit.flow.predict import FrozenFlow  # noqa: E402


def _case(
    name: str,
    model: torch.nn.Module,
    inputs: tuple[torch.Tensor, ...],
    iters: int | None,
    repeats: int,
    device: torch.device,
) -> dict:
    raft = isinstance(model, ERAFT)

    def reference() -> torch.Tensor:
        with torch.inference_mode():
            return model(*inputs, iters=iters)[1][-1] if raft else model(*inputs)[-1]

    t0 = time.perf_counter()
    frozen = FrozenFlow(model, inputs, iters)
    sync(device)
    build_s = time.perf_counter() - t0

    def ours() -> torch.Tensor:
        return frozen(*inputs)[-1]

    cpu: dict[str, float] = {}
    best = interleaved_best({"ours": ours, "reference": reference}, repeats, device, cpu=cpu)
    diff = float((ours().float() - reference().float()).abs().max())
    return row(
        "flow",
        name,
        "frozen (traced)",
        "forward (today)",
        best["ours"],
        best["reference"],
        goal=1.5,
        note=f"max|diff| {diff:.1e} px; one-time trace {build_s:.1f} s",
        max_abs_diff_px=diff,
        cpu_ours_s=cpu["ours"],
        cpu_ref_s=cpu["reference"],
        build_s=build_s,
    )


def run(device: torch.device, iters: int, repeats: int, full: bool) -> list[dict]:
    """The cases; result rows (see ``_common.row``)."""
    gen = torch.Generator().manual_seed(0)
    rows = []
    cases: list[tuple[str, str, int, int]] = [
        ("eraft-small", "small", 120, 160),
        ("eraft", "standard", 240, 320),
    ]
    if full:
        cases.append(("eraft", "standard", 480, 640))
    for label, preset, h, w in cases:
        torch.manual_seed(0)
        model = ERAFT(preset=preset).to(device).eval()  # type: ignore[arg-type]
        v = tuple(torch.randn(1, 15, h, w, generator=gen).to(device) for _ in range(2))
        rows.append(_case(f"{label} {h}x{w} iters {iters}", model, v, iters, repeats, device))
    torch.manual_seed(0)
    net = EVFlowNet().to(device).eval()
    x = torch.rand(1, 2, 256, 320, generator=gen).to(device)
    rows.append(_case("evflownet 256x320", net, (x,), None, repeats, device))
    return rows


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", help="cpu | cuda")
    ap.add_argument("--iters", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=3, help="interleaved best-of repeats")
    ap.add_argument("--full", action="store_true", help="also E-RAFT at 480x640")
    ap.add_argument("--threads", type=int, default=0, help="torch.set_num_threads (0: leave)")
    ap.add_argument("--json", default=None, help="write the results to this JSON file")
    args = ap.parse_args(argv)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    info = machine(device)
    rows = run(device, args.iters, args.repeats, args.full)
    print_rows(rows)
    result = {"machine": info, "rows": rows}
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
