"""oneDNN convolutions with pre-packed filters on channels-last maps (CPU inference, no autograd).

``torch.mkldnn_convolution`` (what ``F.conv2d`` runs on CPU) reorders the filters into oneDNN's blocked
layout at every call, and converts an NCHW map to a blocked one and back. On the small maps of a
refinement loop (``eraft-small``: 64-196 channels at 16x20) those reorders are a large share of each
call. Packing the filters once (:func:`pack`) for a channels-last input and running the convolution on
channels-last maps (:func:`run`) removes both: measured on a 2-core AMD EPYC (AVX-512, torch 2.13,
oneDNN 3.12), the eleven convolution shapes of one ``eraft-small`` refinement step took 1.51 ms
instead of 2.14 ms with NCHW maps, interleaved. A ReLU after the convolution is fused into it.

The packed filters are oneDNN (``torch._mkldnn``) tensors for one input shape; :func:`cached` keeps
them for a layer and packs again when the weight or the input shape changes
(:func:`~evo_toolkit.utils.versions.cached_for`: beside the module, not in it, as such tensors cannot
be copied or saved and ``copy.deepcopy`` / ``torch.save`` of a model must keep working). A weight
that is an inference tensor carries no version counter, so it is packed at every call instead.

Same maths as ``F.conv2d`` to float rounding (~1e-6 relative). :func:`applies` says where this path
runs: CPU float32 channels-last maps, no gradient, eager mode (not under ``torch.jit`` tracing /
scripting, ``torch.compile`` or CPU autocast), and a torch whose oneDNN has the pointwise-convolution
operators (every CPU build since 2.0; checked once).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import torch
from torch import nn

from evo_toolkit.utils.versions import cached_for

__all__ = ["PackedConv", "applies", "available", "cached", "channels_last", "pack", "run", "usable"]


class PackedConv(NamedTuple):
    """Filters packed for one input shape (see :func:`pack`).

    Attributes:
        weight: the filters in oneDNN's blocked layout (an opaque ``torch._mkldnn`` tensor of the
            logical shape (K, C, kh, kw)).
        bias: (K,) float32 or ``None``.
        padding: zero padding (rows, cols).
        stride: (rows, cols).
        input_shape: the (B, C, H, W) the filters were packed for.
    """

    weight: torch.Tensor
    bias: torch.Tensor | None
    padding: tuple[int, int]
    stride: tuple[int, int]
    input_shape: tuple[int, int, int, int]


@functools.cache
def available() -> bool:
    """Whether this torch runs :func:`run` (oneDNN's pointwise convolution with packed filters).

    Checked once with a small convolution against ``F.conv2d``.
    """
    if not torch.backends.mkldnn.is_available():
        return False
    try:
        with torch.no_grad():
            gen = torch.Generator().manual_seed(0)
            x = torch.randn(1, 3, 5, 6, generator=gen).contiguous(memory_format=torch.channels_last)
            w, b = torch.randn(4, 3, 3, 3, generator=gen), torch.randn(4, generator=gen)
            packed = pack(w, b, (1, 1), tuple(x.shape))
            want = torch.nn.functional.conv2d(x, w, b, padding=1)
            got, added = run(x, packed), run(x, packed, relu=True, add=want)
        return bool(
            torch.allclose(got, want, rtol=1e-4, atol=1e-5)
            and torch.allclose(added, (2 * want).relu(), rtol=1e-4, atol=1e-5)
        )
    except (AttributeError, RuntimeError, NotImplementedError):
        return False


def channels_last(x: torch.Tensor) -> torch.Tensor:
    """``x`` (B, C, H, W) in channels-last memory (itself if it already is)."""
    return x.contiguous(memory_format=torch.channels_last)


def applies(x: torch.Tensor, *weights: torch.Tensor | None) -> bool:
    """Whether :func:`run` serves ``x`` with these filters: a channels-last map for which :func:`usable`.

    A map with one channel or one pixel is both NCHW- and channels-last-contiguous; it counts as
    channels-last here (the outputs are channels-last).
    """
    return x.dim() == 4 and x.is_contiguous(memory_format=torch.channels_last) and usable(x, *weights)


def usable(x: torch.Tensor, *weights: torch.Tensor | None) -> bool:
    """Whether this path may run on ``x`` (B, C, H, W) in either layout: CPU float32, no gradient, eager."""
    if not (x.dim() == 4 and x.device.type == "cpu" and x.dtype == torch.float32):
        return False
    if torch.jit.is_tracing() or torch.jit.is_scripting() or torch.compiler.is_compiling():
        return False
    if torch.is_autocast_enabled("cpu"):
        return False
    tensors = [x, *(w for w in weights if w is not None)]
    if torch.is_grad_enabled() and any(t.requires_grad for t in tensors):
        return False
    if any(w.device.type != "cpu" or w.dtype != torch.float32 for w in tensors[1:]):
        return False
    return available()


def pack(
    weight: torch.Tensor,
    bias: torch.Tensor | None,
    padding: tuple[int, int],
    input_shape: tuple[int, ...],
    stride: tuple[int, int] = (1, 1),
) -> PackedConv:
    """Pack (K, C, kh, kw) float32 filters for channels-last inputs of ``input_shape`` (B, C, H, W)."""
    if weight.dim() != 4 or len(input_shape) != 4 or weight.shape[1] != input_shape[1]:
        raise ValueError(
            f"pack: filters (K, C, kh, kw) and an input shape (B, C, H, W) with the same C expected, "
            f"got {tuple(weight.shape)} and {tuple(input_shape)}"
        )
    with torch.no_grad():
        packed = torch.ops.mkldnn._reorder_convolution_weight(
            weight.detach().contiguous(), list(padding), list(stride), [1, 1], 1, list(input_shape)
        )
    return PackedConv(
        weight=packed,
        bias=None if bias is None else bias.detach().contiguous(),
        padding=(int(padding[0]), int(padding[1])),
        stride=(int(stride[0]), int(stride[1])),
        input_shape=tuple(int(s) for s in input_shape),  # type: ignore[arg-type]
    )


def run(
    x: torch.Tensor, packed: PackedConv, relu: bool = False, add: torch.Tensor | None = None
) -> torch.Tensor:
    """``relu(conv(x) + add)`` of channels-last ``x`` (B, C, H, W): channels-last (B, K, H', W').

    Args:
        x: the input, of the shape the filters were packed for.
        packed: :func:`pack`'s filters.
        relu: apply a ReLU (fused into the convolution).
        add: a (B, K, H', W') tensor added to the output as it is written (fused; made channels-last).

    Raises:
        ValueError: ``x`` has another shape than the filters were packed for.
    """
    if tuple(x.shape) != packed.input_shape:
        raise ValueError(f"run: input {tuple(x.shape)}, but the filters were packed for {packed.input_shape}")
    geometry = (list(packed.padding), list(packed.stride), [1, 1], 1)
    if add is None:
        return torch.ops.mkldnn._convolution_pointwise(
            channels_last(x), packed.weight, packed.bias, *geometry, "relu" if relu else "none", [], None
        )
    return torch.ops.mkldnn._convolution_pointwise.binary(
        channels_last(x), channels_last(add), packed.weight, packed.bias, *geometry, "add", None,
        "relu" if relu else None, [], None,
    )  # fmt: skip


def cached(conv: nn.Conv2d, x: torch.Tensor) -> PackedConv:
    """``conv``'s filters packed for ``x``'s shape, kept for the layer until its weight or bias changes.

    One packing per layer is kept (the last input shape). For inference-tensor parameters nothing is
    kept (see the module notes).
    """
    make = functools.partial(pack, conv.weight, conv.bias, conv.padding, tuple(x.shape), conv.stride)  # type: ignore[arg-type]
    return cached_for(conv, "packed conv", [conv.weight, conv.bias], tuple(x.shape), make)
