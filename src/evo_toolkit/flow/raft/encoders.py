"""RAFT-style residual encoders (feature and context networks) with E-RAFT's input channels.

The layout follows Teed & Deng, "RAFT: Recurrent All-Pairs Field Transforms for Optical Flow" (ECCV 2020)
with the first convolution taking ``in_channels`` voxel bins, as in Gehrig et al., "E-RAFT: Dense Optical
Flow from Event Cameras" (3DV 2021). Module and parameter names are chosen so that the official E-RAFT
state_dict loads with ``strict=True`` (see ``docs/models.md`` §1).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from evo_toolkit.utils.checks import check_shape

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

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Apply the block."""
        y = self.relu(self.norm1(self.conv1(x)))
        y = self.relu(self.norm2(self.conv2(y)))
        if self.downsample is not None:
            x = self.downsample(x)
        return self.relu(x + y)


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
        x = self.relu1(self.norm1(self.conv1(x)))
        x = self.layer3(self.layer2(self.layer1(x)))
        x = self.conv2(x)
        return x.contiguous() if nhwc else x
