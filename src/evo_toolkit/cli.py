"""``evo-toolkit``: the command line.

Two families of subcommands:

* Lightning (``fit``, ``validate``, ``test``, ``predict``): :class:`EvoCLI`, a ``LightningCLI`` over
  any LightningModule / LightningDataModule of the toolkit, driven by recipe YAML files
  (``--config recipes/...yaml``, repeatable) and ``--key value`` overrides.
* Tools: ``simulate`` (write a simulated dataset), ``stats`` (dataset statistics and plots),
  ``check-data`` (what a data root holds), ``odometry`` (run TartanEVO over a sequence),
  ``evaluate`` (run an evaluation recipe), ``demo`` (the main job on built-in data).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.cli import LightningCLI

from evo_toolkit.utils.errors import EvoToolkitError

__all__ = ["EvoCLI", "main"]

LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")


class EvoCLI(LightningCLI):
    """``LightningCLI`` over every LightningModule / LightningDataModule of the toolkit.

    Models and data are chosen by ``class_path`` in the recipe (subclass mode), the optimiser is
    configured by the module itself (its ``lr``/``weight_decay``/schedule arguments), and the
    resolved config is saved next to the logs (``config.yaml``), overwriting an older one on resume.

    The defaults make the notebook form work as documented (STYLE.md §2.5)::

        cli = EvoCLI(args=["--config", "recipes/flow/pretrain_eraft_small.yaml"], run=False)
        cli.model, cli.datamodule, cli.trainer

    Args:
        model_class: base class of the models a recipe may name (default: any LightningModule).
        datamodule_class: base class of the datamodules (default: any LightningDataModule).
        args: command-line arguments (``None``: ``sys.argv``); with ``run=True`` the first one is the
            subcommand (``fit``, ``validate``, ``test``, ``predict``).
        run: run the subcommand (``False``: only parse and instantiate).
        **kwargs: further ``LightningCLI`` arguments; ``subclass_mode_model``/``subclass_mode_data``
            default to ``True``, ``save_config_kwargs`` to ``{"overwrite": True}`` and
            ``auto_configure_optimizers`` to ``False`` (modules configure their own optimisers).
    """

    def __init__(
        self,
        model_class: type[L.LightningModule] | None = None,
        datamodule_class: type[L.LightningDataModule] | None = None,
        *,
        args: Sequence[str] | None = None,
        run: bool = True,
        **kwargs: Any,
    ) -> None:
        kwargs.setdefault("subclass_mode_model", True)
        kwargs.setdefault("subclass_mode_data", True)
        kwargs.setdefault("save_config_kwargs", {"overwrite": True})
        kwargs.setdefault("auto_configure_optimizers", False)
        super().__init__(
            model_class if model_class is not None else L.LightningModule,
            datamodule_class if datamodule_class is not None else L.LightningDataModule,
            args=list(args) if args is not None else None,
            run=run,
            **kwargs,
        )


def _lightning_cli(args: Sequence[str] | None) -> None:
    # ``None``: LightningCLI reads sys.argv itself (passing sys.argv[1:] explicitly makes it warn that
    # both ``args`` and command-line arguments were given, on every console-script run)
    EvoCLI(args=list(args) if args is not None else None)


# ------------------------------------------------------------------------------------------ tools
def _cmd_simulate(ns: argparse.Namespace) -> int:
    from evo_toolkit.simulation.writer import SimulatorSettings, make_sequence_specs, simulate_dataset

    settings = SimulatorSettings(
        contrast_low=ns.contrast_range[0],
        contrast_high=ns.contrast_range[1],
        refractory_us=ns.refractory_us,
        log_eps=ns.log_eps,
        threshold_sigma=ns.threshold_sigma,
        shot_noise_rate_hz=ns.shot_noise_rate_hz,
        hot_pixel_fraction=ns.hot_pixel_fraction,
        leak_rate_hz=ns.leak_rate_hz,
        compression=None if ns.no_compression else "blosc-zstd",
    )
    specs = make_sequence_specs(
        ns.num_sequences,
        seed=ns.seed,
        duration_s=ns.duration_s,
        height=ns.height,
        width=ns.width,
        fov_deg=ns.fov_deg,
        speeds=ns.speeds,
        lightings=ns.lightings,
        render_rate_hz=ns.render_rate_hz,
        gt_rate_hz=ns.gt_rate_hz,
        prefix=ns.prefix,
    )
    rows = simulate_dataset(
        specs,
        ns.output,
        settings,
        accelerator=ns.accelerator,
        devices=ns.devices,
        strategy=ns.strategy,
        num_nodes=ns.num_nodes,
    )
    for r in rows:
        state = "reused" if r["skipped"] else "written"
        print(
            f"{r['name']}: {r['num_events']:,} events, {r['num_frames']} GT frames, "
            f"{r['events_per_pixel_per_s']:.2f} ev/px/s, Cp={r['cp']:.3f} Cn={r['cn']:.3f} ({state})"
        )
    print(f"dataset: {ns.output} (index.json lists the sequences)")
    return 0


def _cmd_stats(ns: argparse.Namespace) -> int:
    from evo_toolkit.simulation.stats import dataset_stats, plot_distributions

    roots = [Path(r) for r in ns.root]
    labels = ns.labels or [r.name or str(r) for r in roots]
    if len(labels) != len(roots):
        raise ValueError(f"--labels: {len(labels)} labels for {len(roots)} datasets")
    out = Path(ns.output) if ns.output else roots[0] / "stats"
    per_dataset = {}
    for root, label in zip(roots, labels, strict=True):
        sub = out if len(roots) == 1 else out / label
        per_dataset[label] = dataset_stats(root, camera=ns.camera, output=sub, progress=True)
        print(f"== {label} ({root})")
        print(f"{'sequence':40s} {'events':>12s} {'ev/px/s':>9s} {'flow mean px':>13s}")
        for s in per_dataset[label]:
            print(f"{s.name:40s} {s.num_events:12,d} {s.events_per_pixel_per_s:9.2f} {s.flow_mean_px:13.2f}")
    if len(roots) > 1:
        plot_distributions(per_dataset, out / "stats_distributions.png")
    print(f"written: {out} (stats.json, stats_distributions.png = thesis Figs. 3.2/3.3, per-sequence plots)")
    return 0


def _cmd_check_data(ns: argparse.Namespace) -> int:
    from evo_toolkit.data.check import check_data_root

    report = check_data_root(ns.root)
    print(report.to_text())
    return 0 if report.ok else 1


def _group_by_sequence(dataset) -> dict[str, list[dict]]:
    groups: dict[str, list[dict]] = {}
    for i in range(len(dataset)):
        sample = dataset[i]
        groups.setdefault(str(sample.get("sequence", "")), []).append(sample)
    return groups


#: Copies of :data:`evo_toolkit.odometry.FLOW_SOURCES` / ``POSE_HEAD_CHOICES`` for the parser (this
#: module imports no model code at start-up; a test keeps them equal).
FLOW_SOURCES = ("network", "ground_truth")
POSE_HEAD_CHOICES = ("auto", "stage2", "stage1")
METRIC_COLUMNS = ("ate_sim3_m", "ate_se3_m", "mpe_pct", "normalized_ape_pct", "rpe_trans_m", "rpe_rot_deg")


def _print_metrics_table(rows: dict[str, dict[str, dict[str, float]]], scale_source: str) -> None:
    """``rows``: sequence -> method -> metrics."""
    print(
        f"translation scale: {scale_source}; ATE after Sim(3)/SE(3) Umeyama; MPE = thesis eq. 2.3-2.5 and "
        "RPE, delta 1 frame, "
        + ("no alignment (metric steps)" if scale_source == "ground_truth" else "after Sim(3)")
        + "; normalized_ape = mean APE (Sim(3)) / GT path length (HKU/DEVO 'MPE %/m')"
    )
    _print_method_rows(rows)


def _print_method_rows(rows: dict[str, dict[str, dict[str, float]]]) -> None:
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
    num_bins: int = 15,
    camera: str = "lcam_front",
    frame_rate_hz: float | None = None,
    flow_iters: int | None = None,
    progress: bool = True,
    sequences: Sequence[str] | None = None,
    flow_source: str = "network",
    pose_head: str = "auto",
) -> dict[str, dict[str, float]]:
    """Run TartanEVO over every sequence under ``data``; write TUM trajectories, metrics and plots.

    ``sequences`` restricts the run to those sequence names (all must exist under ``data``).
    ``flow_source="ground_truth"`` feeds the sequences' ground-truth flow to the pose head (the
    thesis' stage-1 setting); ``pose_head`` ``"auto"`` then takes the checkpoint's stage-1 head when
    it has one (else its stage-2 head), and for network flow always the stage-2 head. metrics.json
    and the printed table say which flow and which head were used.
    """
    import torch

    from evo_toolkit.data.datasets.tartanair import TartanAirV2
    from evo_toolkit.lit.odometry_module import baseline_metrics, trajectory_metrics, write_odometry_outputs
    from evo_toolkit.odometry import default_checkpoint, load_tartanevo_for, run_odometry
    from evo_toolkit.trajectory import constant_velocity_trajectory, zero_motion_trajectory
    from evo_toolkit.viz import plot_trajectories

    ckpt = checkpoint or default_checkpoint()
    model, _, pose_head = load_tartanevo_for(ckpt, flow_source, pose_head, flow_iters=flow_iters)  # type: ignore[arg-type]
    model.to(torch.device(device))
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
    for name, samples in _group_by_sequence(dataset).items():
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
        _print_metrics_table(table, scale_source)
    print(f"written: {out} (TUM trajectories, metrics.json, *_trajectory.png, *_vs_baselines.png)")
    return metrics


def _cmd_odometry(ns: argparse.Namespace) -> int:
    run_odometry_command(
        ns.data,
        ns.checkpoint,
        ns.output,
        scale=ns.scale,
        device=ns.device,
        num_bins=ns.num_bins,
        camera=ns.camera,
        frame_rate_hz=ns.frame_rate_hz,
        flow_iters=ns.flow_iters,
        flow_source=ns.flow_source,
        pose_head=ns.pose_head,
    )
    return 0


def _add_odometry(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "odometry", help="run TartanEVO over an event sequence: trajectory (TUM), metrics, plots"
    )
    p.add_argument(
        "--data", required=True, help="a sequence folder, or a root holding several (TartanAir-v2 style)"
    )
    p.add_argument(
        "--checkpoint",
        default=None,
        help="TartanEVO checkpoint (save_tartanevo file or stage-2 PoseModule .ckpt); "
        "default: the small checkpoint shipped with the package",
    )
    p.add_argument("--output", default="outputs/odometry")
    p.add_argument(
        "--scale",
        choices=["gt", "network"],
        default="gt",
        help="translation length from ground truth (TartanVO's protocol) or the network's own",
    )
    p.add_argument("--device", default="cpu")
    p.add_argument("--num-bins", type=int, default=15)
    p.add_argument("--camera", default="lcam_front")
    p.add_argument(
        "--frame-rate-hz", type=float, default=None, help="for TartanAir-v2 folders without timestamps"
    )
    p.add_argument("--flow-iters", type=int, default=None)
    p.add_argument(
        "--flow-source",
        choices=FLOW_SOURCES,
        default="network",
        help="network: TartanEVO end to end; ground_truth: the sequences' ground-truth flow into the pose "
        "head (the thesis' stage-1 setting: measures the pose head alone)",
    )
    p.add_argument(
        "--pose-head",
        choices=POSE_HEAD_CHOICES,
        default="auto",
        help="auto: the stage-1 head (trained on ground-truth flow) for --flow-source ground_truth when "
        "the checkpoint has one, else the stage-2 head",
    )
    p.set_defaults(func=_cmd_odometry)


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
    _print_method_rows({"mean": {k: v for k, v in summary.items() if k != "ratio"}})
    print(
        "TartanEVO / baseline (below 1: TartanEVO better): "
        + ", ".join(f"{k} {v:.2f}" for k, v in summary["ratio"].items())
    )
    from evo_toolkit.formats._io import write_text_atomic

    result = {"sequences": metrics, "summary": summary}
    if gt_flow_metrics is not None:
        result["sequences_gt_flow_stage1"] = gt_flow_metrics
    write_text_atomic(out / "summary.json", json.dumps(result, indent=2))
    print(f"demo outputs: {out}")
    return result


def _cmd_demo(ns: argparse.Namespace) -> int:
    run_demo(
        ns.output,
        height=ns.height,
        width=ns.width,
        duration_s=ns.duration_s,
        seed=ns.seed,
        checkpoint=ns.checkpoint,
        speeds=ns.speed,
        lighting=ns.lighting,
        overwrite=ns.overwrite,
    )
    return 0


def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo", help="the main job on built-in data: simulate -> stats -> TartanEVO odometry -> metrics"
    )
    p.add_argument("--output", default="outputs/demo")
    p.add_argument("--height", type=int, default=120)
    p.add_argument("--width", type=int, default=160)
    p.add_argument("--duration-s", type=float, default=4.0)
    p.add_argument(
        "--seed", type=int, default=7_000_001, help="scene and trajectory seed (held out from training)"
    )
    p.add_argument(
        "--speed",
        nargs="+",
        choices=["slow", "fast", "aggressive"],
        default=list(DEMO_SPEEDS),
        help="one held-out sequence per speed preset (default: slow fast)",
    )
    p.add_argument("--lighting", choices=["bright", "dim", "low_light", "flicker", "hdr"], default="bright")
    p.add_argument(
        "--checkpoint", default=None, help="default: the small checkpoint shipped with the package"
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="re-simulate a demo sequence written earlier with other settings (instead of an error)",
    )
    p.set_defaults(func=_cmd_demo)


def _cmd_evaluate(ns: argparse.Namespace) -> int:
    from evo_toolkit.evaluation import run_evaluation

    overrides = list(ns.set or [])
    if ns.output_dir:
        overrides.append(f"output_dir={ns.output_dir}")
    results = run_evaluation(ns.recipe, overrides)
    for method, table in results.items():
        print(f"== {method}")
        cols = list(next(iter(table.values())).keys())
        print(f"{'sequence':28s} " + " ".join(f"{c:>14s}" for c in cols))
        for seq, row in table.items():
            print(f"{seq:28s} " + " ".join(f"{row.get(c, float('nan')):14.4f}" for c in cols))
    return 0


def _add_evaluate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate", help="run an evaluation recipe: tables (Markdown/CSV/JSON), trajectories, plots"
    )
    p.add_argument("recipe", help="recipes/eval/<name>.yaml")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a recipe field, e.g. --set dataset.init_args.root=/data/mvsec (repeatable)",
    )
    p.add_argument("--output-dir", default=None, help="shortcut for --set output_dir=...")
    p.set_defaults(func=_cmd_evaluate)


def _cmd_export(ns: argparse.Namespace) -> int:
    from evo_toolkit.odometry import load_pose_head, load_tartanevo, save_tartanevo

    model, meta = load_tartanevo(ns.checkpoint)
    heads = meta.pop("pose_heads", [])
    if ns.stage1:
        stage1 = load_pose_head(ns.stage1)
    elif "stage1" in heads:  # re-exporting a file that carries one: keep it
        stage1 = load_tartanevo(ns.checkpoint, pose_head="stage1")[0].pose_head
    else:
        stage1 = None
    if ns.metadata:
        meta = {**meta, **json.loads(Path(ns.metadata).read_text())}
    meta["source_checkpoint"] = Path(ns.checkpoint).name
    if ns.stage1:
        meta["stage1_checkpoint"] = Path(ns.stage1).name
    out = save_tartanevo(model, ns.output, metadata=meta, half=ns.half, stage1_head=stage1)
    n = sum(p.numel() for p in model.parameters())
    print(
        f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB, {n:,} parameters"
        + (" + a stage-1 pose head" if stage1 is not None else "")
        + f", {'float16' if ns.half else 'float32'} weights)"
    )
    return 0


def _add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export", help="turn a stage-2 PoseModule checkpoint into a self-describing TartanEVO file"
    )
    p.add_argument(
        "checkpoint", help="stage-2 PoseModule .ckpt (flow_net.* + pose_head.*) or a TartanEVO file"
    )
    p.add_argument("--output", required=True)
    p.add_argument("--half", action="store_true", help="store float16 weights (half the size)")
    p.add_argument("--metadata", default=None, help="JSON file merged into the stored metadata")
    p.add_argument(
        "--stage1",
        default=None,
        help="stage-1 PoseModule .ckpt whose pose head (trained on ground-truth flow) is stored too, "
        "for `evo-toolkit odometry --flow-source ground_truth`",
    )
    p.set_defaults(func=_cmd_export)


def simulate_tartanair_folder(
    folder: str,
    camera: str = "lcam_front",
    fps_in: float = 10.0,
    sample_rate_hz: float = 1000.0,
    upsample: str = "linear",
    seed: int = 0,
    refractory_us: int = 1000,
    contrast_range: tuple[float, float] = (0.15, 1.0),
    compression: str | None = "blosc-zstd",
) -> Path:
    """Simulate the events of a TartanAir-v2 trajectory folder into ``<folder>/events_<camera>/events.h5``.

    Streams one frame interval at a time (:func:`evo_toolkit.simulation.folder.iter_folder_events`) into
    the atomic DSEC-layout writer; the thresholds are drawn from ``seed`` as for built-in sequences and
    stored, with every other setting, in ``events_<camera>/simulator.json``.
    """
    from tqdm.auto import tqdm

    from evo_toolkit.events.h5 import EventWriter
    from evo_toolkit.simulation.esim import sample_contrast_thresholds
    from evo_toolkit.simulation.folder import FolderFrames, iter_folder_events

    cp, cn = sample_contrast_thresholds(seed, low=contrast_range[0], high=contrast_range[1])
    frames = FolderFrames(folder, camera=camera, fps_in=fps_in)
    height, width = frames.image(0).shape[:2]
    out = Path(folder) / f"events_{camera}" / "events.h5"
    stream = iter_folder_events(
        folder,
        cp=cp,
        cn=cn,
        camera=camera,
        fps_in=fps_in,
        sample_rate_hz=sample_rate_hz,
        upsample=upsample,
        refractory_us=refractory_us,
    )
    with EventWriter(out, height=height, width=width, compression=compression) as w:
        for _, _, ev in tqdm(
            stream, total=len(frames) - 1, desc=f"{Path(folder).name}: events", unit="frame"
        ):
            w.append(ev)
        count = len(w)
    settings = {
        "cp": cp,
        "cn": cn,
        "seed": seed,
        "refractory_us": refractory_us,
        "fps_in": fps_in,
        "sample_rate_hz": sample_rate_hz,
        "upsample": upsample,
        "num_events": count,
    }
    tmp = out.with_name(".simulator.json.tmp")
    tmp.write_text(json.dumps(settings, indent=2))
    tmp.replace(out.with_name("simulator.json"))
    print(
        f"{out}: {count:,} events (Cp={cp:.3f}, Cn={cn:.3f}, {upsample} upsampling to {sample_rate_hz:g} Hz)"
    )
    return out


def _cmd_simulate_folder(ns: argparse.Namespace) -> int:
    simulate_tartanair_folder(
        ns.folder,
        camera=ns.camera,
        fps_in=ns.fps_in,
        sample_rate_hz=ns.sample_rate_hz,
        upsample=ns.upsample,
        seed=ns.seed,
        refractory_us=ns.refractory_us,
        contrast_range=tuple(ns.contrast_range),
        compression=None if ns.no_compression else "blosc-zstd",
    )
    return 0


def _add_simulate_folder(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate-folder", help="simulate events for a TartanAir-v2 trajectory folder's images"
    )
    p.add_argument("folder", help="trajectory folder with image_<camera>/ (and depth/poses for reprojection)")
    p.add_argument("--camera", default="lcam_front")
    p.add_argument("--fps-in", type=float, default=10.0, help="frame rate when there is no timestamps file")
    p.add_argument("--sample-rate-hz", type=float, default=1000.0)
    p.add_argument("--upsample", choices=["none", "linear", "reprojection"], default="linear")
    p.add_argument("--seed", type=int, default=0, help="draws Cp/Cn from the contrast range")
    p.add_argument("--refractory-us", type=int, default=1000)
    p.add_argument("--contrast-range", type=float, nargs=2, default=[0.15, 1.0], metavar=("LOW", "HIGH"))
    p.add_argument("--no-compression", action="store_true")
    p.set_defaults(func=_cmd_simulate_folder)


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate", help="write a simulated event dataset (TartanAir-v2-style folders + events.h5)"
    )
    p.add_argument("--output", required=True, help="dataset root to write (finished sequences are reused)")
    p.add_argument("--num-sequences", type=int, default=4)
    p.add_argument("--duration-s", type=float, default=2.0)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--fov-deg", type=float, default=90.0)
    p.add_argument(
        "--render-rate-hz", type=float, default=1000.0, help="simulator frame sampling (thesis: 1 kHz)"
    )
    p.add_argument("--gt-rate-hz", type=float, default=10.0, help="ground-truth rate (flow, depth, poses)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--prefix", default="seq")
    p.add_argument(
        "--speeds", nargs="+", default=["slow", "fast", "aggressive"], choices=["slow", "fast", "aggressive"]
    )
    p.add_argument(
        "--lightings",
        nargs="+",
        default=["bright", "dim", "low_light", "flicker", "hdr"],
        choices=["bright", "dim", "low_light", "flicker", "hdr"],
    )
    p.add_argument("--contrast-range", type=float, nargs=2, default=[0.15, 1.0], metavar=("LOW", "HIGH"))
    p.add_argument("--refractory-us", type=int, default=1000)
    p.add_argument("--log-eps", type=float, default=1e-3)
    p.add_argument("--threshold-sigma", type=float, default=0.0)
    p.add_argument("--shot-noise-rate-hz", type=float, default=0.0)
    p.add_argument("--hot-pixel-fraction", type=float, default=0.0)
    p.add_argument("--leak-rate-hz", type=float, default=0.0)
    p.add_argument("--no-compression", action="store_true", help="write events.h5 without Blosc")
    p.add_argument("--accelerator", default="cpu", help="Lightning accelerator (cpu, gpu, auto)")
    p.add_argument("--devices", default="1", help="Lightning devices (int, list or 'auto')")
    p.add_argument("--strategy", default="auto", help="Lightning strategy (e.g. ddp to shard sequences)")
    p.add_argument("--num-nodes", type=int, default=1)
    p.set_defaults(func=_cmd_simulate)


def _add_stats(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "stats", help="dataset statistics: events/px/s, event rate, flow magnitude (JSON + plots)"
    )
    p.add_argument(
        "root",
        nargs="+",
        help="dataset root(s) (searched for events_<camera>/events.h5); "
        "several roots are overlaid in one distribution plot",
    )
    p.add_argument("--labels", nargs="+", default=None, help="one label per root (default: folder names)")
    p.add_argument("--output", default=None, help="where stats.json and plots go (default ROOT/stats)")
    p.add_argument("--camera", default="lcam_front")
    p.set_defaults(func=_cmd_stats)


def _add_check_data(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check-data", help="say which datasets and files a data root holds, and what is missing"
    )
    p.add_argument("root")
    p.set_defaults(func=_cmd_check_data)


def _cmd_traj_metrics(ns: argparse.Namespace) -> int:
    from evo_toolkit.jobs.traj_metrics import format_report, run_traj_metrics

    report = run_traj_metrics(
        ns.ref,
        ns.est,
        ref_format=ns.ref_format,
        est_format=ns.est_format,
        ref_times=ns.ref_times,
        est_times=ns.est_times,
        align=ns.align,
        correct_scale=ns.correct_scale,
        delta=ns.delta,
        delta_unit=ns.delta_unit,
        all_pairs=ns.all_pairs,
        pairs_from_reference=ns.pairs_from_reference,
        max_diff_s=ns.max_diff,
        t_offset_s=ns.t_offset,
        strict=ns.strict,
        plot=ns.plot,
        json_path=ns.json,
    )
    for w in report["warnings"]:
        print(f"evo-toolkit traj-metrics: warning: {w}", file=sys.stderr)
    print("\n".join(line for line in format_report(report).splitlines() if not line.startswith("warning: ")))
    for key in ("plot", "json"):
        if key in report:
            print(f"wrote {report[key]}")
    return 0


def _add_traj_metrics(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "traj-metrics",
        help="ATE / RPE / MPE / normalised APE of a trajectory file against a reference (as evo)",
        description="Associate two trajectory files by timestamp (nearest, as evo_ape/evo_rpe), align, and "
        "print APE (ATE), RPE (translation, rotation), MPE and normalised APE with rmse, mean, median, std, "
        "min, max and sse. Formats: TUM, KITTI (+ times.txt), EuRoC ground-truth CSV.",
    )
    p.add_argument("ref", help="reference (ground-truth) trajectory file")
    p.add_argument("est", help="estimated trajectory file")
    fmts = ("auto", "tum", "kitti", "euroc")
    p.add_argument("--ref-format", choices=fmts, default="auto", help="format of REF (default: detect)")
    p.add_argument("--est-format", choices=fmts, default="auto", help="format of EST (default: detect)")
    p.add_argument("--ref-times", default=None, help="KITTI times.txt of REF (seconds, one per line)")
    p.add_argument("--est-times", default=None, help="KITTI times.txt of EST")
    p.add_argument(
        "--align", choices=("se3", "sim3", "none"), default="se3", help="Umeyama alignment (evo -a / -as)"
    )
    p.add_argument(
        "--correct-scale", action="store_true", help="also fit a scale: se3 -> sim3, none -> scale only"
    )
    p.add_argument("--delta", type=float, default=1, help="RPE pair distance (default 1)")
    p.add_argument("--delta-unit", choices=("frames", "m"), default="frames", help="unit of --delta")
    p.add_argument("--all-pairs", action="store_true", help="RPE over all pairs, not consecutive ones")
    p.add_argument("--pairs-from-reference", action="store_true", help="choose RPE pairs on the reference")
    p.add_argument("--max-diff", type=float, default=0.01, help="association: largest time difference, s")
    p.add_argument("--t-offset", type=float, default=0.0, help="added to EST's timestamps, s (default 0)")
    p.add_argument("--strict", action="store_true", help="fail on repeated or decreasing timestamps")
    p.add_argument("--plot", default=None, help="write a figure of trajectories and errors (PNG)")
    p.add_argument("--json", default=None, help="write the numbers as JSON")
    p.set_defaults(func=_cmd_traj_metrics)


def _cmd_convert(ns: argparse.Namespace) -> int:
    from evo_toolkit.jobs.convert import convert_events

    options = {k: v for k, v in (("topic", ns.topic), ("encoding", ns.encoding)) if v is not None}
    if ns.time_unit is not None:
        options["time_unit"] = ns.time_unit
    r = convert_events(
        ns.input,
        ns.output,
        height=ns.height,
        width=ns.width,
        t_start_us=ns.t_start,
        t_end_us=ns.t_end,
        compression=None if ns.no_compression else "blosc-zstd",
        overwrite=ns.overwrite,
        **options,
    )
    print(
        f"{r['output']}: {r['num_events']:,} events from a {r['format']} file, "
        f"{r['height']}x{r['width']} (height x width), t_offset {r['t_offset_us']} µs"
    )
    return 0


def _add_convert(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "convert",
        help="a camera recording (Prophesee RAW/DAT, AEDAT4, ROS 1/2 bag, text/CSV) -> DSEC-layout events.h5",
    )
    p.add_argument("input", help=".raw, .dat, .aedat4, .bag, ROS 2 bag folder / .db3 / .mcap, .txt, .csv")
    p.add_argument("output", help="the events.h5 to write (atomic: a temporary file renamed at the end)")
    p.add_argument("--height", type=int, default=None, help="sensor height, when the file does not state it")
    p.add_argument("--width", type=int, default=None, help="sensor width, when the file does not state it")
    p.add_argument("--t-start", type=int, default=None, help="first µs to keep (the recording's clock)")
    p.add_argument("--t-end", type=int, default=None, help="keep events before this µs")
    p.add_argument("--topic", default=None, help="ROS bags: the event topic (default: the only one)")
    p.add_argument("--encoding", default=None, help="RAW files without a format header: evt2, evt21, evt3")
    p.add_argument(
        "--time-unit", choices=["auto", "s", "ms", "us", "ns"], default=None, help="text/CSV: unit of t"
    )
    p.add_argument("--no-compression", action="store_true", help="write events.h5 without Blosc")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.set_defaults(func=_cmd_convert)


TOOL_PARSERS: list[Callable[[argparse._SubParsersAction], None]] = [
    _add_simulate,
    _add_simulate_folder,
    _add_stats,
    _add_check_data,
    _add_odometry,
    _add_demo,
    _add_evaluate,
    _add_export,
    _add_traj_metrics,
    _add_convert,
]


def build_parser() -> argparse.ArgumentParser:
    """The parser of the tool subcommands (the Lightning ones are parsed by LightningCLI)."""
    parser = argparse.ArgumentParser(
        prog="evo-toolkit",
        description="Deep-learning odometry with event cameras (TartanEVO). Lightning subcommands: "
        + ", ".join(LIGHTNING_COMMANDS)
        + " (e.g. `evo-toolkit fit --config recipes/flow/pretrain_eraft_small.yaml`; "
        "`evo-toolkit fit --help`).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in TOOL_PARSERS:
        add(sub)
    for name in LIGHTNING_COMMANDS:
        sub.add_parser(
            name,
            help=f"LightningCLI {name} (recipes: --config FILE; see `evo-toolkit {name} --help`)",
            add_help=False,
        )
    return parser


def _user_error(e: BaseException) -> BaseException | None:
    """The first missing-file or toolkit error in ``e``'s cause/context chain (``None``: none there)."""
    seen: set[int] = set()
    cur: BaseException | None = e
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, (FileNotFoundError, EvoToolkitError)):
            return cur
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``evo-toolkit`` console script."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in LIGHTNING_COMMANDS:
        try:
            _lightning_cli(args if argv is not None else None)
        except Exception as e:
            # a missing data folder or checkpoint, a checkpoint that does not match: a message, not a
            # traceback. jsonargparse wraps errors raised while it instantiates the model, so the
            # cause chain is searched; anything else keeps its traceback (it is a bug to report).
            cause = _user_error(e)
            if cause is None:
                raise
            print(f"evo-toolkit {args[0]}: error: {cause}", file=sys.stderr)
            return 2
        return 0
    parser = build_parser()
    ns = parser.parse_args(args)
    if ns.command is None:
        parser.print_help()
        return 2
    try:
        return int(ns.func(ns) or 0)
    except (FileNotFoundError, ValueError, EvoToolkitError) as e:
        print(f"evo-toolkit {ns.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
