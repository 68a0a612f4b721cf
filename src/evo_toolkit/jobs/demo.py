"""``evo-toolkit demo``: the main job on built-in data (simulate, stats, previews, odometry, summary)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from evo_toolkit.jobs.odometry import METRIC_COLUMNS, print_method_rows, run_odometry_command

__all__ = [
    "DEMO_COMPARED",
    "DEMO_GOAL_RATIO",
    "DEMO_POSE_HEAD",
    "DEMO_SPEEDS",
    "demo_summary",
    "held_out_flow_error",
    "run_demo",
]

DEMO_SPEEDS = ("slow", "fast")
DEMO_COMPARED = ("ate_sim3_m", "mpe_pct")
#: the goal of each TartanEVO / baseline ratio of :data:`DEMO_COMPARED`
DEMO_GOAL_RATIO = 0.8
#: the pose head of the demo's default configuration (see :func:`run_demo`)
DEMO_POSE_HEAD = "geometric"


def demo_summary(
    metrics: dict[str, dict],
    gt_flow_metrics: dict[str, dict] | None = None,
    others: dict[str, dict[str, dict]] | None = None,
) -> dict[str, dict[str, float]]:
    """Mean of each method's metrics over the demo sequences, and the ratios to each baseline.

    Args:
        metrics: what :func:`run_odometry_command` returns for the default configuration (sequence ->
            metrics with a ``"baselines"`` entry: method -> metrics), reported as ``"TartanEVO"``.
        gt_flow_metrics: optionally the same for ``flow_source="ground_truth"`` with the stage-1
            head (same sequences), reported as method ``"gt_flow_stage1"``.
        others: further methods on the same sequences, name -> (sequence -> metrics), e.g.
            ``"TartanEVO_learned"`` (the thesis' two-stage learned head) or ``"gt_flow_geometric"``.

    Returns:
        One entry per method (means over the sequences, :data:`METRIC_COLUMNS`), plus ``"ratio"``:
        ``"<metric>/<baseline>"`` -> mean of TartanEVO / mean of the baseline (below 1: TartanEVO is
        better) for ATE Sim(3) and MPE, and ``"ratio_<method>"`` the same for each method of
        ``others`` that runs on the flow network (names starting with ``"TartanEVO"``).

    Raises:
        ValueError: if ``metrics`` is empty or another method covers other sequences.
    """
    if not metrics:
        raise ValueError("demo_summary: no sequence with ground truth")
    extra: dict[str, dict[str, dict]] = {}
    if gt_flow_metrics is not None:
        extra["gt_flow_stage1"] = gt_flow_metrics
    extra.update(others or {})
    for name, rows in extra.items():
        if set(rows) != set(metrics):
            key = "gt_flow_metrics" if name == "gt_flow_stage1" and gt_flow_metrics is not None else name
            raise ValueError(f"demo_summary: {key} covers {sorted(rows)}, expected {sorted(metrics)}")
    per_method: dict[str, list[dict[str, float]]] = {}
    baselines: list[str] = []
    for seq, m in metrics.items():
        per_method.setdefault("TartanEVO", []).append(m)
        for name, rows in extra.items():
            per_method.setdefault(name, []).append(rows[seq])
        for name, b in m["baselines"].items():
            per_method.setdefault(name, []).append(b)
            if name not in baselines:
                baselines.append(name)
    out: dict[str, dict[str, float]] = {
        name: {c: sum(r[c] for r in rows) / len(rows) for c in METRIC_COLUMNS}
        for name, rows in per_method.items()
    }

    def ratios(method: str) -> dict[str, float]:
        return {
            f"{c}/{b}": out[method][c] / out[b][c] for b in baselines for c in DEMO_COMPARED if out[b][c] > 0
        }

    out["ratio"] = ratios("TartanEVO")
    for name in extra:
        if name.startswith("TartanEVO"):
            out[f"ratio_{name}"] = ratios(name)
    return out


def held_out_flow_error(data: Path, sequences: Sequence[str], checkpoint: str | Path) -> dict[str, dict]:
    """The checkpoint's flow network on the demo sequences: AEE (px) and mean GT flow (px) per sequence.

    Pools all valid pixels of every sample of a sequence (:class:`~evo_toolkit.metrics.EndPointError`,
    DSEC's pixel reduction) at the checkpoint's iteration count.

    Returns:
        sequence -> ``{"aee_px": ..., "mean_flow_px": ..., "samples": n}``.
    """
    import torch

    from evo_toolkit.data.datasets.tartanair import TartanAirV2
    from evo_toolkit.flow.eraft import FeatureMemo
    from evo_toolkit.flow.predict import predict_flow
    from evo_toolkit.metrics.flow import EndPointError
    from evo_toolkit.odometry import load_tartanevo

    model, _ = load_tartanevo(checkpoint)
    model.eval()
    out: dict[str, dict] = {}
    with torch.no_grad():
        for name in sequences:
            ds = TartanAirV2(data / name)
            aee, zero = EndPointError(), EndPointError()
            memo = FeatureMemo()  # consecutive samples share a window: each is encoded once
            for i in range(len(ds)):
                s = ds[i]
                gt = torch.as_tensor(s["flow"])[None]
                valid = torch.as_tensor(s["flow_valid"])[None]
                grids = {k: s[k][None] for k in ("voxel_t0", "voxel_t1")}
                preds, _ = predict_flow(model.flow_net, grids, model.flow_iters, upsample="last", memo=memo)
                aee.update(preds[-1], gt, valid)
                zero.update(torch.zeros_like(gt), gt, valid)
            out[name] = {
                "aee_px": float(aee.compute()),
                "mean_flow_px": float(zero.compute()),
                "samples": len(ds),
            }
    return out


def run_demo(
    output: str,
    height: int = 120,
    width: int = 160,
    duration_s: float = 4.0,
    seed: int = 7_000_001,
    checkpoint: str | None = None,
    progress: bool = True,
    speeds: Sequence[str] = DEMO_SPEEDS,
    lighting: str = "bright",
    overwrite: bool = False,
    pose_head: str = DEMO_POSE_HEAD,
) -> dict[str, dict]:
    """The main job on built-in data: simulate held-out sequences, statistics, TartanEVO odometry, metrics.

    One sequence per speed preset in ``speeds`` (default a slow and a fast one), all from seed
    ``seed`` (default 7000001), which is held out: the built-in training splits use seeds below
    300000 (train k, val 100003 + k, test 200006 + k), so scenes and trajectories are new.
    TartanEVO runs with the translation scale from ground truth (TartanVO's protocol) beside the two
    no-learning baselines (zero motion; constant velocity from the first ground-truth step). The
    default configuration is the checkpoint's flow network with the ``pose_head`` head (default
    :data:`DEMO_POSE_HEAD`, the geometric solver); the thesis' TartanEVO (the learned two-stage
    TartanVO head, method ``TartanEVO_learned``) runs beside it, and both heads also run on the
    ground-truth flow (``gt_flow_geometric``; ``gt_flow_stage1`` when the checkpoint carries a
    stage-1 head): the pose step alone, without the flow network's error. The four ratios of the
    default (ATE Sim(3) and MPE against each baseline) are printed with the goal
    :data:`DEMO_GOAL_RATIO`.

    Writes under ``output``: ``data/<sequence>/`` (frames, depth, flow, poses, events.h5),
    ``stats/`` (stats.json + plots), ``previews/`` (voxel grids, frames and ground-truth flow of a few
    samples), ``odometry/`` (TUM trajectories, metrics.json, trajectory plots), ``odometry_learned/``,
    ``odometry_gt_flow_geometric/``, ``odometry_gt_flow/`` (the same for the other methods) and
    ``summary.json`` (:func:`demo_summary`). A rerun reuses
    the simulated sequences; a sequence of the same name made with other settings (another
    ``duration_s``, resolution...) raises unless ``overwrite``. Other sequences already under
    ``output/data`` are left out of the odometry and the summary.

    Returns:
        ``{"sequences": run_odometry_command's metrics, "summary": demo_summary(...)}``, plus
        ``"sequences_<method>"`` for each other method.
    """
    from evo_toolkit.odometry import default_checkpoint
    from evo_toolkit.simulation.sequence import SequenceSpec
    from evo_toolkit.simulation.stats import dataset_stats
    from evo_toolkit.simulation.writer import SimulatorSettings, write_sequence

    if not speeds:
        raise ValueError("run_demo: speeds is empty; give at least one of slow, fast, aggressive")
    out = Path(output)
    specs = [
        SequenceSpec(
            name=f"demo_room_{speed}_{lighting}",
            seed=seed,
            height=height,
            width=width,
            duration_s=duration_s,
            speed=speed,
            lighting=lighting,
        )
        for speed in dict.fromkeys(speeds)
    ]
    for i, spec in enumerate(specs, 1):
        print(
            f"[1/4] simulating {spec.name} ({i}/{len(specs)}): {height}x{width}, {duration_s} s, "
            f"frames at {spec.render_rate_hz:g} Hz"
        )
        summary = write_sequence(
            spec, out / "data", SimulatorSettings(), progress=progress, overwrite=overwrite
        )
        print(
            f"      {summary['num_events']:,} events (Cp={summary['simulator']['cp']:.3f}, "
            f"Cn={summary['simulator']['cn']:.3f}), {summary['num_frames']} ground-truth frames"
            + (" (reused)" if summary["skipped"] else "")
        )
    print("[2/4] dataset statistics")
    stats = dataset_stats(out / "data", output=out / "stats", progress=False)
    for st in stats:
        print(
            f"      {st.name}: {st.events_per_pixel_per_s:.2f} events/px/s, "
            f"mean flow {st.flow_mean_px:.2f} px"
        )
    print("[3/4] voxel-grid previews")
    from evo_toolkit.data.datasets.tartanair import TartanAirV2
    from evo_toolkit.viz import plot_sample_preview

    for spec in specs:
        dataset = TartanAirV2(out / "data" / spec.name, include_images=True)
        for i in sorted({0, len(dataset) // 2, len(dataset) - 1}):
            sample = dataset[i]
            plot_sample_preview(sample, out / "previews" / f"{sample['sequence']}_{sample['index']:04d}.png")
    print(f"      {out / 'previews'} (frame, voxel grids of both windows, ground-truth flow)")
    from evo_toolkit.odometry import checkpoint_pose_heads

    ckpt = checkpoint or default_checkpoint()
    names = [spec.name for spec in specs]
    common = {"progress": progress, "sequences": names}
    print(f"[4/4] TartanEVO odometry with {ckpt}: flow network + {pose_head} pose head (the default)")
    metrics = run_odometry_command(
        str(out / "data"), str(ckpt), str(out / "odometry"), pose_head=pose_head, **common
    )
    others: dict[str, dict[str, dict]] = {}
    if pose_head != "stage2":
        print("      the thesis' TartanEVO: flow network + learned two-stage TartanVO head (stage 2)")
        others["TartanEVO_learned"] = run_odometry_command(
            str(out / "data"), str(ckpt), str(out / "odometry_learned"), pose_head="stage2", **common
        )
    print("      the geometric pose head on ground-truth flow (the pose step alone, no flow error)")
    others["gt_flow_geometric"] = run_odometry_command(
        str(out / "data"),
        str(ckpt),
        str(out / "odometry_gt_flow_geometric"),
        flow_source="ground_truth",
        pose_head="geometric",
        **common,
    )
    gt_flow_metrics = None
    if "stage1" in checkpoint_pose_heads(ckpt):
        print("      the learned stage-1 pose head on ground-truth flow")
        gt_flow_metrics = run_odometry_command(
            str(out / "data"),
            str(ckpt),
            str(out / "odometry_gt_flow"),
            flow_source="ground_truth",
            pose_head="stage1",
            **common,
        )
    flow_error = held_out_flow_error(out / "data", names, ckpt)
    for name, fe in flow_error.items():
        print(
            f"      flow network on {name}: AEE {fe['aee_px']:.2f} px (mean flow {fe['mean_flow_px']:.2f} px)"
        )
    summary = demo_summary(metrics, gt_flow_metrics, others)
    print(f"mean over {len(metrics)} held-out sequences (translation scale from ground truth):")
    print_method_rows({"mean": {k: v for k, v in summary.items() if not k.startswith("ratio")}})
    for key, label in (
        ("ratio", f"TartanEVO ({pose_head} head, the default)"),
        ("ratio_TartanEVO_learned", "TartanEVO (learned head, the thesis')"),
    ):
        if key in summary:
            ok = all(v <= DEMO_GOAL_RATIO for v in summary[key].values())
            print(
                f"{label} / baseline (goal <= {DEMO_GOAL_RATIO}; below 1: better): "
                + ", ".join(f"{k} {v:.2f}" for k, v in summary[key].items())
                + ("  [goal met]" if ok else "  [goal not met]")
            )
    result: dict[str, dict] = {
        "sequences": metrics,
        "summary": summary,
        "pose_head": {"TartanEVO": pose_head},
        "flow_error": flow_error,
    }
    for name, rows in others.items():
        result[f"sequences_{name}"] = rows
    if gt_flow_metrics is not None:
        result["sequences_gt_flow_stage1"] = gt_flow_metrics
    from evo_toolkit.utils.io import write_text_atomic

    write_text_atomic(out / "summary.json", json.dumps(result, indent=2))
    print(f"demo outputs: {out}")
    return result
