"""Callbacks: freezing the flow network for stage-2 fine-tuning."""

from __future__ import annotations

import lightning as L
from lightning.pytorch.callbacks import BaseFinetuning
from torch import nn

__all__ = ["FreezeFlow", "freeze_module"]


def freeze_module(module: nn.Module) -> nn.Module:
    """Freeze ``module`` for real: no gradients, and eval mode (BatchNorm statistics and dropout fixed).

    Returns the same module (frozen in place: it is the module's own state that changes, no caller
    tensor is touched).
    """
    for p in module.parameters():
        p.requires_grad_(False)
    module.eval()
    return module


class FreezeFlow(BaseFinetuning):
    """Keep ``pl_module.<attribute>`` frozen and in eval mode for the whole fit.

    Lightning puts the whole LightningModule into train mode at the start of every training epoch,
    which would switch a frozen network's BatchNorm layers back to batch statistics (``docs/models.md``
    §5). This callback freezes the parameters before the optimiser is built and re-applies
    ``eval()`` at every training epoch start.

    Args:
        attribute: name of the submodule to freeze (``"flow_net"`` in :class:`~evo_toolkit.lit.PoseModule`).
    """

    def __init__(self, attribute: str = "flow_net") -> None:
        super().__init__()
        self.attribute = attribute

    def _target(self, pl_module: L.LightningModule) -> nn.Module | None:
        return getattr(pl_module, self.attribute, None)

    def freeze_before_training(self, pl_module: L.LightningModule) -> None:
        """Freeze the target before the optimiser is built."""
        target = self._target(pl_module)
        if target is not None:
            freeze_module(target)

    def finetune_function(self, pl_module: L.LightningModule, current_epoch: int, optimizer) -> None:
        """Nothing is ever unfrozen."""

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Put the frozen network back in eval mode."""
        target = self._target(pl_module)
        if target is not None:
            freeze_module(target)
