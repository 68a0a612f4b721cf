"""``evo-toolkit``: the command line (argument parsing only; the jobs live in :mod:`evo_toolkit.jobs`).

* ``fit``, ``validate``, ``test``, ``predict``: :class:`~evo_toolkit.lit.cli.EvoCLI`, a ``LightningCLI``
  over the toolkit's LightningModules / LightningDataModules, driven by recipe YAML files
  (``--config recipes/...yaml``, repeatable) and ``--key value`` overrides.
* The tools (``simulate``, ``stats``, ``odometry``, ``demo``, ``evaluate``, ``convert``, ...): :data:`TOOLS`
  names each one's job in :mod:`evo_toolkit.jobs` and the function declaring its arguments.

This module imports neither torch nor Lightning: :func:`main` imports a job only when it runs, so
``--help`` and argument errors answer at once.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["build_parser", "main"]  # EvoCLI, run_demo, ...: moved, still importable (see _MOVED)

LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")
#: Copies of ``evo_toolkit.odometry.FLOW_SOURCES`` / ``POSE_HEAD_CHOICES`` (no model import; a test checks).
FLOW_SOURCES = ("network", "ground_truth")
POSE_HEAD_CHOICES = ("auto", "stage2", "stage1", "geometric")
SPEEDS = ("slow", "fast", "aggressive")
LIGHTINGS = ("bright", "dim", "low_light", "flicker", "hdr")
Parser = argparse.ArgumentParser

#: Names that used to live here, now in the jobs (still importable from ``evo_toolkit.cli``, lazily).
_MOVED = {"EvoCLI": "evo_toolkit.lit.cli", "simulate_tartanair_folder": "evo_toolkit.jobs.simulate_folder"}
_MOVED |= dict.fromkeys(("run_demo", "demo_summary", "DEMO_SPEEDS"), "evo_toolkit.jobs.demo")
_MOVED |= dict.fromkeys(("run_odometry_command", "METRIC_COLUMNS"), "evo_toolkit.jobs.odometry")


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# Aligned by hand below: one statement an option, its help continued under it (not a line a keyword).
# fmt: off
# ---------------------------------------------------------------- options shared by several tools
def _add_simulator_settings(p: Parser) -> None:
    p.add_argument("--contrast-range", type=float, nargs=2, default=[0.15, 1.0], metavar=("LOW", "HIGH"))
    p.add_argument("--refractory-us", type=int, default=1000)
    _add_compression(p)


def _add_compression(p: Parser) -> None:
    p.add_argument("--no-compression", dest="compression", action="store_const", const=None,
                   default="blosc-zstd", help="write events.h5 without Blosc")


def _add_recording_window(p: Parser | argparse._ArgumentGroup, used: str) -> None:
    """The sensor size (when the file does not state it) and the span of a recording ``used``, in µs."""
    p.add_argument("--height", type=int, help="sensor height, when the file does not state it")
    p.add_argument("--width", type=int, help="sensor width, when the file does not state it")
    p.add_argument("--t-start", type=int, help=f"first µs {used} (the recording's clock)")
    p.add_argument("--t-end", type=int, help=f"events before this µs are {used}")


# ------------------------------------------------------------------------------------------ tools
def _simulate(p: Parser) -> None:
    p.add_argument("--output", required=True, help="dataset root to write (finished sequences are reused)")
    p.add_argument("--num-sequences", type=int, default=4)
    p.add_argument("--duration-s", type=float, default=2.0)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--fov-deg", type=float, default=90.0)
    p.add_argument("--render-rate-hz", type=float, default=1000.0,
                   help="simulator frame sampling (thesis: 1 kHz)")
    p.add_argument("--gt-rate-hz", type=float, default=10.0, help="ground-truth rate (flow, depth, poses)")
    p.add_argument("--sampling", choices=["fixed", "adaptive"], default="fixed",
                   help="fixed: render every 1/render-rate (thesis); adaptive: only as often as pixels "
                   "move --max-displacement-px (vid2e's criterion, from the exact depth and poses)")
    p.add_argument("--max-displacement-px", type=float, default=1.0, help="adaptive sampling bound")
    p.add_argument("--keyframe-displacement-px", type=float,
                   help="adaptive: render key frames this far apart and re-project the samples in between")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--prefix", default="seq")
    p.add_argument("--speeds", nargs="+", default=list(SPEEDS), choices=SPEEDS)
    p.add_argument("--lightings", nargs="+", default=list(LIGHTINGS), choices=LIGHTINGS)
    _add_simulator_settings(p)
    for name in ("--threshold-sigma", "--shot-noise-rate-hz", "--hot-pixel-fraction", "--leak-rate-hz"):
        p.add_argument(name, type=float, default=0.0)
    p.add_argument("--log-eps", type=float, default=1e-3)
    p.add_argument("--accelerator", default="cpu", help="Lightning accelerator (cpu, gpu, auto)")
    p.add_argument("--devices", default="1", help="Lightning devices (int, list or 'auto')")
    p.add_argument("--strategy", default="auto", help="Lightning strategy (e.g. ddp to shard sequences)")
    p.add_argument("--num-nodes", type=int, default=1)


def _simulate_folder(p: Parser) -> None:
    p.add_argument("folder", help="trajectory folder with image_<camera>/ (and depth/poses for reprojection)")
    p.add_argument("--camera", default="lcam_front")
    p.add_argument("--fps-in", type=float, default=10.0, help="frame rate when there is no timestamps file")
    p.add_argument("--sample-rate-hz", type=float, default=1000.0)
    p.add_argument("--upsample", choices=["none", "linear", "reprojection"], default="linear")
    p.add_argument("--seed", type=int, default=0, help="draws Cp/Cn from the contrast range")
    _add_simulator_settings(p)


def _stats(p: Parser) -> None:
    p.add_argument("roots", metavar="root", nargs="+",
                   help="dataset root(s) (searched for events_<camera>/events.h5); "
                   "several roots are overlaid in one distribution plot")
    p.add_argument("--labels", nargs="+", help="one label per root (default: folder names)")
    p.add_argument("--output", help="where stats.json and plots go (default ROOT/stats)")
    p.add_argument("--camera", default="lcam_front")


def _check_data(p: Parser) -> None:
    p.add_argument("root")


def _odometry(p: Parser) -> None:
    p.add_argument("--data", required=True,
                   help="a sequence folder, or a root holding several (TartanAir-v2 style); or a camera "
                   "recording (.raw, .dat, .aedat4, .bag, ROS 2 bag, .txt, .csv) or an events.h5: then "
                   "--intrinsics is needed")
    p.add_argument("--checkpoint",
                   help="TartanEVO checkpoint (save_tartanevo file or stage-2 PoseModule .ckpt); "
                   "default: the small checkpoint shipped with the package")
    p.add_argument("--output", default="outputs/odometry")
    p.add_argument("--scale", choices=["gt", "network"], default="gt",
                   help="translation length from ground truth (TartanVO's protocol) or the network's own")
    p.add_argument("--device", default="cpu")
    p.add_argument("--num-bins", type=int, help="default: the checkpoint's (checked)")
    p.add_argument("--camera", default="lcam_front")
    p.add_argument("--frame-rate-hz", type=float, help="for TartanAir-v2 folders without timestamps")
    p.add_argument("--flow-iters", type=int)
    p.add_argument("--flow-source", choices=FLOW_SOURCES, default="network",
                   help="network: TartanEVO end to end; ground_truth: the sequences' ground-truth flow into "
                   "the pose head (the thesis' stage-1 setting: measures the pose head alone)")
    p.add_argument("--pose-head", choices=POSE_HEAD_CHOICES, default="geometric",
                   help="geometric (default): two-view geometry on the flow, no learned pose weights; auto: "
                   "the learned stage-1 head (trained on ground-truth flow) for --flow-source ground_truth "
                   "when the checkpoint has one, else the learned stage-2 head (the thesis' TartanEVO)")
    g = p.add_argument_group("camera recordings (--data FILE; no ground truth: scale from the network)")
    g.add_argument("--intrinsics", type=float, nargs=4, metavar=("FX", "FY", "CX", "CY"))
    _add_recording_window(g, "used")


def _demo(p: Parser) -> None:
    p.add_argument("--output", default="outputs/demo")
    p.add_argument("--height", type=int, default=120)
    p.add_argument("--width", type=int, default=160)
    p.add_argument("--duration-s", type=float, default=4.0)
    p.add_argument("--seed", type=int, default=7_000_001,
                   help="scene and trajectory seed (held out from training)")
    p.add_argument("--speed", dest="speeds", nargs="+", choices=SPEEDS, default=["slow", "fast"],
                   help="one held-out sequence per speed preset (default: slow fast)")
    p.add_argument("--lighting", choices=LIGHTINGS, default="bright")
    p.add_argument("--checkpoint", help="default: the small checkpoint shipped with the package")
    p.add_argument("--overwrite", action="store_true", help="re-simulate a demo sequence written earlier "
                   "with other settings (instead of an error)")
    p.add_argument("--pose-head", choices=("geometric", "stage2"), default="geometric",
                   help="pose head of the default configuration (geometric: two-view solver on the flow; "
                   "stage2: the thesis' learned head, which always runs beside it)")


def _evaluate(p: Parser) -> None:
    p.add_argument("recipe", help="recipes/eval/<name>.yaml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a recipe field, e.g. --set dataset.init_args.root=/data/mvsec (repeatable)")
    p.add_argument("--output-dir", help="shortcut for --set output_dir=...")


def _export(p: Parser) -> None:
    p.add_argument("checkpoint",
                   help="stage-2 PoseModule .ckpt (flow_net.* + pose_head.*) or a TartanEVO file")
    p.add_argument("--output", required=True)
    p.add_argument("--half", action="store_true", help="store float16 weights (half the size)")
    p.add_argument("--metadata", help="JSON file merged into the stored metadata")
    p.add_argument("--stage1",
                   help="stage-1 PoseModule .ckpt whose pose head (trained on ground-truth flow) is stored "
                   "too, for `evo-toolkit odometry --flow-source ground_truth`")


def _traj_metrics(p: Parser) -> None:
    p.description = ("Associate two trajectory files by timestamp (nearest, as evo_ape/evo_rpe), align, and "
                     "print APE (ATE), RPE (translation, rotation), MPE and normalised APE with rmse, mean, "
                     "median, std, min, max and sse. Formats: TUM, KITTI (+ times.txt), EuRoC "
                     "ground-truth CSV.")
    p.add_argument("ref", help="reference (ground-truth) trajectory file")
    p.add_argument("est", help="estimated trajectory file")
    fmts = ("auto", "tum", "kitti", "euroc")
    p.add_argument("--ref-format", choices=fmts, default="auto", help="format of REF (default: detect)")
    p.add_argument("--est-format", choices=fmts, default="auto", help="format of EST (default: detect)")
    p.add_argument("--ref-times", help="KITTI times.txt of REF (seconds, one per line)")
    p.add_argument("--est-times", help="KITTI times.txt of EST")
    p.add_argument("--align", choices=("se3", "sim3", "none"), default="se3",
                   help="Umeyama alignment (evo -a / -as)")
    p.add_argument("--correct-scale", action="store_true",
                   help="also fit a scale: se3 -> sim3, none -> scale only")
    p.add_argument("--delta", type=float, default=1, help="RPE pair distance (default 1)")
    p.add_argument("--delta-unit", choices=("frames", "m"), default="frames", help="unit of --delta")
    p.add_argument("--all-pairs", action="store_true", help="RPE over all pairs, not consecutive ones")
    p.add_argument("--pairs-from-reference", action="store_true", help="choose RPE pairs on the reference")
    p.add_argument("--max-diff", type=float, default=0.01, help="association: largest time difference, s")
    p.add_argument("--t-offset", type=float, default=0.0, help="added to EST's timestamps, s (default 0)")
    p.add_argument("--strict", action="store_true", help="fail on repeated or decreasing timestamps")
    p.add_argument("--plot", help="write a figure of trajectories and errors (PNG)")
    p.add_argument("--json", help="write the numbers as JSON")


def _convert(p: Parser) -> None:
    p.add_argument("input", help=".raw, .dat, .aedat4, .bag, ROS 2 bag folder / .db3 / .mcap, .txt, .csv")
    p.add_argument("output", help="the events.h5 to write (atomic: a temporary file renamed at the end)")
    _add_recording_window(p, "kept")
    p.add_argument("--topic", help="ROS bags: the event topic (default: the only one)")
    p.add_argument("--encoding", help="RAW files without a format header: evt2, evt21, evt3")
    p.add_argument("--time-unit", choices=["auto", "s", "ms", "us", "ns"], help="text/CSV: unit of t")
    _add_compression(p)
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")


#: The tools in ``--help`` order: name -> (job ``"module.function"`` in :mod:`evo_toolkit.jobs`, the
#: function declaring its arguments, its help). :func:`main` imports the job's module when it runs.
TOOLS: dict[str, tuple[str, Callable[[Parser], None], str]] = {
    "simulate": ("simulate.simulate_command", _simulate,
                 "write a simulated event dataset (TartanAir-v2-style folders + events.h5)"),
    "simulate-folder": ("simulate_folder.simulate_tartanair_folder", _simulate_folder,
                        "simulate events for a TartanAir-v2 trajectory folder's images"),
    "stats": ("stats.stats_command", _stats,
              "dataset statistics: events/px/s, event rate, flow magnitude (JSON + plots)"),
    "check-data": ("check_data.check_data_command", _check_data,
                   "say which datasets and files a data root holds, and what is missing"),
    "odometry": ("camera_odometry.run_odometry_any", _odometry,
                 "run TartanEVO over an event sequence: trajectory (TUM), metrics, plots"),
    "demo": ("demo.run_demo", _demo,
             "the main job on built-in data: simulate -> stats -> TartanEVO odometry -> metrics"),
    "evaluate": ("evaluate.evaluate_command", _evaluate,
                 "run an evaluation recipe: tables (Markdown/CSV/JSON), trajectories, plots"),
    "export": ("export.export_command", _export,
               "turn a stage-2 PoseModule checkpoint into a self-describing TartanEVO file"),
    "traj-metrics": ("traj_metrics.traj_metrics_command", _traj_metrics,
                     "ATE / RPE / MPE / normalised APE of a trajectory file against a reference (as evo)"),
    "convert": ("convert.convert_command", _convert, "a camera recording (Prophesee RAW/DAT, AEDAT4, "
                "ROS 1/2 bag, text/CSV) -> DSEC-layout events.h5"),
}


def build_parser() -> argparse.ArgumentParser:
    """The parser of the tool subcommands (the Lightning ones are parsed by LightningCLI)."""
    parser = argparse.ArgumentParser(prog="evo-toolkit", description=(
        "Deep-learning odometry with event cameras (TartanEVO). Lightning subcommands: "
        f"{', '.join(LIGHTNING_COMMANDS)} (e.g. `evo-toolkit fit --config "
        "recipes/flow/pretrain_eraft_small.yaml`; `evo-toolkit fit --help`)."))
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (job, add_arguments, summary) in TOOLS.items():
        p = sub.add_parser(name, help=summary)
        p.set_defaults(job=tuple(f"evo_toolkit.jobs.{job}".rsplit(".", 1)))  # (module, function)
        add_arguments(p)
    for name in LIGHTNING_COMMANDS:
        summary = f"LightningCLI {name} (recipes: --config FILE; see `evo-toolkit {name} --help`)"
        sub.add_parser(name, help=summary, add_help=False)
    return parser
# fmt: on


def _run_tool(ns: argparse.Namespace) -> int:
    """Call the subcommand's job with the parsed arguments; an ``int`` result is the exit status."""
    module, function = ns.job
    kwargs = {k: v for k, v in vars(ns).items() if k not in ("command", "job")}
    result = getattr(importlib.import_module(module), function)(**kwargs)
    return result if isinstance(result, int) and not isinstance(result, bool) else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``evo-toolkit`` console script."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in LIGHTNING_COMMANDS:
        from evo_toolkit.lit.cli import main as lightning_main

        # ``None``: LightningCLI reads sys.argv itself (given sys.argv[1:] too, it warns about both)
        return lightning_main(args if argv is not None else None)
    parser = build_parser()
    ns = parser.parse_args(args)
    if ns.command is None:
        parser.print_help()
        return 2
    try:
        return _run_tool(ns)
    except Exception as e:  # a missing file, a bad value: a message; anything else is a bug (traceback)
        from evo_toolkit.utils.errors import EvoToolkitError

        if not isinstance(e, (FileNotFoundError, ValueError, EvoToolkitError)):
            raise
        print(f"evo-toolkit {ns.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
