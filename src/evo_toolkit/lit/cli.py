"""``EvoCLI``: the ``LightningCLI`` of ``evo-toolkit fit|validate|test|predict`` (recipes in ``recipes/``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import lightning as L
from lightning.pytorch.cli import LightningCLI

__all__ = ["EvoCLI", "flow_net_num_bins"]

#: The voxel-grid bins of the datamodule when the model has no voxel flow network to take them from.
DEFAULT_NUM_BINS = 15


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
    E-RAFT's ``in_channels``.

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

    def add_arguments_to_parser(self, parser: Any) -> None:
        """Link the datamodule's voxel bins to the model's flow network (see the class docstring)."""
        parser.link_arguments(
            "model.init_args",
            "data.init_args.num_bins",
            compute_fn=flow_net_num_bins,
            apply_on="parse",
        )
