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
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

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
    """


def _lightning_cli(args: Sequence[str]) -> None:
    EvoCLI(
        L.LightningModule,
        L.LightningDataModule,
        subclass_mode_model=True,
        subclass_mode_data=True,
        save_config_kwargs={"overwrite": True},
        args=list(args),
        auto_configure_optimizers=False,
    )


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
        specs, ns.output, settings, accelerator=ns.accelerator, devices=ns.devices, strategy=ns.strategy,
        num_nodes=ns.num_nodes,
    )
    for r in rows:
        state = "reused" if r["skipped"] else "written"
        print(f"{r['name']}: {r['num_events']:,} events, {r['num_frames']} GT frames, "
              f"{r['events_per_pixel_per_s']:.2f} ev/px/s, Cp={r['cp']:.3f} Cn={r['cn']:.3f} ({state})")
    print(f"dataset: {ns.output} (index.json lists the sequences)")
    return 0


def _cmd_stats(ns: argparse.Namespace) -> int:
    from evo_toolkit.simulation.stats import dataset_stats

    out = Path(ns.output) if ns.output else Path(ns.root) / "stats"
    stats = dataset_stats(ns.root, camera=ns.camera, output=out)
    print(f"{'sequence':40s} {'events':>12s} {'ev/px/s':>9s} {'flow mean px':>13s}")
    for s in stats:
        print(f"{s.name:40s} {s.num_events:12,d} {s.events_per_pixel_per_s:9.2f} {s.flow_mean_px:13.2f}")
    print(f"written: {out / 'stats.json'} and plots stats_*.png")
    return 0


def _cmd_check_data(ns: argparse.Namespace) -> int:
    from evo_toolkit.data.check import check_data_root

    report = check_data_root(ns.root)
    print(report.to_text())
    return 0 if report.ok else 1


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="write a simulated event dataset (TartanAir-v2-style folders + events.h5)")
    p.add_argument("--output", required=True, help="dataset root to write (finished sequences are reused)")
    p.add_argument("--num-sequences", type=int, default=4)
    p.add_argument("--duration-s", type=float, default=2.0)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--fov-deg", type=float, default=90.0)
    p.add_argument("--render-rate-hz", type=float, default=1000.0, help="simulator frame sampling (thesis: 1 kHz)")
    p.add_argument("--gt-rate-hz", type=float, default=20.0, help="ground-truth rate (flow, depth, poses)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--prefix", default="seq")
    p.add_argument("--speeds", nargs="+", default=["slow", "fast", "aggressive"],
                   choices=["slow", "fast", "aggressive"])
    p.add_argument("--lightings", nargs="+", default=["bright", "dim", "low_light", "flicker", "hdr"],
                   choices=["bright", "dim", "low_light", "flicker", "hdr"])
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
    p = sub.add_parser("stats", help="dataset statistics: events/px/s, event rate, flow magnitude (JSON + plots)")
    p.add_argument("root", help="dataset root (searched for events_<camera>/events.h5)")
    p.add_argument("--output", default=None, help="where stats.json and plots go (default ROOT/stats)")
    p.add_argument("--camera", default="lcam_front")
    p.set_defaults(func=_cmd_stats)


def _add_check_data(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check-data", help="say which datasets and files a data root holds, and what is missing")
    p.add_argument("root")
    p.set_defaults(func=_cmd_check_data)


TOOL_PARSERS: list[Callable[[argparse._SubParsersAction], None]] = [_add_simulate, _add_stats, _add_check_data]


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
        sub.add_parser(name, help=f"LightningCLI {name} (recipes: --config FILE; see `evo-toolkit {name} --help`)",
                       add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``evo-toolkit`` console script."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in LIGHTNING_COMMANDS:
        _lightning_cli(args)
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
