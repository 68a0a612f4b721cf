"""TartanVO's flow-to-pose network (``VOFlowRes``), rebuilt with the official state_dict layout.

TartanVO (Wang, Hu, Scherer, "TartanVO: A Generalizable Learning-based VO", CoRL 2020) regresses the
relative camera motion from optical flow plus an "intrinsics layer". The authors' network holds a
PWC-Net (``flowNet``) and this pose network (``flowPoseNet``, ``VOFlowRes``; ``docs/models.md`` §4).
Only the pose network is rebuilt here; evo_toolkit feeds it flow from an event-based backbone instead of
PWC-Net.

Layout (all convolutions 3x3 with padding 1 unless stated, no batch norm, ReLU activations):

* ``firstconv``: conv stride 2 4->32, conv 32->32, conv 32->32 (each followed by ReLU);
* ``layer1..layer5``: residual stages of 3, 4, 6, 7, 3 basic blocks with 64, 128, 128, 256, 256
  channels; the first block of each stage has stride 2 and a 1x1 stride-2 convolution as skip;
  a block is ``relu(conv2(relu(conv1(x))) + skip(x))``;
* spatial size 112x160 -> 56x80 -> 28x40 -> 14x20 -> 7x10 -> 4x5 -> 2x3, flattened to 1536 values;
* two MLP heads ``voflow_trans`` and ``voflow_rot``: 1536->128->32->3 with ReLU between.

The output ``(B, 6)`` is ``[t_x, t_y, t_z, r_x, r_y, r_z]`` of the motion ``inv(T_i) @ T_{i+1}`` in
TartanAir's NED body frame, translation in metres and rotation as a rotation vector (radians), both
divided by ``pose_std`` (see :mod:`evo_toolkit.pose.postprocessing`).

Differences from the official code (none change the numbers or the state_dict): activations and the
residual addition are not in-place, and the input shape is validated with a clear error.

Presets: ``"standard"`` is the official network. ``"small"`` (our addition, no official weights) keeps
the layout, key names and input/output but has fewer blocks (2, 2, 3, 3, 2) and narrower stages
(16 -> 32, 64, 64, 128, 128; heads 768 -> 64 -> 16 -> 3): 1,922,838 parameters instead of 15,135,142,
for CPU training, the shipped demo checkpoint and fast tests.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from evo_toolkit.utils.checks import check_shape

__all__ = ["POSE_NET_PRESETS", "TARTANVO_INPUT_HW", "BasicBlock", "TartanVOPoseNet"]

#: Input size (height, width) of the pose network: a 448x640 crop downscaled by 4.
TARTANVO_INPUT_HW: tuple[int, int] = (112, 160)

# Official constants: ``blocknums[2:]`` and ``outputnums[2:]`` of VOFlowRes.
_STAGE_BLOCKS: tuple[int, ...] = (3, 4, 6, 7, 3)
_STAGE_CHANNELS: tuple[int, ...] = (64, 128, 128, 256, 256)
_FIRST_CHANNELS = 32
_IN_CHANNELS = 4
_FINAL_HW = (2, 3)

#: Widths per preset: (first conv channels, blocks per stage, channels per stage, head hidden sizes).
POSE_NET_PRESETS: dict[str, dict[str, tuple[int, ...] | int]] = {
    "standard": {
        "first": _FIRST_CHANNELS,
        "blocks": _STAGE_BLOCKS,
        "channels": _STAGE_CHANNELS,
        "head": (128, 32),
    },
    "small": {"first": 16, "blocks": (2, 2, 3, 3, 2), "channels": (32, 64, 64, 128, 128), "head": (64, 16)},
}


def _conv_relu(in_ch: int, out_ch: int, stride: int) -> nn.Sequential:
    """3x3 convolution (padding 1) + ReLU as ``Sequential(conv, relu)``, like the official ``conv``."""
    return nn.Sequential(nn.Conv2d(in_ch, out_ch, kernel_size=3, stride=stride, padding=1), nn.ReLU())


def _linear_relu(in_features: int, out_features: int) -> nn.Sequential:
    """Linear + ReLU, registered as ``Sequential(linear, relu)`` like the official ``linear``."""
    return nn.Sequential(nn.Linear(in_features, out_features), nn.ReLU())


class BasicBlock(nn.Module):
    r"""Residual block of VOFlowRes: ``relu(conv2(relu(conv1(x))) + skip(x))`` without normalisation.

    Args:
        in_channels: input channels.
        channels: output channels of both convolutions.
        stride: stride of the first convolution (and of the 1x1 skip convolution when present).

    Shape:
        - Input: :math:`(B, C_{in}, H, W)`
        - Output: :math:`(B, C, \lceil H / s \rceil, \lceil W / s \rceil)`
    """

    def __init__(self, in_channels: int, channels: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = _conv_relu(in_channels, channels, stride)
        self.conv2 = nn.Conv2d(channels, channels, kernel_size=3, stride=1, padding=1)
        # Official rule (_make_layer): a skip projection when the stride or the width changes.
        self.downsample: nn.Conv2d | None = None
        if stride != 1 or in_channels != channels:
            self.downsample = nn.Conv2d(in_channels, channels, kernel_size=1, stride=stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Apply the block."""
        out = self.conv2(self.conv1(x))
        skip = x if self.downsample is None else self.downsample(x)
        return torch.relu(out + skip)


class TartanVOPoseNet(nn.Module):
    """TartanVO's pose network ``VOFlowRes`` (the ``flowPoseNet`` of the official ``VONet``).

    Takes the 4-channel TartanVO input built by :func:`evo_toolkit.pose.prepare_pose_input`
    (``[flow_x / 20, flow_y / 20, intrinsics_x, intrinsics_y]`` at 112x160) and returns the raw,
    ``pose_std``-normalised motion. The state_dict keys and shapes are exactly the official ones
    (120 entries, 15,135,142 parameters), so the released ``tartanvo_1914.pkl`` loads with
    ``strict=True`` through :func:`evo_toolkit.pose.load_official_tartanvo`. Weights use PyTorch's
    default initialisation, as the official code does.

    The fully connected heads hard-code the final 2x3 feature map (``256 * 6`` inputs), so only the
    native input size 112x160 is accepted.

    Args:
        preset: ``"standard"`` (the official network) or ``"small"`` (narrower, see the module docstring).

    Shape:
        - Input: :math:`(B, 4, 112, 160)`
        - Output: :math:`(B, 6)` raw ``[t_x, t_y, t_z, r_x, r_y, r_z]`` (NED body frame, divided by
          ``pose_std``; translation up to scale).

    Example:
        >>> net = TartanVOPoseNet()
        >>> net(torch.zeros(1, 4, 112, 160)).shape
        torch.Size([1, 6])
    """

    def __init__(self, preset: Literal["standard", "small"] = "standard") -> None:
        super().__init__()
        if preset not in POSE_NET_PRESETS:
            raise ValueError(
                f"TartanVOPoseNet: preset must be one of {sorted(POSE_NET_PRESETS)}, got {preset!r}"
            )
        cfg = POSE_NET_PRESETS[preset]
        self.preset = preset
        first, h1, h2 = int(cfg["first"]), *cfg["head"]
        self.firstconv = nn.Sequential(
            _conv_relu(_IN_CHANNELS, first, 2),
            _conv_relu(first, first, 1),
            _conv_relu(first, first, 1),
        )
        in_ch = first
        for i, (blocks, ch) in enumerate(zip(cfg["blocks"], cfg["channels"]), start=1):
            stage = [BasicBlock(in_ch, ch, stride=2)]
            stage += [BasicBlock(ch, ch, stride=1) for _ in range(blocks - 1)]
            self.add_module(f"layer{i}", nn.Sequential(*stage))
            in_ch = ch
        fc_in = in_ch * _FINAL_HW[0] * _FINAL_HW[1]
        self.voflow_trans = nn.Sequential(_linear_relu(fc_in, h1), _linear_relu(h1, h2), nn.Linear(h2, 3))
        self.voflow_rot = nn.Sequential(_linear_relu(fc_in, h1), _linear_relu(h1, h2), nn.Linear(h2, 3))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Regress the raw motion from the TartanVO input.

        Args:
            x: ``(B, 4, 112, 160)`` TartanVO input (flow / 20 at quarter resolution + intrinsics layer).

        Returns:
            ``(B, 6)`` raw network output ``[t, r] / pose_std`` in the NED body frame.

        Raises:
            ShapeError: if ``x`` is not ``(B, 4, 112, 160)``.
        """
        check_shape(x, f"B {_IN_CHANNELS} {TARTANVO_INPUT_HW[0]} {TARTANVO_INPUT_HW[1]}", "x")
        feat = self.firstconv(x)
        for i in range(1, len(_STAGE_BLOCKS) + 1):
            feat = getattr(self, f"layer{i}")(feat)
        feat = feat.reshape(feat.shape[0], -1)
        return torch.cat((self.voflow_trans(feat), self.voflow_rot(feat)), dim=1)
