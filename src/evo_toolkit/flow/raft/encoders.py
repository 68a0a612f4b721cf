"""RAFT-style residual encoders (feature and context networks) with E-RAFT's input channels.

The layout follows Teed & Deng, "RAFT: Recurrent All-Pairs Field Transforms for Optical Flow" (ECCV 2020)
with the first convolution taking ``in_channels`` voxel bins, as in Gehrig et al., "E-RAFT: Dense Optical
Flow from Event Cameras" (3DV 2021). Module and parameter names are chosen so that the official E-RAFT
state_dict loads with ``strict=True`` (see ``docs/models.md`` §1).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from evo_toolkit.flow import fastconv
from evo_toolkit.utils import numba_pool
from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.versions import cached_for

NormKind = Literal["instance", "batch", "none"]


class InstanceNorm2d(nn.InstanceNorm2d):
    """``nn.InstanceNorm2d`` (affine=False, no running stats) that keeps channels-last inputs channels-last.

    ``F.instance_norm`` views its input as one batch of ``B * C`` channels, which a channels-last tensor
    cannot do without a copy to NCHW (about 3x slower than the norm itself at 240x320x64). Per sample
    the instance norm *is* a batch norm with batch statistics, which torch computes on channels-last
    input directly; so a channels-last input is normalised sample by sample that way. Same maths, float
    summation order aside (~1e-7 relative). Other inputs take ``nn.InstanceNorm2d``'s path.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise each (sample, channel) plane of ``x`` (B, C, H, W) to zero mean, unit variance."""
        channels_last = (
            x.dim() == 4 and x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
        )
        if not channels_last or self.affine or self.track_running_stats:
            return super().forward(x)
        parts = [F.batch_norm(xi, None, None, training=True, eps=self.eps) for xi in x.split(1)]
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=0)


#: values per thread below which :func:`instance_norm_` runs on one thread
NORM_VALUES_PER_THREAD = 1 << 16


def instance_norm_(x: torch.Tensor, eps: float, relu: bool = False) -> bool:
    """Instance-normalise ``x`` in place (then ReLU), if it is a channels-last CPU float32 tensor.

    For inference: ``x`` (B, C, H, W) must need no gradient; one numba pass sums each channel in
    float64, a second writes ``(x - mean) / sqrt(var + eps)`` (biased variance, as
    :class:`InstanceNorm2d`) over ``x``. Writing into the convolution's output instead of a fresh tensor
    saves the page faults of a new map: measured on 2 cores inside E-RAFT, the norm of a 64 x 240 x 320
    map took ~9 ms through torch, of which ~1.5 ms is the arithmetic. The variance is ``E[x^2] - mean^2``
    of the float64 sums: exact to float32 output precision unless a channel's mean exceeds its standard
    deviation by more than ~3e4 (not the case for convolution outputs).

    Returns:
        Whether ``x`` was normalised (``False``: nothing done, e.g. NCHW, autograd, tracing, no numba).
    """
    if not (
        x.dim() == 4
        and x.device.type == "cpu"
        and x.dtype == torch.float32
        and x.is_contiguous(memory_format=torch.channels_last)
        and not (torch.is_grad_enabled() and x.requires_grad)
        and fastconv._eager_float32()
        and numba_pool.enabled()
    ):
        return False
    kernel = numba_pool.kernel_module("evo_toolkit.flow.raft._norm_numba")
    if kernel is None:
        return False
    b, c, h, w = x.shape
    nhwc = x.detach().permute(0, 2, 3, 1)
    if not nhwc.is_contiguous():
        return False
    nt = numba_pool.threads_for(h * w * c, NORM_VALUES_PER_THREAD)
    for plane in nhwc.view(b, h * w, c).numpy():  # a view of x: written in place
        with numba_pool.parallel_region(nt) as parallel:
            sums = (kernel.sums_parallel if parallel else kernel.sums_serial)(plane).sum(axis=0) / (h * w)
        mean = sums[0]
        rstd = 1.0 / np.sqrt(np.maximum(sums[1] - mean * mean, 0.0) + eps)
        with numba_pool.parallel_region(nt) as parallel:
            normalise = kernel.normalise_parallel if parallel else kernel.normalise_serial
            normalise(plane, mean.astype(np.float32), rstd.astype(np.float32), bool(relu))
    return True


def _make_norm(kind: NormKind, channels: int) -> nn.Module:
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "instance":
        # affine=False, no running stats (PyTorch defaults): no state_dict entries, as in the reference.
        return InstanceNorm2d(channels)
    if kind == "none":
        return nn.Sequential()
    raise ValueError(f"norm_fn must be 'instance', 'batch' or 'none', got {kind!r}")


class ResidualBlock(nn.Module):
    """Two 3x3 conv-norm-ReLU layers with a residual connection (1x1 strided projection when ``stride > 1``).

    For ``stride > 1`` the projection's norm is registered twice, as ``norm3`` and as ``downsample.1``
    (one module, two names), which is how the official checkpoints list it.

    Args:
        in_planes: input channels.
        planes: output channels.
        norm_fn: normalisation after each conv.
        stride: stride of the first conv (1 or 2).

    Shape:
        - Input: :math:`(B, C_{in}, H, W)`
        - Output: :math:`(B, C_{out}, H / s, W / s)`
    """

    def __init__(self, in_planes: int, planes: int, norm_fn: NormKind = "instance", stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_planes, planes, kernel_size=3, padding=1, stride=stride)
        self.conv2 = nn.Conv2d(planes, planes, kernel_size=3, padding=1)
        self.relu = nn.ReLU(inplace=True)
        self.norm1 = _make_norm(norm_fn, planes)
        self.norm2 = _make_norm(norm_fn, planes)
        self.downsample: nn.Module | None
        if stride == 1:
            self.downsample = None
        else:
            self.norm3 = _make_norm(norm_fn, planes)
            self.downsample = nn.Sequential(
                nn.Conv2d(in_planes, planes, kernel_size=1, stride=stride), self.norm3
            )

    def forward(self, x: torch.Tensor, fold_norms: bool = False) -> torch.Tensor:
        """Apply the block.

        Args:
            x: (B, C_in, H, W) input.
            fold_norms: fold eval-mode batch norms into the preceding convolutions where no gradient
                is needed (see :func:`conv_norm`); the same maths to float rounding.
        """
        y = conv_norm(self.conv1, self.norm1, x, fold_norms, self.relu)
        y = conv_norm(self.conv2, self.norm2, y, fold_norms, self.relu)
        if self.downsample is not None:
            x = conv_norm(self.downsample[0], self.norm3, x, fold_norms)
        if not torch.is_grad_enabled() and y.shape == x.shape:
            return torch.relu_(y.add_(x))  # without autograd: into y's buffer (one fresh map fewer)
        return self.relu(x + y)


def _foldable(norm: nn.Module, tensors: Sequence[torch.Tensor]) -> nn.BatchNorm2d | None:
    """``norm`` if it is an eval-mode ``nn.BatchNorm2d`` with running statistics, no gradient needed."""
    if not isinstance(norm, nn.BatchNorm2d) or norm.training or norm.running_var is None:
        return None
    return None if torch.is_grad_enabled() and any(t.requires_grad for t in tensors) else norm


def conv_norm(
    conv: nn.Conv2d, norm: nn.Module, x: torch.Tensor, fold: bool, activation: nn.Module | None = None
) -> torch.Tensor:
    """``activation(norm(conv(x)))``; with ``fold``, an eval-mode batch norm is folded into the convolution.

    Folding scales the filters by ``weight / sqrt(running_var + eps)`` and shifts the bias to match: one
    pass over the output fewer. The folded parameters are kept beside the convolution (not in its
    ``state_dict``; :func:`~evo_toolkit.utils.versions.cached_for`) and recomputed when any of the
    parameters or statistics changes. Without autograd,
    an :class:`InstanceNorm2d` (and a ReLU after it) of a channels-last CPU output is applied in place
    (:func:`instance_norm_`). Other norms, and calls that need a gradient, take ``norm(conv(x))``.

    Args:
        conv: the convolution.
        norm: the norm after it.
        x: (B, C, H, W) input.
        fold: allow folding.
        activation: applied to the normalised output (``None``: none).

    Returns:
        (B, K, H', W') normalised output.
    """
    bn = _foldable(norm, [x, *conv.parameters(), *norm.parameters()]) if fold else None
    if bn is None:
        y = fastconv.layer_conv2d(conv, x, conv.weight, conv.bias)
        relu = isinstance(activation, nn.ReLU)
        if (
            isinstance(norm, InstanceNorm2d)
            and not (norm.affine or norm.track_running_stats)
            and (activation is None or relu)
            and instance_norm_(y, norm.eps, relu)
        ):
            return y  # normalised (and rectified) in place
        y = norm(y)
        return y if activation is None else activation(y)
    state = [conv.weight, conv.bias, bn.weight, bn.bias, bn.running_mean, bn.running_var]

    def fold_into_conv() -> tuple[torch.Tensor, torch.Tensor]:
        w, b, gamma, beta, mean, var = (t.detach().double() if t is not None else None for t in state)
        scale = (var + bn.eps).rsqrt() * (gamma if gamma is not None else 1.0)
        bias = (b if b is not None else torch.zeros_like(mean)) - mean
        bias = bias * scale + (beta if beta is not None else 0.0)
        weight = (w * scale.view(-1, 1, 1, 1)).to(conv.weight.dtype)
        return weight.contiguous(), bias.to(conv.weight.dtype)

    folded = cached_for(conv, "folded batch norm", state, bn.eps, fold_into_conv)
    y = fastconv.layer_conv2d(conv, x, *folded)
    return y if activation is None else activation(y)


class BasicEncoder(nn.Module):
    r"""RAFT's ``BasicEncoder``: 7x7/2 conv, three stages of two residual blocks and a 1x1 projection.

    The output is at 1/8 resolution.

    Args:
        in_channels: input channels (voxel bins; 15 for E-RAFT on DSEC).
        output_dim: channels of the output feature map (256 for both E-RAFT encoders).
        norm_fn: ``"instance"`` (feature net), ``"batch"`` (context net) or ``"none"``.
        dims: widths of the stem / three stages ``(stem=stage1, stage2, stage3)``; ``(64, 96, 128)`` is RAFT.
        channels_last: run the layers on channels-last tensors (``None``: on CPU only; see :meth:`forward`).
            The output is NCHW either way and the state_dict does not change.
        fold_norms: at inference (eval mode, no gradient needed), fold the batch norms into the
            convolutions before them (:func:`conv_norm`; ``norm_fn="batch"`` only). The state_dict does
            not change.

    Shape:
        - Input: :math:`(B, C_{in}, H, W)` with H, W multiples of 8 for an exact 1/8 output
        - Output: :math:`(B, D_{out}, \lceil H/8 \rceil, \lceil W/8 \rceil)`
    """

    def __init__(
        self,
        in_channels: int = 15,
        output_dim: int = 256,
        norm_fn: NormKind = "instance",
        dims: Sequence[int] = (64, 96, 128),
        channels_last: bool | None = None,
        fold_norms: bool = True,
    ) -> None:
        super().__init__()
        dims = tuple(int(d) for d in dims)
        if len(dims) != 3 or min(dims) <= 0:
            raise ValueError(f"dims must be three positive widths, got {dims}")
        if in_channels <= 0 or output_dim <= 0:
            raise ValueError(f"in_channels and output_dim must be positive, got {in_channels}, {output_dim}")
        self.in_channels = int(in_channels)
        self.norm_fn = norm_fn
        self.channels_last = channels_last
        self.fold_norms = bool(fold_norms)
        self.conv1 = nn.Conv2d(in_channels, dims[0], kernel_size=7, stride=2, padding=3)
        self.norm1 = _make_norm(norm_fn, dims[0])
        self.relu1 = nn.ReLU(inplace=True)
        self.layer1 = self._make_layer(dims[0], dims[0], norm_fn, stride=1)
        self.layer2 = self._make_layer(dims[0], dims[1], norm_fn, stride=2)
        self.layer3 = self._make_layer(dims[1], dims[2], norm_fn, stride=2)
        self.conv2 = nn.Conv2d(dims[2], output_dim, kernel_size=1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, (nn.BatchNorm2d, nn.InstanceNorm2d)) and m.weight is not None:
                nn.init.constant_(m.weight, 1.0)
                nn.init.constant_(m.bias, 0.0)

    @staticmethod
    def _make_layer(in_planes: int, planes: int, norm_fn: NormKind, stride: int) -> nn.Sequential:
        return nn.Sequential(
            ResidualBlock(in_planes, planes, norm_fn, stride=stride),
            ResidualBlock(planes, planes, norm_fn, stride=1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Encode ``x`` (B, C, H, W) into a (B, D, H/8, W/8) feature map (contiguous NCHW).

        With :attr:`channels_last` (``None``: on CPU) the layers run on channels-last tensors: oneDNN's
        NHWC convolutions are 1.3-1.7x faster than NCHW ones on CPU at these sizes, and the norms keep
        the layout (:class:`InstanceNorm2d`, ``nn.BatchNorm2d``). Same maths; the summation order
        differs (features agree to ~1e-5 relative).
        """
        check_shape(x, "B C H W", "x")
        nhwc = self.channels_last if self.channels_last is not None else x.device.type == "cpu"
        if nhwc:
            x = x.contiguous(memory_format=torch.channels_last)
        fold = getattr(self, "fold_norms", True)  # modules pickled before the option existed: on
        x = conv_norm(self.conv1, self.norm1, x, fold, self.relu1)
        for block in (*self.layer1, *self.layer2, *self.layer3):
            x = block(x, fold_norms=fold)
        x = fastconv.layer_conv2d(self.conv2, x, self.conv2.weight, self.conv2.bias)
        return x.contiguous() if nhwc else x
