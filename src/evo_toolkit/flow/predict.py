"""One call for every flow backbone: ``predict_flow(backbone, batch)`` reads the keys each model needs."""

from __future__ import annotations

import warnings
import weakref
from typing import Any, Literal

import torch
from torch import nn

from evo_toolkit.flow.eraft import ERAFT, FeatureMemo
from evo_toolkit.flow.evflownet import EVFlowNet
from evo_toolkit.flow.frames import FrameRAFT
from evo_toolkit.utils.versions import tensor_versions

__all__ = ["FrozenFlow", "frozen_flow", "predict_flow"]


class _RaftCall(nn.Module):
    """``(old, new[, flow_init]) -> (flow_low, *predictions)`` with a fixed ``iters`` (traceable)."""

    def __init__(self, model: ERAFT, iters: int | None) -> None:
        super().__init__()
        self.model = model
        self.iters = iters

    def forward(self, a: torch.Tensor, b: torch.Tensor, flow_init: torch.Tensor | None = None) -> tuple:
        flow_low, preds = self.model(a, b, iters=self.iters, flow_init=flow_init)
        return (flow_low, *preds)


class _NetCall(nn.Module):
    """``x -> (*predictions)`` of EV-FlowNet (traceable)."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> tuple:
        return tuple(self.model(x))


class FrozenFlow:
    """A flow backbone traced for one input signature, frozen and optimised for inference.

    ``torch.jit.trace`` + ``torch.jit.freeze`` + ``torch.jit.optimize_for_inference``: the weights
    become constants, batch norms are folded into the convolutions and, on CPU, the convolutions use
    oneDNN with pre-packed weights (no weight re-layout per call). Same outputs as the module to
    float rounding (``benchmarks/bench_flow.py`` reports the difference, ~1e-5 px), no autograd.
    The trace fixes the input shapes, dtypes, device and ``iters``; :func:`frozen_flow` keeps one per
    signature and rebuilds it when the weights change.

    Args:
        backbone: an :class:`~evo_toolkit.flow.ERAFT` / ``FrameRAFT`` or
            :class:`~evo_toolkit.flow.EVFlowNet` in eval mode, without mixed precision.
        inputs: example inputs (``(old, new)`` or ``(old, new, flow_init)`` for RAFT, ``(x,)`` for
            EV-FlowNet); only their shapes, dtypes and device matter.
        iters: RAFT refinement iterations (``None``: the model's default).

    Raises:
        ValueError: the backbone is in training mode or uses mixed precision.
    """

    def __init__(
        self, backbone: nn.Module, inputs: tuple[torch.Tensor, ...], iters: int | None = None
    ) -> None:
        if backbone.training:
            raise ValueError("FrozenFlow: the backbone is in training mode; call .eval() first")
        if getattr(backbone, "mixed_precision", False):
            raise ValueError("FrozenFlow: mixed precision is not supported (trace the float32 model)")
        self.raft = isinstance(backbone, ERAFT)
        wrapper: nn.Module = _RaftCall(backbone, iters) if self.raft else _NetCall(backbone)
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # TracerWarnings: the shapes are fixed on purpose
            traced = torch.jit.trace(wrapper.eval(), inputs, check_trace=False)
            frozen = torch.jit.freeze(traced)
            self.module = (
                torch.jit.optimize_for_inference(frozen) if inputs[0].device.type == "cpu" else frozen
            )

    def __call__(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Run the frozen graph (under ``torch.inference_mode``) on inputs of the traced signature."""
        with torch.inference_mode():
            return self.module(*inputs)


_FROZEN: weakref.WeakKeyDictionary[nn.Module, dict[tuple, FrozenFlow]] = weakref.WeakKeyDictionary()


def _signature(backbone: nn.Module, inputs: tuple[torch.Tensor, ...], iters: int | None) -> tuple:
    weights = tensor_versions([*backbone.parameters(), *backbone.buffers()])
    if weights is None:  # inference-tensor weights carry no versions: a key that never matches
        weights = object()
    shapes = tuple((tuple(t.shape), t.dtype, str(t.device)) for t in inputs)
    return shapes, iters, weights


def frozen_flow(
    backbone: nn.Module, inputs: tuple[torch.Tensor, ...], iters: int | None = None
) -> FrozenFlow:
    """The :class:`FrozenFlow` of ``backbone`` for this input signature (built on first use, then cached).

    A change of the weights (an optimiser step, ``load_state_dict``) is noticed through the tensors'
    version counters and rebuilds the graph; a few signatures are kept per backbone.
    """
    cache = _FROZEN.setdefault(backbone, {})
    key = _signature(backbone, inputs, iters)
    if key not in cache:
        for old in [k for k in cache if k[2] != key[2]]:
            del cache[old]  # stale weights
        while len(cache) >= 4:
            del cache[next(iter(cache))]
        cache[key] = FrozenFlow(backbone, inputs, iters)
    return cache[key]


def predict_flow(
    backbone: nn.Module,
    batch: dict[str, Any],
    iters: int | None = None,
    flow_init: torch.Tensor | None = None,
    frozen: bool = False,
    upsample: Literal["all", "last"] = "all",
    memo: FeatureMemo | None = None,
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
        frozen: inference through :func:`frozen_flow` (eval mode, no autograd; the first call per
            input size traces the model). The trace records the reference operations: the CPU
            inference paths of the modules (Winograd convolutions, the fused EV-FlowNet decoders, the
            compiled correlation lookup) are not traceable. On CPU it is therefore slower than the
            module (measured on a 2-core CPU, ``benchmarks/bench_flow.py``: EV-FlowNet 0.85-0.94x of the
            forward before the speed work, against 1.5-1.6x for the module's forward); opt-in for
            that reason. Falls back to the module for mixed-precision models. Takes precedence over
            ``upsample`` and ``memo``.
        upsample: RAFT models: ``"all"`` iterations upsampled (default) or only the ``"last"``, the
            faster choice when only the final flow is read (see :meth:`ERAFT.forward`).
        memo: RAFT models: a :class:`~evo_toolkit.flow.eraft.FeatureMemo` shared by the consecutive
            pairs of a sequence (the feature encoder then runs once per window).

    Returns:
        ``(predictions, flow_low)``: full-resolution flows ``(B, 2, H, W)`` (last = final estimate; for
        EV-FlowNet the multi-scale outputs, coarse to fine) and the 1/8-resolution flow (``None`` for
        EV-FlowNet).

    Raises:
        KeyError: the batch lacks the keys the backbone reads (named).
        TypeError: an unsupported backbone.
        ValueError: ``frozen=True`` with a backbone in training mode.
    """
    fast = frozen and not getattr(backbone, "mixed_precision", False)
    if isinstance(backbone, FrameRAFT):  # before ERAFT: FrameRAFT is an ERAFT subclass
        missing = [k for k in ("image_t0", "image_t1") if k not in batch]
        if missing:
            raise KeyError(
                f"predict_flow: FrameRAFT needs frames {missing} in the batch "
                "(build the dataset with include_images=True)"
            )
        a, b = batch["image_t0"], batch["image_t1"]
        return _raft(backbone, a, b, iters, flow_init, fast, upsample, memo)
    if isinstance(backbone, ERAFT):
        return _raft(backbone, batch["voxel_t0"], batch["voxel_t1"], iters, flow_init, fast, upsample, memo)
    if isinstance(backbone, EVFlowNet):
        x = batch["histogram"] if "histogram" in batch else batch["voxel_t1"]
        if fast:
            return list(frozen_flow(backbone, (x,))(x)), None
        return list(backbone(x)), None
    raise TypeError(
        f"predict_flow: unsupported backbone {type(backbone).__name__} (ERAFT, FrameRAFT or EVFlowNet)"
    )


def _raft(
    backbone: ERAFT,
    a: torch.Tensor,
    b: torch.Tensor,
    iters: int | None,
    flow_init: torch.Tensor | None,
    fast: bool,
    upsample: Literal["all", "last"],
    memo: FeatureMemo | None,
) -> tuple[list[torch.Tensor], torch.Tensor]:
    if fast:
        inputs = (a, b) if flow_init is None else (a, b, flow_init)
        flow_low, *preds = frozen_flow(backbone, inputs, iters)(*inputs)
        return list(preds), flow_low
    kwargs: dict[str, Any] = {"flow_init": flow_init, "upsample": upsample, "memo": memo}
    if iters is not None:
        kwargs["iters"] = iters
    flow_low, preds = backbone(a, b, **kwargs)
    return list(preds), flow_low
