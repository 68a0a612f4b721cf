"""``EvoCLI``: the ``LightningCLI`` of ``evo-toolkit fit|validate|test|predict`` (recipes in ``recipes/``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import lightning as L
from lightning.pytorch.cli import LightningCLI

__all__ = ["EvoCLI"]


class EvoCLI(LightningCLI):
    """``LightningCLI`` over every LightningModule / LightningDataModule of the toolkit.

    Models and data are chosen by ``class_path`` in the recipe (subclass mode), the optimiser is
    configured by the module itself (its ``lr``/``weight_decay``/schedule arguments), and the
    resolved config is saved next to the logs (``config.yaml``), overwriting an older one on resume.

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
