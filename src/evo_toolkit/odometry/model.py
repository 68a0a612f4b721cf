"""The odometry networks: :class:`TartanEVO` (events) and :class:`FrameTartanVO` (the frame baseline).

Both are plain ``nn.Module``s chaining a flow network (``flow_net``) and a
:class:`~evo_toolkit.pose.FlowPoseHead`; they differ only in what the flow network reads (two event
voxel grids, or two grayscale frames). :mod:`evo_toolkit.odometry.run` runs them over a sequence and
:mod:`evo_toolkit.odometry.checkpoints` saves and loads them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from evo_toolkit.pose import FlowPoseHead, PoseHeadOutput
from evo_toolkit.utils.checks import check_shape

__all__ = ["FrameTartanVO", "OdometryOutput", "TartanEVO", "resolve_num_bins"]


@dataclass(frozen=True)
class OdometryOutput:
    """One odometry step.

    Attributes:
        flow: ``(B, 2, H, W)`` final flow estimate (px over the window).
        flow_predictions: all iterations (E-RAFT; only the final one with ``upsample="last"``) or scales
            (EV-FlowNet); last = ``flow``.
        flow_low: ``(B, 2, H/8, W/8)`` 1/8-resolution flow for warm start (``None`` if the flow network
            has none).
        pose: the pose head's :class:`~evo_toolkit.pose.PoseHeadOutput` (``T_prev_curr`` (B, 4, 4)).
    """

    flow: torch.Tensor
    flow_predictions: list[torch.Tensor]
    flow_low: torch.Tensor | None
    pose: PoseHeadOutput


class TartanEVO(nn.Module):
    """The thesis' event odometry network: flow network + TartanVO pose head.

    Args:
        flow_net: an event flow network (:class:`~evo_toolkit.flow.ERAFT` or
            :class:`~evo_toolkit.flow.EVFlowNet`).
        pose_head: the pose head (a fresh :class:`~evo_toolkit.pose.FlowPoseHead` when ``None``).
        flow_iters: E-RAFT refinement iterations (official: 12).

    Shape:
        - voxel_t0, voxel_t1: :math:`(B, bins, H, W)` (the window before and the flow window)
        - intrinsics: :math:`(B, 4)` ``[fx, fy, cx, cy]`` at ``H x W``
        - scale: ``None``, float or :math:`(B,)` metres
        - Output: :class:`OdometryOutput`
    """

    #: Sample keys of the two flow inputs, in the order ``forward`` takes them.
    input_keys: tuple[str, str] = ("voxel_t0", "voxel_t1")

    def __init__(
        self, flow_net: nn.Module, pose_head: FlowPoseHead | None = None, flow_iters: int = 12
    ) -> None:
        super().__init__()
        if flow_iters < 1:
            raise ValueError(f"{type(self).__name__}: flow_iters must be >= 1, got {flow_iters}")
        self.flow_net = flow_net
        self.pose_head = pose_head if pose_head is not None else FlowPoseHead()
        self.flow_iters = flow_iters

    @property
    def num_bins(self) -> int | None:
        """Voxel-grid bins the flow network takes (its ``in_channels``; ``None`` if it does not say)."""
        bins = getattr(self.flow_net, "in_channels", None)
        return int(bins) if bins is not None else None

    def forward(
        self,
        voxel_t0: torch.Tensor,
        voxel_t1: torch.Tensor,
        intrinsics: torch.Tensor,
        scale: torch.Tensor | float | None = None,
        flow_init: torch.Tensor | None = None,
        **flow_options: Any,
    ) -> OdometryOutput:
        """Run the network on a batch of voxel-grid pairs.

        ``flow_options`` go to :func:`~evo_toolkit.flow.predict.predict_flow` (``upsample``, ``memo``,
        ``frozen``); :func:`~evo_toolkit.odometry.run.run_odometry` passes ``upsample="last"`` and a
        feature memo.
        """
        return self._step(voxel_t0, voxel_t1, intrinsics, scale, flow_init, **flow_options)

    def _step(
        self,
        input_t0: torch.Tensor,
        input_t1: torch.Tensor,
        intrinsics: torch.Tensor,
        scale: torch.Tensor | float | None,
        flow_init: torch.Tensor | None,
        **flow_options: Any,
    ) -> OdometryOutput:
        from evo_toolkit.flow.predict import predict_flow

        k0, k1 = self.input_keys
        check_shape(input_t0, "B C H W", k0)
        check_shape(input_t1, "B C H W", k1)
        check_shape(intrinsics, "B 4", "intrinsics")
        preds, flow_low = predict_flow(
            self.flow_net,
            {k0: input_t0, k1: input_t1},
            iters=self.flow_iters,
            flow_init=flow_init,
            **flow_options,
        )
        flow = preds[-1]
        pose = self.pose_head(flow, intrinsics.to(flow.dtype), scale=scale)
        return OdometryOutput(flow=flow, flow_predictions=preds, flow_low=flow_low, pose=pose)


class FrameTartanVO(TartanEVO):
    """The frame baseline: :class:`~evo_toolkit.flow.FrameRAFT` on two grayscale frames + TartanVO pose head.

    The same pose head, scale protocol and trajectory integration as :class:`TartanEVO`, with RAFT on
    the frames at ``t0`` and ``t1`` in place of E-RAFT on the two event voxel grids, so events and
    frames are compared on equal terms (same windows, same ground truth, same metrics). TartanVO itself
    uses PWC-Net for the flow; RAFT replaces it here so that both pipelines share one flow architecture.

    Args:
        flow_net: the frame flow network (:class:`~evo_toolkit.flow.FrameRAFT`).
        pose_head: the pose head (a fresh :class:`~evo_toolkit.pose.FlowPoseHead` when ``None``).
        flow_iters: RAFT refinement iterations (RAFT: 12).

    Shape:
        - image_t0, image_t1: :math:`(B, C, H, W)` frames in ``[0, 1]`` at ``t0`` / ``t1``
        - intrinsics: :math:`(B, 4)` ``[fx, fy, cx, cy]`` at ``H x W``
        - scale: ``None``, float or :math:`(B,)` metres
        - Output: :class:`OdometryOutput`

    Raises:
        TypeError: if ``flow_net`` is not a :class:`~evo_toolkit.flow.FrameRAFT`.
        ValueError: ``flow_iters < 1``.
    """

    input_keys: tuple[str, str] = ("image_t0", "image_t1")

    def __init__(
        self, flow_net: nn.Module, pose_head: FlowPoseHead | None = None, flow_iters: int = 12
    ) -> None:
        from evo_toolkit.flow.frames import FrameRAFT

        if not isinstance(flow_net, FrameRAFT):
            raise TypeError(f"FrameTartanVO: flow_net must be a FrameRAFT, got {type(flow_net).__name__}")
        super().__init__(flow_net, pose_head, flow_iters)

    def forward(  # type: ignore[override]
        self, image_t0: torch.Tensor, image_t1: torch.Tensor, intrinsics: torch.Tensor, **options: Any
    ) -> OdometryOutput:
        """Run the network on a batch of frame pairs.

        ``options``: :meth:`TartanEVO.forward`'s ``scale``, ``flow_init`` and flow options, by name.
        """
        scale, flow_init = options.pop("scale", None), options.pop("flow_init", None)
        return self._step(image_t0, image_t1, intrinsics, scale, flow_init, **options)


def resolve_num_bins(model: TartanEVO, num_bins: int | None, where: str) -> int:
    """The voxel-grid bins to build the data with: the model's, checked against a requested value.

    Args:
        model: the loaded network.
        num_bins: what the user asked for (``None``: take the model's).
        where: the model's source, for the message (e.g. the checkpoint path).

    Raises:
        ValueError: if ``num_bins`` differs from the flow network's input channels.
    """
    own = model.num_bins
    if own is None:
        if num_bins is None:
            raise ValueError(f"{where}: the flow network does not state its bins; pass num_bins")
        return int(num_bins)
    if num_bins is not None and int(num_bins) != own:
        raise ValueError(
            f"{where}: its flow network takes {own}-bin voxel grids, not {num_bins} "
            f"(leave --num-bins out to use the checkpoint's {own})"
        )
    return own
