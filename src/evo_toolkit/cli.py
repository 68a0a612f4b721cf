"""``evo-toolkit``: the command line (argument parsing only; the jobs live in :mod:`evo_toolkit.jobs`).

Two families of subcommands:

* Lightning (``fit``, ``validate``, ``test``, ``predict``): :class:`~evo_toolkit.lit.cli.EvoCLI`, a
  ``LightningCLI`` over any LightningModule / LightningDataModule of the toolkit, driven by recipe
  YAML files (``--config recipes/...yaml``, repeatable) and ``--key value`` overrides.
* Tools: ``simulate`` (write a simulated dataset), ``simulate-folder`` (events for an image folder),
  ``stats`` (dataset statistics and plots), ``check-data`` (what a data root holds), ``odometry``
  (run TartanEVO over a sequence), ``evaluate`` (run an evaluation recipe), ``export`` (a
  checkpoint -> a TartanEVO file), ``demo`` (the main job on built-in data), ``traj-metrics``
  (two trajectory files compared), ``convert`` (a camera recording -> events.h5).

This module imports neither torch nor Lightning: a tool subcommand names its job as
``(module, function)`` and :func:`main` imports it only when it runs, so ``--help`` and argument
errors answer at once.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["build_parser", "main"]  # EvoCLI, run_demo, ...: moved, still importable (see _MOVED)

LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")
#: Copies of :data:`evo_toolkit.odometry.FLOW_SOURCES` / ``POSE_HEAD_CHOICES`` for the parser (this
#: module imports no model code at start-up; a test keeps them equal).
FLOW_SOURCES = ("network", "ground_truth")
POSE_HEAD_CHOICES = ("auto", "stage2", "stage1", "geometric")
SPEEDS = ("slow", "fast", "aggressive")
LIGHTINGS = ("bright", "dim", "low_light", "flicker", "hdr")

#: Names that used to live here, now in the jobs (still importable from ``evo_toolkit.cli``, lazily).
_MOVED = {"EvoCLI": "evo_toolkit.lit.cli", "simulate_tartanair_folder": "evo_toolkit.jobs.simulate_folder"}
_MOVED |= dict.fromkeys(("run_demo", "demo_summary", "DEMO_SPEEDS"), "evo_toolkit.jobs.demo")
_MOVED |= dict.fromkeys(("run_odometry_command", "METRIC_COLUMNS"), "evo_toolkit.jobs.odometry")


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _job(p: argparse.ArgumentParser, module: str, function: str) -> None:
    """Make subcommand ``p`` call ``evo_toolkit.jobs.<module>.<function>(**parsed arguments)``."""
    p.set_defaults(job=(f"evo_toolkit.jobs.{module}", function))


# ------------------------------------------------------------------------------------------ tools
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
    p.add_argument(
        "--sampling",
        choices=["fixed", "adaptive"],
        default="fixed",
        help="fixed: render every 1/render-rate (thesis); adaptive: only as often as pixels move "
        "--max-displacement-px (vid2e's criterion, from the exact depth and poses)",
    )
    p.add_argument("--max-displacement-px", type=float, default=1.0, help="adaptive sampling bound")
    p.add_argument(
        "--keyframe-displacement-px",
        type=float,
        default=None,
        help="adaptive: render key frames this far apart and re-project the samples in between",
    )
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
    _job(p, "simulate", "simulate_command")


def _add_simulator_settings(p: argparse.ArgumentParser) -> None:
    p.add_argument("--contrast-range", type=float, nargs=2, default=[0.15, 1.0], metavar=("LOW", "HIGH"))
    p.add_argument("--refractory-us", type=int, default=1000)
    p.add_argument(
        "--no-compression",
        dest="compression",
        action="store_const",
        const=None,
        default="blosc-zstd",
        help="write events.h5 without Blosc",
    )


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
    _add_simulator_settings(p)
    _job(p, "simulate_folder", "simulate_tartanair_folder")


def _add_stats(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "stats", help="dataset statistics: events/px/s, event rate, flow magnitude (JSON + plots)"
    )
    p.add_argument(
        "roots",
        metavar="root",
        nargs="+",
        help="dataset root(s) (searched for events_<camera>/events.h5); "
        "several roots are overlaid in one distribution plot",
    )
    p.add_argument("--labels", nargs="+", default=None, help="one label per root (default: folder names)")
    p.add_argument("--output", default=None, help="where stats.json and plots go (default ROOT/stats)")
    p.add_argument("--camera", default="lcam_front")
    _job(p, "stats", "stats_command")


def _add_check_data(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check-data", help="say which datasets and files a data root holds, and what is missing"
    )
    p.add_argument("root")
    _job(p, "check_data", "check_data_command")


def _add_odometry(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "odometry", help="run TartanEVO over an event sequence: trajectory (TUM), metrics, plots"
    )
    p.add_argument(
        "--data",
        required=True,
        help="a sequence folder, or a root holding several (TartanAir-v2 style); or a camera recording "
        "(.raw, .dat, .aedat4, .bag, ROS 2 bag, .txt, .csv) or an events.h5: then --intrinsics is needed",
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
    p.add_argument("--num-bins", type=int, default=None, help="default: the checkpoint's (checked)")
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
        default="geometric",
        help="geometric (default): two-view geometry on the flow, no learned pose weights; auto: the "
        "learned stage-1 head (trained on ground-truth flow) for --flow-source ground_truth when the "
        "checkpoint has one, else the learned stage-2 head (the thesis' TartanEVO)",
    )
    g = p.add_argument_group("camera recordings (--data FILE; no ground truth: scale from the network)")
    g.add_argument("--intrinsics", type=float, nargs=4, default=None, metavar=("FX", "FY", "CX", "CY"))
    g.add_argument("--height", type=int, default=None, help="sensor height, if the file does not state it")
    g.add_argument("--width", type=int, default=None, help="sensor width, if the file does not state it")
    g.add_argument("--t-start", type=int, default=None, help="first µs used (the recording's clock)")
    g.add_argument("--t-end", type=int, default=None, help="last µs used")
    _job(p, "camera_odometry", "run_odometry_any")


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
        dest="speeds",
        nargs="+",
        choices=SPEEDS,
        default=["slow", "fast"],
        help="one held-out sequence per speed preset (default: slow fast)",
    )
    p.add_argument("--lighting", choices=LIGHTINGS, default="bright")
    p.add_argument(
        "--checkpoint", default=None, help="default: the small checkpoint shipped with the package"
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="re-simulate a demo sequence written earlier with other settings (instead of an error)",
    )
    p.add_argument(
        "--pose-head",
        choices=("geometric", "stage2"),
        default="geometric",
        help="pose head of the default configuration (geometric: two-view solver on the flow; "
        "stage2: the thesis' learned head, which always runs beside it)",
    )
    _job(p, "demo", "run_demo")


def _add_evaluate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate", help="run an evaluation recipe: tables (Markdown/CSV/JSON), trajectories, plots"
    )
    p.add_argument("recipe", help="recipes/eval/<name>.yaml")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a recipe field, e.g. --set dataset.init_args.root=/data/mvsec (repeatable)",
    )
    p.add_argument("--output-dir", default=None, help="shortcut for --set output_dir=...")
    _job(p, "evaluate", "evaluate_command")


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
    _job(p, "export", "export_command")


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
    _job(p, "traj_metrics", "traj_metrics_command")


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
    p.add_argument(
        "--no-compression",
        dest="compression",
        action="store_const",
        const=None,
        default="blosc-zstd",
        help="write events.h5 without Blosc",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    _job(p, "convert", "convert_command")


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
    from evo_toolkit.utils.errors import EvoToolkitError

    seen: set[int] = set()
    cur: BaseException | None = e
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, (FileNotFoundError, EvoToolkitError)):
            return cur
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return None


def _run_tool(ns: argparse.Namespace) -> int:
    """Call the subcommand's job with the parsed arguments; an ``int`` result is the exit status."""
    if hasattr(ns, "func"):  # a subcommand wired to a function directly
        return int(ns.func(ns) or 0)
    module, function = ns.job
    kwargs = {k: v for k, v in vars(ns).items() if k not in ("command", "job")}
    result = getattr(importlib.import_module(module), function)(**kwargs)
    return result if isinstance(result, int) and not isinstance(result, bool) else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``evo-toolkit`` console script."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in LIGHTNING_COMMANDS:
        from evo_toolkit.lit.cli import EvoCLI

        try:
            # ``None``: LightningCLI reads sys.argv itself (passing sys.argv[1:] explicitly makes it
            # warn that both ``args`` and command-line arguments were given)
            EvoCLI(args=args if argv is not None else None)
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
        return _run_tool(ns)
    except Exception as e:
        from evo_toolkit.utils.errors import EvoToolkitError

        if not isinstance(e, (FileNotFoundError, ValueError, EvoToolkitError)):
            raise
        print(f"evo-toolkit {ns.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
