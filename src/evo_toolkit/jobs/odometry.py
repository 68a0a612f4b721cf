"""``evo-toolkit odometry``: TartanEVO over every sequence of a folder; TUM trajectories, metrics, plots."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "METRIC_COLUMNS",
    "group_by_sequence",
    "print_method_rows",
    "print_metrics_table",
    "run_odometry_command",
]

#: The metric columns of the printed tables (the keys of :func:`evo_toolkit.metrics.compare_trajectories`).
METRIC_COLUMNS = ("ate_sim3_m", "ate_se3_m", "mpe_pct", "normalized_ape_pct", "rpe_trans_m", "rpe_rot_deg")


def group_by_sequence(dataset: Any) -> dict[str, list[dict]]:
    """The samples of ``dataset`` (in index order) grouped by their ``sequence`` name."""
    groups: dict[str, list[dict]] = {}
    for i in range(len(dataset)):
        sample = dataset[i]
        groups.setdefault(str(sample.get("sequence", "")), []).append(sample)
    return groups


def print_metrics_table(rows: dict[str, dict[str, dict[str, float]]], scale_source: str) -> None:
    """The protocol line, then :func:`print_method_rows`."""
    print(
        f"translation scale: {scale_source}; ATE after Sim(3)/SE(3) Umeyama; MPE = thesis eq. 2.3-2.5 and "
        "RPE, delta 1 frame, "
        + ("no alignment (metric steps)" if scale_source == "ground_truth" else "after Sim(3)")
        + "; normalized_ape = mean APE (Sim(3)) / GT path length (HKU/DEVO 'MPE %/m')"
    )
    print_method_rows(rows)


def print_method_rows(rows: dict[str, dict[str, dict[str, float]]]) -> None:
    """One line per ``(sequence, method)`` of ``rows`` (sequence -> method -> metrics)."""
    print(f"{'sequence':30s} {'method':18s} " + " ".join(f"{c:>18s}" for c in METRIC_COLUMNS))
    for name, methods in rows.items():
        for method, m in methods.items():
            print(f"{name:30s} {method:18s} " + " ".join(f"{m[c]:18.4f}" for c in METRIC_COLUMNS))


def run_odometry_command(
    data: str,
    checkpoint: str | None,
    output: str,
    scale: str = "gt",
    device: str = "cpu",
    num_bins: int | None = None,
    camera: str = "lcam_front",
    frame_rate_hz: float | None = None,
    flow_iters: int | None = None,
    progress: bool = True,
    sequences: Sequence[str] | None = None,
    flow_source: str = "network",
    pose_head: str = "geometric",
) -> dict[str, dict[str, float]]:
    """Run TartanEVO over every sequence under ``data``; write TUM trajectories, metrics and plots.

    ``sequences`` restricts the run to those sequence names (all must exist under ``data``).
    ``num_bins`` defaults to the checkpoint's (its flow network's input channels); another value is
    an error.
    ``flow_source="ground_truth"`` feeds the sequences' ground-truth flow to the pose head (the
    thesis' stage-1 setting). ``pose_head``: ``"geometric"`` (default) solves each pair's pose from the
    flow by two-view geometry (:class:`~evo_toolkit.pose.geometric.GeometricPoseHead`; with
    ground-truth flow only its valid pixels count); ``"auto"`` takes a learned head: the checkpoint's
    stage-1 head for ground-truth flow when it has one (else its stage-2 head), and for network flow
    the stage-2 head (the thesis' TartanEVO). metrics.json
    and the printed table say which flow and which head were used.

    Returns:
        sequence -> TartanEVO metrics, each with ``"baselines"``: method -> metrics (sequences with
        ground truth only).
    """
    import torch

    from evo_toolkit.data.datasets.tartanair import TartanAirV2
    from evo_toolkit.evaluation import write_odometry_outputs
    from evo_toolkit.metrics.comparison import baseline_metrics, trajectory_metrics
    from evo_toolkit.odometry import default_checkpoint, load_tartanevo_for, resolve_num_bins, run_odometry
    from evo_toolkit.trajectory import constant_velocity_trajectory, zero_motion_trajectory
    from evo_toolkit.viz import plot_trajectories

    ckpt = checkpoint or default_checkpoint()
    model, _, pose_head = load_tartanevo_for(ckpt, flow_source, pose_head, flow_iters=flow_iters)  # type: ignore[arg-type]
    model.to(torch.device(device))
    num_bins = resolve_num_bins(model, num_bins, str(ckpt))
    method = "TartanEVO" if flow_source == "network" else f"gt_flow_{pose_head}"
    dataset = TartanAirV2(
        data,
        sequences=sequences,
        camera=camera,
        num_bins=num_bins,
        require_flow=flow_source == "ground_truth",
        frame_rate_hz=frame_rate_hz,
    )
    scale_from_gt = scale == "gt"
    results, metrics, table = [], {}, {}
    out = Path(output)
    for name, samples in group_by_sequence(dataset).items():
        result = run_odometry(
            model, samples, scale_from_gt=scale_from_gt, progress=progress, flow_source=flow_source
        )
        results.append(result)
        if result.reference is not None:
            metrics[name] = trajectory_metrics(result)
            baselines = baseline_metrics(result.reference)
            metrics[name]["baselines"] = baselines
            table[name] = {method: metrics[name], **baselines}
            ref = result.reference
            plot_trajectories(
                [
                    result.estimate.positions,
                    zero_motion_trajectory(ref).positions,
                    constant_velocity_trajectory(ref).positions,
                ],
                ref.positions,
                labels=(method, "zero motion", "constant velocity", "ground truth"),
                title=f"{name}: {method} and the no-learning baselines",
                path=out / f"{name}_vs_baselines.png",
            )
    scale_source = "ground_truth" if scale_from_gt else "network"
    write_odometry_outputs(
        results,
        {
            "scale_source": scale_source,
            "flow_source": flow_source,
            "pose_head": pose_head,
            "checkpoint": str(ckpt),
            "sequences": metrics,
        },
        out,
    )
    if table:
        print(f"flow: {flow_source.replace('_', ' ')}; pose head: {pose_head}")
        print_metrics_table(table, scale_source)
    print(f"written: {out} (TUM trajectories, metrics.json, *_trajectory.png, *_vs_baselines.png)")
    return metrics
