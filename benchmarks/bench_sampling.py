"""What adaptive sampling buys and what it costs, against the thesis' fixed 1 kHz sampling.

For each speed preset one held-out sequence (seed ``--seed``, ``--size``, ``--duration-s``, bright
lighting, fixed contrast thresholds) is written three times in this one process: fixed 1 kHz
(the reference), ``sampling="adaptive"`` (every sample rendered, <= 1 px between samples) and
adaptive with key frames (``--keyframe-px`` apart, the samples in between re-projected). Reported:

* **throughput**: wall time of ``write_sequence`` (ground truth + events) of the reference / ours,
  i.e. how many more sequences per hour a CPU writes;
* **event count**: events per pixel of ours / the reference;
* **voxel-grid correlation**: Pearson correlation of the 15-bin voxel grid of each ground-truth
  window (100 ms) with the reference's, mean over the windows;
* **flow AEE**: the shipped flow network's end-point error against the exact ground-truth flow, on
  ours and on the reference's voxel grids (the same network for both: a proxy for "trained on
  each", which would need a training run per variant).

Usage::

    python benchmarks/bench_sampling.py [--speeds slow fast] [--duration-s 1.0] [--json out.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from _common import print_rows, row, write_json  # noqa: E402

from evo_toolkit.data.datasets.tartanair import TartanAirV2  # noqa: E402
from evo_toolkit.flow.predict import predict_flow  # noqa: E402
from evo_toolkit.odometry import default_checkpoint, load_tartanevo  # noqa: E402
from evo_toolkit.simulation.sequence import SequenceSpec  # noqa: E402
from evo_toolkit.simulation.writer import SimulatorSettings, write_sequence  # noqa: E402


def _variants(keyframe_px: float) -> dict[str, SimulatorSettings]:
    base = {"cp": 0.25, "cn": 0.25}
    return {
        "fixed 1 kHz": SimulatorSettings(**base),
        "adaptive": SimulatorSettings(**base, sampling="adaptive"),
        f"adaptive + key frames {keyframe_px:g} px": SimulatorSettings(
            **base, sampling="adaptive", keyframe_displacement_px=keyframe_px
        ),
    }


@torch.no_grad()
def _compare(ref_dir: str, our_dir: str, flow_net: torch.nn.Module, iters: int) -> dict[str, float]:
    """Voxel-grid correlation with the reference and the flow AEE on both (mean over windows)."""
    ref, ours = TartanAirV2(ref_dir), TartanAirV2(our_dir)
    corr, aee_ref, aee_ours = [], [], []
    for i in range(len(ref)):
        a, b = ref[i], ours[i]
        va, vb = a["voxel_t1"].flatten().double(), b["voxel_t1"].flatten().double()
        va, vb = va - va.mean(), vb - vb.mean()
        corr.append(float((va @ vb) / (va.norm() * vb.norm()).clamp_min(1e-12)))
        gt, valid = torch.as_tensor(a["flow"])[None], torch.as_tensor(a["flow_valid"])[None]
        for sample, acc in ((a, aee_ref), (b, aee_ours)):
            preds, _ = predict_flow(
                flow_net, {"voxel_t0": sample["voxel_t0"][None], "voxel_t1": sample["voxel_t1"][None]}, iters
            )
            acc.append(float((preds[-1] - gt).norm(dim=1)[valid].mean()))
    n = max(len(corr), 1)
    return {"corr": sum(corr) / n, "aee_ref": sum(aee_ref) / n, "aee_ours": sum(aee_ours) / n}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", help="simulator device (cpu | cuda)")
    ap.add_argument("--speeds", nargs="+", default=["slow", "fast"])
    ap.add_argument("--duration-s", type=float, default=1.0)
    ap.add_argument("--size", default="120x160", help="HEIGHTxWIDTH")
    ap.add_argument("--seed", type=int, default=7_100_001, help="held out from the training splits")
    ap.add_argument("--keyframe-px", type=float, default=8.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    h, w = (int(v) for v in args.size.lower().split("x"))
    model, _ = load_tartanevo(default_checkpoint())
    model.eval()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for speed in args.speeds:
            spec = SequenceSpec(
                f"bench_{speed}", seed=args.seed, height=h, width=w, duration_s=args.duration_s, speed=speed
            )
            done: dict[str, tuple[float, dict]] = {}
            for name, settings in _variants(args.keyframe_px).items():
                t0 = time.perf_counter()
                meta = write_sequence(
                    spec,
                    os.path.join(tmp, name.replace(" ", "_")),
                    settings,
                    device=args.device,
                    progress=False,
                )
                done[name] = (time.perf_counter() - t0, meta)
            (ref_name, (ref_s, ref_meta)), *others = done.items()
            for name, (s, meta) in others:
                q = _compare(ref_meta["path"], meta["path"], model.flow_net, model.flow_iters)
                events_ratio = meta["num_events"] / max(ref_meta["num_events"], 1)
                note = (
                    f"{meta['num_rendered_frames']} vs {ref_meta['num_rendered_frames']} samples; events/px "
                    f"{events_ratio:.3f}x; voxel corr {q['corr']:.3f}; "
                    f"flow AEE {q['aee_ours']:.2f} vs {q['aee_ref']:.2f} px"
                )
                rows.append(
                    row(
                        "sampling",
                        f"{speed} {h}x{w} {args.duration_s:g} s: write_sequence",
                        name,
                        ref_name,
                        s,
                        ref_s,
                        goal=10.0,
                        note=note,
                        samples=meta["num_rendered_frames"],
                        ref_samples=ref_meta["num_rendered_frames"],
                        events_ratio=events_ratio,
                        voxel_corr=q["corr"],
                        aee_ours=q["aee_ours"],
                        aee_ref=q["aee_ref"],
                    )
                )
    print_rows(rows)
    if args.json:
        write_json(args.json, {"rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
