"""``FlowPoseHead``: dense flow + intrinsics -> relative camera pose with TartanVO's pose network."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn

from evo_toolkit.pose.postprocessing import POSE_STD, motion_to_matrix, postprocess_pose
from evo_toolkit.pose.preprocessing import FLOW_NORM, prepare_pose_input
from evo_toolkit.pose.tartanvo import TartanVOPoseNet
from evo_toolkit.pose.weights import load_official_tartanvo

__all__ = ["FlowPoseHead", "PoseHeadOutput"]


@dataclass(frozen=True)
class PoseHeadOutput:
    """Output of :class:`FlowPoseHead`.

    Attributes:
        raw: ``(B, 6)`` network output (NED, divided by ``pose_std``); compare it with
            ``normalize_motion(gt)`` in :func:`~evo_toolkit.pose.up_to_scale_loss`.
        motion: ``(B, 6)`` NED motion ``[t (m), r (rad)]`` after ``pose_std`` and the optional scale.
        T_prev_curr: ``(B, 4, 4)`` relative pose in our camera convention (x right, y down, z forward),
            dtype of the flow.
    """

    raw: torch.Tensor
    motion: torch.Tensor
    T_prev_curr: torch.Tensor


class FlowPoseHead(nn.Module):
    """TartanVO pose head: preprocessing -> :class:`TartanVOPoseNet` -> post-processing.

    Takes a dense forward flow at any resolution (e.g. E-RAFT's full-resolution output) with the
    intrinsics at that resolution, builds TartanVO's 4-channel 112x160 input
    (:func:`~evo_toolkit.pose.prepare_pose_input`), runs the pose network and turns the output into a
    motion (``raw * pose_std``, translation rescaled to ``scale`` when given) and ``T_prev_curr``
    (:func:`~evo_toolkit.pose.motion_to_matrix`). Differentiable end to end.

    Args:
        pose_net: the pose network to use; a fresh :class:`TartanVOPoseNet` when ``None``.
        weights: optional path to an official TartanVO checkpoint loaded (strictly) into a new pose
            network; cannot be combined with ``pose_net``.
        flow_norm: flow divisor (TartanVO: 20).
        pose_std: output standard deviations ``[tx, ty, tz, rx, ry, rz]`` (TartanVO's).
        eps: lower bound of the translation norm when rescaling.

    Shape:
        - flow: :math:`(B, 2, H, W)` pixels (channel 0 = x)
        - intrinsics: :math:`(B, 4)` ``[fx, fy, cx, cy]`` in pixels at ``H x W``
        - scale: ``None``, a float or :math:`(B,)` metres
        - Output: :class:`PoseHeadOutput` with ``raw``/``motion`` :math:`(B, 6)` and ``T_prev_curr``
          :math:`(B, 4, 4)`.

    Example:
        >>> head = FlowPoseHead()
        >>> out = head(torch.zeros(1, 2, 480, 640), torch.tensor([[320.0, 320.0, 320.0, 240.0]]), scale=1.0)
        >>> out.T_prev_curr.shape
        torch.Size([1, 4, 4])
    """

    pose_std: torch.Tensor

    def __init__(
        self,
        pose_net: TartanVOPoseNet | None = None,
        weights: str | None = None,
        flow_norm: float = FLOW_NORM,
        pose_std: Sequence[float] = POSE_STD,
        eps: float = 1e-12,
    ) -> None:
        super().__init__()
        if pose_net is not None and weights is not None:
            raise ValueError("FlowPoseHead: give either pose_net or weights, not both")
        if not flow_norm > 0:
            raise ValueError(f"FlowPoseHead: flow_norm must be positive, got {flow_norm}")
        if len(pose_std) != 6:
            raise ValueError(f"FlowPoseHead: pose_std needs 6 values, got {len(pose_std)}")
        if weights is not None:
            pose_net = load_official_tartanvo(weights)
        self.pose_net = pose_net if pose_net is not None else TartanVOPoseNet()
        self.flow_norm = float(flow_norm)
        self.eps = float(eps)
        # Not persistent: the head's state_dict is exactly ``pose_net.*``.
        self.register_buffer("pose_std", torch.tensor(list(pose_std), dtype=torch.float32), persistent=False)

    def forward(
        self,
        flow: torch.Tensor,
        intrinsics: torch.Tensor,
        scale: torch.Tensor | float | None = None,
    ) -> PoseHeadOutput:
        """Estimate the relative pose from a flow field.

        Args:
            flow: ``(B, 2, H, W)`` forward flow in pixels.
            intrinsics: ``(B, 4)`` ``[fx, fy, cx, cy]`` at the flow's resolution.
            scale: translation length in metres (e.g. ``||t_gt||``), or ``None`` to keep the
                network's magnitude.

        Returns:
            :class:`PoseHeadOutput`.
        """
        x = prepare_pose_input(flow, intrinsics, flow_norm=self.flow_norm)
        raw = self.pose_net(x)
        motion = postprocess_pose(raw, pose_std=self.pose_std.to(raw.dtype), scale=scale, eps=self.eps)
        return PoseHeadOutput(raw=raw, motion=motion, T_prev_curr=motion_to_matrix(motion))

    def extra_repr(self) -> str:
        """Summarise the configuration."""
        return f"flow_norm={self.flow_norm}, pose_std={[round(v, 6) for v in self.pose_std.tolist()]}"
