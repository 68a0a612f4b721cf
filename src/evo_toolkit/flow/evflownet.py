"""EV-FlowNet as built by the PyTorch ``event_flow`` code base (multi-resolution U-Net).

Zhu, Yuan, Chaney & Daniilidis, "EV-FlowNet: Self-Supervised Optical Flow Estimation for Event-based
Cameras", RSS 2018; PyTorch layout of Hagenaars, Paredes-Vallés & de Croon, "Self-Supervised Learning of
Event-Based Optical Flow with Spiking Neural Networks", NeurIPS 2021. State_dict names are the reference's
(``multires_unet.{encoders,resblocks,decoders,preds}.*``, 32 entries, 14,128,552 parameters with the
default arguments), so its weights load with ``strict=True``
(see :func:`evo_toolkit.flow.load_official_evflownet`).

Differences from the reference: outputs are multiplied by ``flow_scaling`` inside ``forward`` (the
reference returns tanh values and scales them in its losses and metrics), so every output is in pixels as
everywhere in evo_toolkit; and H, W must be multiples of 16 (the reference silently pads or crops the
decoder features to the skip size otherwise).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from evo_toolkit.flow import fastconv
from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError

__all__ = ["EVFlowNet"]

_NUM_ENCODERS = 4
_NUM_RESBLOCKS = 2


class _ConvLayer(nn.Module):
    """Conv (padding k//2) + optional activation; attribute ``conv2d`` as in the reference."""

    def __init__(
        self, cin: int, cout: int, kernel_size: int, stride: int = 1, activation: str | None = "relu"
    ) -> None:
        super().__init__()
        self.conv2d = nn.Conv2d(cin, cout, kernel_size, stride, kernel_size // 2)
        self.activation = activation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.conv2d(x)
        if self.activation == "relu":
            return torch.relu(out)
        if self.activation == "tanh":
            return torch.tanh(out)
        return out


class _UpsampleConvLayer(_ConvLayer):
    """Bilinear x2 upsampling (align_corners=False), conv, ReLU.

    At CPU inference the four output phases are convolved from the low-resolution input directly
    (:func:`~evo_toolkit.flow.fastconv.upsample_conv2d`): the same maths to float rounding, without
    the upsampled map.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.activation in ("relu", None):  # one fused inference path (the reference maths otherwise)
            return fastconv.upsample_conv2d(self.conv2d, x, relu=self.activation == "relu")
        return super().forward(F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False))


class _ResidualBlock(nn.Module):
    """conv3x3-ReLU-conv3x3, + input, ReLU (no norm); at CPU inference F(2x2, 3x3) convolutions."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, 1, 1)
        self.conv2 = nn.Conv2d(channels, channels, 3, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(fastconv.conv2d(self.conv2, fastconv.conv2d(self.conv1, x, relu=True)) + x)


class _MultiResUNet(nn.Module):
    """Encoders (stride 2), residual blocks, decoders with skip + previous-prediction concatenation."""

    def __init__(self, in_channels: int, base_channels: int, kernel_size: int) -> None:
        super().__init__()
        enc_in = [base_channels * 2**i for i in range(_NUM_ENCODERS)]
        enc_out = [base_channels * 2 ** (i + 1) for i in range(_NUM_ENCODERS)]
        self.encoders = nn.ModuleList(
            _ConvLayer(in_channels if i == 0 else cin, cout, kernel_size, stride=2)
            for i, (cin, cout) in enumerate(zip(enc_in, enc_out))
        )
        self.resblocks = nn.ModuleList(_ResidualBlock(enc_out[-1]) for _ in range(_NUM_RESBLOCKS))
        self.decoders = nn.ModuleList(
            _UpsampleConvLayer(2 * cin + (0 if i == 0 else 2), cout, kernel_size)
            for i, (cin, cout) in enumerate(zip(reversed(enc_out), reversed(enc_in)))
        )
        self.preds = nn.ModuleList(_ConvLayer(c, 2, 1, activation="tanh") for c in reversed(enc_in))

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        skips = []
        for enc in self.encoders:
            x = enc(x)
            skips.append(x)
        for block in self.resblocks:
            x = block(x)
        preds: list[torch.Tensor] = []
        for i, (dec, head) in enumerate(zip(self.decoders, self.preds)):
            x = torch.cat([x, skips[-1 - i]], dim=1)
            if i > 0:
                x = torch.cat([preds[-1], x], dim=1)
            x = dec(x)
            preds.append(head(x))
        return preds


class EVFlowNet(nn.Module):
    """EV-FlowNet: 4 strided encoders, 2 residual blocks, 4 upsampling decoders with tanh flow heads.

    Encoders go ``in_channels -> 2b -> 4b -> 8b -> 16b`` channels at 1/2 ... 1/16 resolution (b =
    ``base_channels``); decoders concatenate the encoder skip and, from the second on, the previous
    prediction; each decoder's 1x1 head predicts a tanh-bounded flow at 1/8, 1/4, 1/2 and 1/1 resolution.

    Args:
        in_channels: input channels; 2 = per-polarity event counts (the reference ``cnt`` encoding), or the
            number of voxel bins with the ``voxel`` encoding.
        base_channels: b (32 in the reference configs).
        flow_scaling: pixels per unit of tanh output (128 in the reference eval configs), so outputs are
            bounded by ±flow_scaling px per input window.
        kernel_size: kernel of encoders and decoders (3 in the reference configs).
        upsample_outputs: if True (the reference behaviour), every prediction is upsampled to the input
            resolution with nearest-neighbour interpolation; otherwise each stays at its native scale.

    Shape:
        - Input: :math:`(B, C_{in}, H, W)`, H and W multiples of 16
        - Output: list of 4 flows, coarse to fine, in **full-resolution pixels** at every scale (coarse
          values are not divided by their scale, as in the reference). ``upsample_outputs=True``: four
          :math:`(B, 2, H, W)`; ``False``: :math:`(B, 2, H/8, W/8)`, :math:`(B, 2, H/4, W/4)`,
          :math:`(B, 2, H/2, W/2)`, :math:`(B, 2, H, W)`. The last is the estimate.

    Example:
        >>> net = EVFlowNet(base_channels=4)
        >>> [f.shape[-1] for f in net(torch.rand(1, 2, 32, 48))]
        [48, 48, 48, 48]
    """

    def __init__(
        self,
        in_channels: int = 2,
        base_channels: int = 32,
        flow_scaling: float = 128.0,
        kernel_size: int = 3,
        upsample_outputs: bool = True,
    ) -> None:
        super().__init__()
        if in_channels <= 0 or base_channels <= 0:
            raise ValueError(
                f"in_channels and base_channels must be positive, got {in_channels}, {base_channels}"
            )
        if kernel_size <= 0 or kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be a positive odd integer, got {kernel_size}")
        if flow_scaling <= 0:
            raise ValueError(f"flow_scaling must be positive, got {flow_scaling}")
        self.in_channels = int(in_channels)
        self.flow_scaling = float(flow_scaling)
        self.upsample_outputs = bool(upsample_outputs)
        self.multires_unet = _MultiResUNet(self.in_channels, int(base_channels), int(kernel_size))

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Predict multi-scale flow in pixels, coarse to fine (see ``Shape``).

        Args:
            x: (B, C, H, W) event representation.

        Returns:
            List of 4 (B, 2, h, w) flows in pixels; the last is full resolution.

        Raises:
            ShapeError: on a wrong channel count or H, W not multiples of 16.
        """
        check_shape(x, "B C H W", "x")
        if x.shape[1] != self.in_channels:
            raise ShapeError(f"x: expected {self.in_channels} channels, got {x.shape[1]}")
        h, w = x.shape[-2:]
        m = 2**_NUM_ENCODERS
        if h % m or w % m:
            raise ShapeError(f"x: H and W must be multiples of {m}, got {h}x{w} (pad or crop the input)")
        preds = [p * self.flow_scaling for p in self.multires_unet(x)]
        if self.upsample_outputs:
            preds = [
                p if p.shape[-2:] == (h, w) else F.interpolate(p, size=(h, w), mode="nearest") for p in preds
            ]
        return preds

    def extra_repr(self) -> str:
        """Summarise the configuration."""
        return f"flow_scaling={self.flow_scaling}, upsample_outputs={self.upsample_outputs}"
