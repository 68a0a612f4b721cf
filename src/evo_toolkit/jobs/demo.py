"""``evo-toolkit demo``: the main job on built-in data (simulate, stats, previews, odometry, summary)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from evo_toolkit.jobs.odometry import METRIC_COLUMNS, print_method_rows, run_odometry_command

__all__ = ["DEMO_COMPARED", "DEMO_SPEEDS", "demo_summary", "run_demo"]

DEMO_SPEEDS = ("slow", "fast")
DEMO_COMPARED = ("ate_sim3_m", "mpe_pct")


def demo_summary(
    metrics: dict[str, dict], gt_flow_metrics: dict[str, dict] | None = None
) -> dict[str, dict[str, float]]:
    """Mean of each method's metrics over the demo sequences, and TartanEVO's ratio to each baseline.

    Args:
        metrics: what :func:`run_odometry_command` returns (sequence -> TartanEVO metrics with a
            ``"baselines"`` entry: method -> metrics).
        gt_flow_metrics: optionally the same for ``flow_source="ground_truth"`` with the stage-1
            head (same sequences), reported as method ``"gt_flow_stage1"``.

    Returns:
        ``{"TartanEVO": {...}, "zero_motion": {...}, "constant_velocity": {...}}`` (means over the
        sequences, :data:`METRIC_COLUMNS`; ``"gt_flow_stage1"`` too when given) plus ``"ratio"``:
        ``"<metric>/<baseline>"`` -> mean of TartanEVO / mean of the baseline (below 1: TartanEVO is
        better), for ATE Sim(3) and MPE.

    Raises:
        ValueError: if ``metrics`` is empty or ``gt_flow_metrics`` covers other sequences.
    """
    if not metrics:
        raise ValueError("demo_summary: no sequence with ground truth")
    if gt_flow_metrics is not None and set(gt_flow_metrics) != set(metrics):
        raise ValueError(
            f"demo_summary: gt_flow_metrics covers {sorted(gt_flow_metrics)}, expected {sorted(metrics)}"
        )
    per_method: dict[str, list[dict[str, float]]] = {}
    for seq, m in metrics.items():
        per_method.setdefault("TartanEVO", []).append(m)
        if gt_flow_metrics is not None:
            per_method.setdefault("gt_flow_stage1", []).append(gt_flow_metrics[seq])
        for name, b in m["baselines"].items():
            per_method.setdefault(name, []).append(b)
    out: dict[str, dict[str, float]] = {
        name: {c: sum(r[c] for r in rows) / len(rows) for c in METRIC_COLUMNS}
        for name, rows in per_method.items()
    }
    out["ratio"] = {
        f"{c}/{name}": out["TartanEVO"][c] / out[name][c]
        for name in per_method
        if name not in ("TartanEVO", "gt_flow_stage1")
        for c in DEMO_COMPARED
        if out[name][c] > 0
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
) -> dict[str, dict]:
    """The main job on built-in data: simulate held-out sequences, statistics, TartanEVO odometry, metrics.

    One sequence per speed preset in ``speeds`` (default a slow and a fast one), all from seed
    ``seed`` (default 7000001), which is held out: the built-in training splits use seeds below
    300000 (train k, val 100003 + k, test 200006 + k), so scenes and trajectories are new.
    TartanEVO runs with the translation scale from ground truth (TartanVO's protocol) beside the two
    no-learning baselines (zero motion; constant velocity from the first ground-truth step). When
    the checkpoint carries a stage-1 pose head, that head also runs on the ground-truth flow
    (method ``gt_flow_stage1``): the pose head alone, without the flow network's error.

    Writes under ``output``: ``data/<sequence>/`` (frames, depth, flow, poses, events.h5),
    ``stats/`` (stats.json + plots), ``previews/`` (voxel grids, frames and ground-truth flow of a few
    samples), ``odometry/`` (TUM trajectories, metrics.json, trajectory plots), ``odometry_gt_flow/``
    (the same for ``gt_flow_stage1``) and ``summary.json`` (:func:`demo_summary`). A rerun reuses
    the simulated sequences; a sequence of the same name made with other settings (another
    ``duration_s``, resolution...) raises unless ``overwrite``. Other sequences already under
    ``output/data`` are left out of the odometry and the summary.

    Returns:
        ``{"sequences": run_odometry_command's metrics, "summary": demo_summary(...)}``, plus
        ``"sequences_gt_flow_stage1"`` when the stage-1 head ran.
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
    print(f"[4/4] TartanEVO odometry with {ckpt}")
    metrics = run_odometry_command(
        str(out / "data"), str(ckpt), str(out / "odometry"), progress=progress, sequences=names
    )
    gt_flow_metrics = None
    if "stage1" in checkpoint_pose_heads(ckpt):
        print("      the stage-1 pose head on ground-truth flow (the pose head alone, no flow error)")
        gt_flow_metrics = run_odometry_command(
            str(out / "data"),
            str(ckpt),
            str(out / "odometry_gt_flow"),
            progress=progress,
            sequences=names,
            flow_source="ground_truth",
            pose_head="stage1",
        )
    summary = demo_summary(metrics, gt_flow_metrics)
    print(f"mean over {len(metrics)} held-out sequences (translation scale from ground truth):")
    print_method_rows({"mean": {k: v for k, v in summary.items() if k != "ratio"}})
    print(
        "TartanEVO / baseline (below 1: TartanEVO better): "
        + ", ".join(f"{k} {v:.2f}" for k, v in summary["ratio"].items())
    )
    result = {"sequences": metrics, "summary": summary}
    if gt_flow_metrics is not None:
        result["sequences_gt_flow_stage1"] = gt_flow_metrics
    from evo_toolkit.formats._io import write_text_atomic

    write_text_atomic(out / "summary.json", json.dumps(result, indent=2))
    print(f"demo outputs: {out}")
    return result
