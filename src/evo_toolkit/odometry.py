"""TartanEVO: event voxel grids -> optical flow (E-RAFT) -> relative pose (TartanVO head) -> trajectory.

:class:`TartanEVO` is a plain ``nn.Module`` chaining a flow backbone and a
:class:`~evo_toolkit.pose.FlowPoseHead`; :func:`run_odometry` runs it over a sequence of samples (the
common sample dict, in time order) and integrates the relative motions into a
:class:`~evo_toolkit.trajectory.Trajectory`.

Scale. A monocular pose head recovers translation only up to scale. Following TartanVO's test
protocol (``TartanVO.test_batch``: ``trans / ||trans|| * ||t_gt||``) the thesis evaluates with the
per-step translation length taken from ground truth; ``scale_from_gt=True`` does the same and
``False`` keeps the network's own magnitude (``raw * pose_std``). Every result carries its
``scale_source`` (``"ground_truth"`` or ``"network"``) so reports say which was used.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import torch
from torch import nn
from tqdm.auto import tqdm

from evo_toolkit.pose import FlowPoseHead, PoseHeadOutput
from evo_toolkit.trajectory import Trajectory, integrate
from evo_toolkit.utils.checks import check_shape

__all__ = ["OdometryOutput", "OdometryResult", "TartanEVO", "run_odometry", "sample_reference_trajectory"]


@dataclass(frozen=True)
class OdometryOutput:
    """One TartanEVO step.

    Attributes:
        flow: ``(B, 2, H, W)`` final flow estimate (px over the window).
        flow_predictions: all iterations (E-RAFT) or scales (EV-FlowNet); last = ``flow``.
        flow_low: ``(B, 2, H/8, W/8)`` 1/8-resolution flow for warm start (``None`` if the backbone has none).
        pose: the pose head's :class:`~evo_toolkit.pose.PoseHeadOutput` (``T_prev_curr`` (B, 4, 4)).
    """

    flow: torch.Tensor
    flow_predictions: list[torch.Tensor]
    flow_low: torch.Tensor | None
    pose: PoseHeadOutput


class TartanEVO(nn.Module):
    """The thesis' event odometry network: flow backbone + TartanVO pose head.

    Args:
        flow_net: an event flow backbone (:class:`~evo_toolkit.flow.ERAFT` or
            :class:`~evo_toolkit.flow.EVFlowNet`).
        pose_head: the pose head (a fresh :class:`~evo_toolkit.pose.FlowPoseHead` when ``None``).
        flow_iters: E-RAFT refinement iterations (official: 12).

    Shape:
        - voxel_t0, voxel_t1: :math:`(B, bins, H, W)` (the window before and the flow window)
        - intrinsics: :math:`(B, 4)` ``[fx, fy, cx, cy]`` at ``H x W``
        - scale: ``None``, float or :math:`(B,)` metres
        - Output: :class:`OdometryOutput`
    """

    def __init__(self, flow_net: nn.Module, pose_head: FlowPoseHead | None = None, flow_iters: int = 12) -> None:
        super().__init__()
        if flow_iters < 1:
            raise ValueError(f"TartanEVO: flow_iters must be >= 1, got {flow_iters}")
        self.flow_net = flow_net
        self.pose_head = pose_head if pose_head is not None else FlowPoseHead()
        self.flow_iters = flow_iters

    def forward(
        self,
        voxel_t0: torch.Tensor,
        voxel_t1: torch.Tensor,
        intrinsics: torch.Tensor,
        scale: torch.Tensor | float | None = None,
        flow_init: torch.Tensor | None = None,
    ) -> OdometryOutput:
        from evo_toolkit.lit.flow_module import predict_flow

        check_shape(voxel_t0, "B C H W", "voxel_t0")
        check_shape(voxel_t1, "B C H W", "voxel_t1")
        check_shape(intrinsics, "B 4", "intrinsics")
        preds, flow_low = predict_flow(
            self.flow_net, {"voxel_t0": voxel_t0, "voxel_t1": voxel_t1}, iters=self.flow_iters, flow_init=flow_init
        )
        flow = preds[-1]
        pose = self.pose_head(flow, intrinsics.to(flow.dtype), scale=scale)
        return OdometryOutput(flow=flow, flow_predictions=preds, flow_low=flow_low, pose=pose)


@dataclass(frozen=True)
class OdometryResult:
    """A TartanEVO run over one sequence.

    Attributes:
        estimate: estimated trajectory (``N + 1`` poses: ``t0`` of the first sample, then every ``t1``),
            anchored at the reference's first pose when ground truth exists, else at the identity.
        reference: ground-truth trajectory at the same timestamps (``None`` without ground truth).
        T_prev_curr: ``(N, 4, 4)`` float64 estimated relative motions.
        scale_source: ``"ground_truth"`` or ``"network"`` (see the module docstring).
        sequence: sequence name (from the samples).
    """

    estimate: Trajectory
    reference: Trajectory | None
    T_prev_curr: torch.Tensor
    scale_source: Literal["ground_truth", "network"]
    sequence: str


def sample_reference_trajectory(samples: Iterable[Mapping[str, Any]]) -> Trajectory | None:
    """Ground-truth trajectory of time-ordered samples (``None`` if they lack ``T_world_cam``).

    The first pose is ``T_world_cam(t1) @ inv(T_prev_curr)`` of the first sample (the pose at its ``t0``).
    """
    samples = list(samples)
    if not samples or any("T_world_cam" not in s or "T_prev_curr" not in s for s in samples):
        return None
    first = samples[0]
    T1 = torch.as_tensor(first["T_world_cam"], dtype=torch.float64).reshape(4, 4)
    T_first = T1 @ torch.linalg.inv(torch.as_tensor(first["T_prev_curr"], dtype=torch.float64).reshape(4, 4))
    poses = [T_first] + [torch.as_tensor(s["T_world_cam"], dtype=torch.float64).reshape(4, 4) for s in samples]
    return Trajectory(_timestamps(samples), torch.stack(poses))


def _timestamps(samples: list[Mapping[str, Any]]) -> torch.Tensor:
    first = samples[0]
    t0 = int(first["t0_us"]) if "t0_us" in first else int(first["timestamp_us"]) - int(first["dt_us"])
    return torch.tensor([t0] + [int(s["timestamp_us"]) for s in samples], dtype=torch.int64)


def _batch_of_one(sample: Mapping[str, Any], device: torch.device) -> dict[str, torch.Tensor]:
    out = {}
    for k in ("voxel_t0", "voxel_t1", "intrinsics"):
        if k not in sample:
            raise KeyError(f"run_odometry: sample {sample.get('index', '?')} has no {k!r}")
        out[k] = torch.as_tensor(sample[k]).unsqueeze(0).to(device)
    return out


@torch.no_grad()
def run_odometry(
    model: TartanEVO,
    samples: Iterable[Mapping[str, Any]],
    scale_from_gt: bool = True,
    device: torch.device | str | None = None,
    progress: bool = True,
    total: int | None = None,
) -> OdometryResult:
    """Run TartanEVO over the samples of one sequence (in time order) and integrate a trajectory.

    Args:
        model: the network (put in eval mode here; restored afterwards).
        samples: sample dicts with ``voxel_t0``, ``voxel_t1``, ``intrinsics``, ``timestamp_us`` and
            ``dt_us`` (or ``t0_us``); ``T_prev_curr`` / ``T_world_cam`` when ground truth exists.
        scale_from_gt: rescale each translation to ``||t_gt||`` (TartanVO's test protocol; needs
            ``T_prev_curr``); ``False`` keeps the network's magnitude.
        device: where to run (default: the model's device).
        progress: show a progress bar.
        total: number of samples (for the progress bar when ``samples`` has no ``len``).

    Returns:
        :class:`OdometryResult`.

    Raises:
        ValueError: if there are no samples, or ``scale_from_gt`` is set but a sample has no ground truth.
    """
    device = torch.device(device) if device is not None else next(model.parameters()).device
    was_training = model.training
    model.eval()
    kept: list[Mapping[str, Any]] = []
    motions = []
    try:
        n = total if total is not None else (len(samples) if hasattr(samples, "__len__") else None)
        for sample in tqdm(samples, total=n, desc="odometry", unit="pair", disable=not progress):
            batch = _batch_of_one(sample, device)
            scale = None
            if scale_from_gt:
                if "T_prev_curr" not in sample:
                    raise ValueError(
                        f"run_odometry: scale_from_gt=True but sample {sample.get('index', '?')} has no T_prev_curr"
                    )
                t_gt = torch.as_tensor(sample["T_prev_curr"], dtype=torch.float64)[:3, 3]
                scale = torch.linalg.vector_norm(t_gt).reshape(1).to(device)
            out = model(batch["voxel_t0"], batch["voxel_t1"], batch["intrinsics"], scale=scale)
            motions.append(out.pose.T_prev_curr[0].double().cpu())
            kept.append({k: v for k, v in sample.items() if not k.startswith("voxel") and k != "flow"})
    finally:
        model.train(was_training)
    if not kept:
        raise ValueError("run_odometry: no samples")
    reference = sample_reference_trajectory(kept)
    T_prev_curr = torch.stack(motions)
    estimate = integrate(
        T_prev_curr, reference.poses[0] if reference is not None else None, timestamps_us=_timestamps(kept)
    )
    return OdometryResult(
        estimate=estimate,
        reference=reference,
        T_prev_curr=T_prev_curr,
        scale_source="ground_truth" if scale_from_gt else "network",
        sequence=str(kept[0].get("sequence", "")),
    )
