"""Odometry evaluation: TartanEVO or the frame baseline over every sequence, trajectory metrics, outputs."""

from __future__ import annotations

import json
import os
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import Dataset

from evo_toolkit.data.protocols import EvalProtocol
from evo_toolkit.evaluation.tables import mean_row
from evo_toolkit.odometry import OdometryResult
from evo_toolkit.utils.io import write_text_atomic

__all__ = ["evaluate_odometry", "score_odometry", "write_odometry_outputs"]


def evaluate_odometry(
    checkpoint: str | os.PathLike | None,
    datasets: Sequence[Dataset],
    protocol: EvalProtocol,
    output_dir: Path,
    flow_source: str = "network",
    pose_head: str = "auto",
    **options: Any,
) -> dict[str, dict[str, float]]:
    """TartanEVO trajectory metrics per sequence under ``protocol``; writes TUM files and plots.

    Loads the checkpoint (``None``: the shipped one), checks its voxel bins against the datasets and
    runs :func:`score_odometry`, which takes ``options`` (``device``, ``progress``, ``mpe_delta``).
    ``flow_source="ground_truth"`` feeds the datasets' ground-truth flow to the pose head (with
    ``pose_head="auto"``: the checkpoint's stage-1 head when it has one); metrics.json records both.
    """
    from evo_toolkit.odometry import default_checkpoint, load_tartanevo_for

    path = checkpoint if checkpoint is not None else default_checkpoint()
    model, _, head = load_tartanevo_for(path, flow_source, pose_head)  # type: ignore[arg-type]
    if flow_source == "network":
        from evo_toolkit.evaluation.flow import check_num_bins

        check_num_bins(datasets, model.flow_net, f"checkpoint {path}")
    return score_odometry(
        model, datasets, protocol, output_dir, flow_source=flow_source, pose_head=head, **options
    )


def score_odometry(
    model: torch.nn.Module,
    datasets: Sequence[Dataset],
    protocol: EvalProtocol,
    output_dir: Path,
    device: torch.device | str = "cpu",
    progress: bool = True,
    mpe_delta: int = 1,
    flow_source: str = "network",
    pose_head: str | None = None,
) -> dict[str, dict[str, float]]:
    """Run an odometry network (TartanEVO or the frame baseline) over every sequence; metrics + outputs.

    ``flow_source`` as in :func:`~evo_toolkit.odometry.run_odometry`; ``pose_head`` (which head the
    model holds) is only recorded in metrics.json.

    Returns:
        ``{sequence: metrics, ..., "mean": metrics}``; TUM files, plots and ``metrics.json`` go to
        ``output_dir``.
    """
    from evo_toolkit.metrics.comparison import trajectory_metrics
    from evo_toolkit.odometry import run_odometry

    if protocol.task != "odometry":
        raise ValueError(f"protocol {protocol.name} is a {protocol.task} protocol, not odometry")
    model.to(torch.device(device))
    groups: dict[str, list[dict]] = defaultdict(list)
    for ds in datasets:
        for i in range(len(ds)):
            s = ds[i]
            groups[str(s.get("sequence", type(ds).__name__))].append(s)
    results, table = [], {}
    for name, samples in groups.items():
        res = run_odometry(
            model,
            samples,
            scale_from_gt=protocol.scale_from_gt,
            progress=progress,
            flow_source=flow_source,  # type: ignore[arg-type]
        )
        if res.reference is None:
            raise KeyError(f"sequence {name}: no ground-truth poses, so no trajectory metrics")
        results.append(res)
        table[name] = trajectory_metrics(res, mpe_delta=mpe_delta)
    doc: dict[str, Any] = {"protocol": protocol.to_dict(), "flow_source": flow_source, "sequences": table}
    if pose_head is not None:
        doc["pose_head"] = pose_head
    write_odometry_outputs(results, doc, output_dir)
    table = dict(sorted(table.items()))
    table["mean"] = mean_row(table)
    return table


def write_odometry_outputs(results: Sequence[OdometryResult], metrics: dict[str, Any], out_dir: Path) -> None:
    """Write each run's TUM trajectories (estimate, reference) and plot, and ``metrics.json``."""
    from evo_toolkit.trajectory.io import write_tum
    from evo_toolkit.viz import plot_trajectories

    out_dir.mkdir(parents=True, exist_ok=True)
    for r in results:
        write_tum(out_dir / f"{r.sequence}_estimate.tum", r.estimate)
        if r.reference is not None:
            write_tum(out_dir / f"{r.sequence}_reference.tum", r.reference)
        plot_trajectories(
            r.estimate.positions.numpy(),
            r.reference.positions.numpy() if r.reference is not None else None,
            labels=("TartanEVO" if r.flow_source == "network" else "pose head on GT flow", "ground truth"),
            path=out_dir / f"{r.sequence}_trajectory.png",
        )
    write_text_atomic(out_dir / "metrics.json", json.dumps(metrics, indent=2, sort_keys=True))
