"""One call for every flow backbone: ``predict_flow(backbone, batch)`` reads the keys each model needs."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from evo_toolkit.flow.eraft import ERAFT
from evo_toolkit.flow.evflownet import EVFlowNet
from evo_toolkit.flow.frames import FrameRAFT

__all__ = ["predict_flow"]


def predict_flow(
    backbone: nn.Module,
    batch: dict[str, Any],
    iters: int | None = None,
    flow_init: torch.Tensor | None = None,
) -> tuple[list[torch.Tensor], torch.Tensor | None]:
    """Run a flow backbone on a batch of samples.

    Args:
        backbone: :class:`~evo_toolkit.flow.ERAFT` (reads ``voxel_t0``, ``voxel_t1``),
            :class:`~evo_toolkit.flow.FrameRAFT` (reads the frames ``image_t0``, ``image_t1``; datasets
            give them with ``include_images=True``) or :class:`~evo_toolkit.flow.EVFlowNet` (reads
            ``histogram`` — 2-channel per-polarity counts of the flow window — or, if absent,
            ``voxel_t1``; see ``in_channels``).
        batch: collated sample dict.
        iters: refinement iterations (E-RAFT / FrameRAFT only; ``None`` = the model's default).
        flow_init: optional 1/8-resolution warm start (E-RAFT / FrameRAFT only).

    Returns:
        ``(predictions, flow_low)``: full-resolution flows ``(B, 2, H, W)`` (last = final estimate; for
        EV-FlowNet the multi-scale outputs, coarse to fine) and the 1/8-resolution flow (``None`` for
        EV-FlowNet).

    Raises:
        KeyError: the batch lacks the keys the backbone reads (named).
        TypeError: an unsupported backbone.
    """
    if isinstance(backbone, FrameRAFT):  # before ERAFT: FrameRAFT is an ERAFT subclass
        missing = [k for k in ("image_t0", "image_t1") if k not in batch]
        if missing:
            raise KeyError(f"predict_flow: FrameRAFT needs frames {missing} in the batch "
                           "(build the dataset with include_images=True)")
        kwargs_f: dict[str, Any] = {"flow_init": flow_init}
        if iters is not None:
            kwargs_f["iters"] = iters
        flow_low, preds = backbone(batch["image_t0"], batch["image_t1"], **kwargs_f)
        return list(preds), flow_low
    if isinstance(backbone, ERAFT):
        kwargs: dict[str, Any] = {"flow_init": flow_init}
        if iters is not None:
            kwargs["iters"] = iters
        flow_low, preds = backbone(batch["voxel_t0"], batch["voxel_t1"], **kwargs)
        return list(preds), flow_low
    if isinstance(backbone, EVFlowNet):
        x = batch["histogram"] if "histogram" in batch else batch["voxel_t1"]
        return list(backbone(x)), None
    raise TypeError(
        f"predict_flow: unsupported backbone {type(backbone).__name__} (ERAFT, FrameRAFT or EVFlowNet)"
    )
