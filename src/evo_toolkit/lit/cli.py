"""``EvoCLI``: the ``LightningCLI`` of ``evo-toolkit fit|validate|test|predict`` (recipes in ``recipes/``).

A recipe composes the presets of ``recipes/base/`` by naming them (:func:`expand_presets`)::

    presets: [../base/trainer_cpu.yaml, ../base/logger_wandb.yaml]   # relative to the recipe
    trainer:
      max_epochs: 6            # the recipe's own values win over its presets'
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning as L
import yaml
from jsonargparse import Namespace
from lightning.pytorch.cli import LightningCLI

from evo_toolkit.utils.errors import DataFormatError, EvoToolkitError

__all__ = ["PRESETS_KEY", "EvoCLI", "expand_presets", "flow_net_num_bins", "main"]

#: The voxel-grid bins of the datamodule when the model has no voxel flow network to take them from.
DEFAULT_NUM_BINS = 15
#: The recipe key that names the preset files a recipe is composed on (see :func:`expand_presets`).
PRESETS_KEY = "presets"
_CONFIG_OPTIONS = ("--config", "-c")


def _presets_of(config: str, chain: tuple[str, ...]) -> list[str]:
    """``--config`` options of the presets ``config`` names (theirs first, recursively), then ``config``."""
    path = Path(config)
    try:
        is_file = path.is_file()
    except OSError:  # e.g. a config string longer than a file name may be
        is_file = False
    if not is_file:  # a config string, or a missing file: jsonargparse reads or reports it
        return ["--config", config]
    if str(path.resolve()) in chain:
        cycle = " -> ".join((*chain, str(path.resolve())))
        raise DataFormatError(f"{config}: {PRESETS_KEY!r} names the files in a cycle: {cycle}")
    try:
        loaded = yaml.safe_load(path.read_text())
    except yaml.YAMLError:  # jsonargparse reports the syntax error with its position
        return ["--config", config]
    presets = loaded.get(PRESETS_KEY) if isinstance(loaded, dict) else None
    if presets is None:
        return ["--config", config]
    if not (isinstance(presets, list) and all(isinstance(p, str) for p in presets)):
        raise DataFormatError(
            f"{config}: {PRESETS_KEY!r} must be a list of preset files (paths relative to the recipe), "
            f"got {presets!r}"
        )
    out: list[str] = []
    for preset in presets:
        preset_path = os.path.normpath(os.path.join(path.parent, preset))
        if not Path(preset_path).is_file():
            raise FileNotFoundError(f"{config}: preset {preset!r} not found (looked for {preset_path})")
        out += _presets_of(preset_path, (*chain, str(path.resolve())))
    return [*out, "--config", config]


def expand_presets(args: Sequence[str]) -> list[str]:
    """``args`` with the presets of every ``--config`` file given before it as ``--config`` options.

    A recipe names the presets it is composed on under :data:`PRESETS_KEY`, as paths relative to the
    recipe; they are applied in their order *before* the recipe, so the recipe's own values win over
    theirs, and later ``--config`` files and ``--key value`` options win over both (jsonargparse merges
    repeated ``--config`` files left to right). A preset may name presets of its own. The key itself is
    accepted and ignored by the parser (:meth:`EvoCLI.add_arguments_to_parser`) and left out of printed
    and saved configs, which hold the composed values instead. Example, with ``recipes/flow/x.yaml``
    naming ``[../base/trainer_cpu.yaml]``::

        fit --config recipes/flow/x.yaml --trainer.max_epochs 2
        -> fit --config recipes/base/trainer_cpu.yaml --config recipes/flow/x.yaml --trainer.max_epochs 2

    Args:
        args: command-line arguments (``--config FILE``, ``-c FILE`` and ``--config=FILE`` are expanded).

    Returns:
        The arguments with the presets inserted (the same list when no file names presets).

    Raises:
        FileNotFoundError: a named preset does not exist (the message names the recipe and the preset).
        DataFormatError: the key is not a list of paths, or presets name each other in a cycle.
        EvoToolkitError: ``--presets`` on the command line (presets are given there as ``--config FILE``).
    """
    args = list(args)
    out: list[str] = []
    i = 0
    while i < len(args):
        arg = args[i]
        if arg == f"--{PRESETS_KEY}" or arg.startswith(f"--{PRESETS_KEY}="):
            raise EvoToolkitError(
                f"{PRESETS_KEY!r} is a recipe key; on the command line give a preset as --config FILE"
            )
        if arg in _CONFIG_OPTIONS and i + 1 < len(args):
            out += _presets_of(args[i + 1], ())
            i += 2
            continue
        if arg.startswith("--config="):
            out += _presets_of(arg.partition("=")[2], ())
        else:
            out.append(arg)
        i += 1
    return out


def flow_net_num_bins(model_args: Any) -> int:
    """The datamodule's ``num_bins`` for a model's ``init_args``: the E-RAFT's ``in_channels``.

    The E-RAFT is the model's ``flow_net`` config (FlowModule, PoseModule; a FlowModule's old
    ``backbone`` too) or, for an OdometryModule, the flow network in its ``checkpoint`` file (``None``:
    the shipped one). Other networks (EV-FlowNet on histograms, RAFT on frames) and models without a
    flow network (stage 1) leave the datamodule at :data:`DEFAULT_NUM_BINS`.
    """
    import importlib

    from evo_toolkit.flow import ERAFT, FrameRAFT

    names = vars(model_args) if model_args is not None else {}
    flow_net = names.get("flow_net") or names.get("backbone")
    class_path = getattr(flow_net, "class_path", None)
    if not class_path:
        if "checkpoint" not in names or names.get("model") is not None:
            return DEFAULT_NUM_BINS
        from evo_toolkit.odometry.checkpoints import default_checkpoint, flow_state_dict, read_checkpoint

        path = str(names["checkpoint"] or default_checkpoint())
        conv1 = flow_state_dict(read_checkpoint(path), path).get("fnet.conv1.weight")
        return int(conv1.shape[1]) if conv1 is not None else DEFAULT_NUM_BINS
    module, _, name = str(class_path).rpartition(".")
    cls = getattr(importlib.import_module(module), name)
    if not (isinstance(cls, type) and issubclass(cls, ERAFT)) or issubclass(cls, FrameRAFT):
        return DEFAULT_NUM_BINS
    init = getattr(flow_net, "init_args", None)
    bins = getattr(init, "in_channels", None) if init is not None else None
    return int(bins) if bins is not None else DEFAULT_NUM_BINS


class EvoCLI(LightningCLI):
    """``LightningCLI`` over every LightningModule / LightningDataModule of the toolkit.

    Models and data are chosen by ``class_path`` in the recipe (subclass mode), the optimiser is
    configured by the module itself (its ``lr``/``weight_decay``/schedule arguments), and the
    resolved config is saved next to the logs (``config.yaml``), overwriting an older one on resume.
    The datamodule's ``num_bins`` is linked to the model's flow network (``link_arguments`` from
    ``model.init_args``: its ``flow_net``, or an OdometryModule's ``checkpoint``, to
    ``data.init_args.num_bins``; :func:`flow_net_num_bins`), so a recipe states the bins once, as the
    E-RAFT's ``in_channels``. A recipe's ``presets`` (the files of ``recipes/base/`` it is composed on)
    are applied before it (:func:`expand_presets`).

    The defaults make the notebook form work as documented (``docs/conventions.md``, Configs)::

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

    def parse_arguments(self, parser: Any, args: Any) -> None:
        """Parse ``args`` (``None``: ``sys.argv``) with the presets inserted (:func:`expand_presets`)."""
        if isinstance(args, (dict, Namespace)):
            super().parse_arguments(parser, args)
        elif args is None:  # parsed directly: LightningCLI warns when it gets args and sys.argv both
            self.config = parser.parse_args(expand_presets(sys.argv[1:]))
        else:
            super().parse_arguments(parser, expand_presets(args))

    def add_arguments_to_parser(self, parser: Any) -> None:
        """Accept a recipe's ``presets`` key; link the datamodule's voxel bins to the model's flow network.

        ``presets`` is read before parsing (:func:`expand_presets`); the parser takes it so that a recipe
        holding it validates, and hides it from ``--help``, ``--print_config`` and the saved config.
        """
        parser.add_argument(f"--{PRESETS_KEY}", type=list[str] | None, default=None, help=argparse.SUPPRESS)
        parser.link_arguments(
            "model.init_args",
            "data.init_args.num_bins",
            compute_fn=flow_net_num_bins,
            apply_on="parse",
        )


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


def main(args: Sequence[str] | None = None) -> int:
    """``evo-toolkit fit|validate|test|predict ...``: run :class:`EvoCLI`; the exit status.

    A missing data folder, recipe preset or checkpoint, or a checkpoint that does not match, is the
    user's to fix: one line on stderr and status 2, not a traceback. jsonargparse wraps the errors raised
    while it instantiates the model, so the cause chain is searched; any other error keeps its traceback
    (it is a bug to report).

    Args:
        args: the subcommand and its arguments (``None``: ``sys.argv[1:]``, read by LightningCLI).
    """
    command = list(sys.argv[1:] if args is None else args)[:1]
    try:
        EvoCLI(args=args)
    except Exception as e:
        cause = _user_error(e)
        if cause is None:
            raise
        print(f"evo-toolkit {' '.join(command)}: error: {cause}", file=sys.stderr)
        return 2
    return 0
