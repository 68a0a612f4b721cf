"""Run an odometry network over one sequence; integrate a :class:`~evo_toolkit.trajectory.Trajectory`.

Scale. A monocular pose head recovers translation only up to scale. Following TartanVO's test
protocol (``TartanVO.test_batch``: ``trans / ||trans|| * ||t_gt||``) the thesis evaluates with the
per-step translation length taken from ground truth; ``scale_from_gt=True`` does the same and
``False`` keeps the network's own magnitude (``raw * pose_std``). Every result carries its
``scale_source`` (``"ground_truth"`` or ``"network"``) so reports say which was used.

Flow source. ``run_odometry(..., flow_source="ground_truth")`` feeds each sample's ground-truth flow
to the pose head instead of the flow network's estimate: the thesis' stage-1 setting, which measures
the pose head alone and so separates flow error from pose error. A checkpoint file can carry the
stage-1 head (trained on ground-truth flow) beside the stage-2 head (``load_tartanevo(...,
pose_head="stage1")``); every result carries its ``flow_source``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import torch
from tqdm.auto import tqdm

from evo_toolkit.flow.eraft import ERAFT, FeatureMemo
from evo_toolkit.geometry.se3 import pose_inverse
from evo_toolkit.odometry.model import FrameTartanVO, TartanEVO
from evo_toolkit.trajectory import Trajectory, integrate

__all__ = [
    "FLOW_SOURCES",
    "OdometryResult",
    "run_frame_odometry",
    "run_odometry",
    "sample_reference_trajectory",
    "sample_timestamps",
]

#: Where the pose head's flow comes from (:func:`run_odometry`).
FLOW_SOURCES = ("network", "ground_truth")


@dataclass(frozen=True)
class OdometryResult:
    """An odometry run over one sequence.

    Attributes:
        estimate: estimated trajectory (``N + 1`` poses: ``t0`` of the first sample, then every ``t1``),
            anchored at the reference's first pose when ground truth exists, else at the identity.
        reference: ground-truth trajectory at the same timestamps (``None`` without ground truth).
        T_prev_curr: ``(N, 4, 4)`` float64 estimated relative motions.
        scale_source: ``"ground_truth"`` or ``"network"`` (see the module docstring).
        sequence: sequence name (from the samples).
        flow_source: ``"network"`` (the flow network's estimate) or ``"ground_truth"`` (the
            samples' ground-truth flow fed to the pose head).
    """

    estimate: Trajectory
    reference: Trajectory | None
    T_prev_curr: torch.Tensor
    scale_source: Literal["ground_truth", "network"]
    sequence: str
    flow_source: Literal["network", "ground_truth"] = "network"


def sample_reference_trajectory(samples: Iterable[Mapping[str, Any]]) -> Trajectory | None:
    """Ground-truth trajectory of time-ordered samples (``None`` if they lack ``T_world_cam``).

    The first pose is ``T_world_cam(t1) @ inv(T_prev_curr)`` of the first sample (the pose at its ``t0``).
    """
    samples = list(samples)
    if not samples or any("T_world_cam" not in s or "T_prev_curr" not in s for s in samples):
        return None
    first = samples[0]
    T1 = torch.as_tensor(first["T_world_cam"], dtype=torch.float64).reshape(4, 4)
    T_first = T1 @ pose_inverse(torch.as_tensor(first["T_prev_curr"], dtype=torch.float64).reshape(4, 4))
    poses = [T_first] + [
        torch.as_tensor(s["T_world_cam"], dtype=torch.float64).reshape(4, 4) for s in samples
    ]
    return Trajectory(sample_timestamps(samples), torch.stack(poses))


def sample_timestamps(samples: Sequence[Mapping[str, Any]]) -> torch.Tensor:
    """``(N + 1,)`` int64 µs: the first sample's ``t0`` (``t0_us`` or ``timestamp_us - dt_us``), each t1."""
    first = samples[0]
    t0 = int(first["t0_us"]) if "t0_us" in first else int(first["timestamp_us"]) - int(first["dt_us"])
    return torch.tensor([t0] + [int(s["timestamp_us"]) for s in samples], dtype=torch.int64)


#: Sample keys :func:`run_odometry` drops after use (the trajectory needs only times and poses).
_DROPPED_KEYS = ("flow", "flow_valid", "event_mask", "histogram")


def _batch_of_one(
    sample: Mapping[str, Any], keys: Sequence[str], device: torch.device
) -> dict[str, torch.Tensor]:
    out = {}
    for k in (*keys, "intrinsics"):
        if k not in sample:
            hint = (
                " (build the dataset with include_images=True)"
                if k.startswith("image")
                else " (flow_source='ground_truth' needs ground-truth flow)"
                if k == "flow"
                else ""
            )
            raise KeyError(f"run_odometry: sample {sample.get('index', '?')} has no {k!r}{hint}")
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
    flow_source: Literal["network", "ground_truth"] = "network",
) -> OdometryResult:
    """Run TartanEVO (or the frame baseline) over the samples of one sequence and integrate a trajectory.

    Args:
        model: the network (put in eval mode here; restored afterwards).
        samples: sample dicts in time order with the model's inputs (``voxel_t0``, ``voxel_t1`` for
            TartanEVO), ``intrinsics``, ``timestamp_us`` and ``dt_us`` (or ``t0_us``);
            ``T_prev_curr`` / ``T_world_cam`` when ground truth exists.
        scale_from_gt: rescale each translation to ``||t_gt||`` (TartanVO's test protocol; needs
            ``T_prev_curr``); ``False`` keeps the network's magnitude.
        device: where to run (default: the model's device).
        progress: show a progress bar.
        total: number of samples (for the progress bar when ``samples`` has no ``len``).
        flow_source: ``"network"`` runs the whole model; ``"ground_truth"`` feeds each sample's
            ``flow`` ``(2, H, W)`` (px) to ``model.pose_head`` and never runs the flow network.

    Returns:
        :class:`OdometryResult`.

    Raises:
        ValueError: if there are no samples, ``flow_source`` is unknown, ``scale_from_gt`` is set but a
            sample has no ground truth.
        KeyError: if a sample lacks an input (``flow`` for ``flow_source="ground_truth"``).
    """
    if flow_source not in FLOW_SOURCES:
        raise ValueError(f"run_odometry: flow_source must be one of {FLOW_SOURCES}, got {flow_source!r}")
    device = torch.device(device) if device is not None else next(model.parameters()).device
    was_training = model.training
    model.eval()
    kept: list[Mapping[str, Any]] = []
    motions = []
    # Only the final flow is read, and consecutive samples share a window: the flow network upsamples
    # its last iteration only and encodes each window once (same flow, see ERAFT.forward).
    flow_options: dict[str, Any] = {}
    if isinstance(model.flow_net, ERAFT):
        flow_options = {"upsample": "last", "memo": FeatureMemo()}
    try:
        n = total if total is not None else (len(samples) if hasattr(samples, "__len__") else None)
        for sample in tqdm(samples, total=n, desc="odometry", unit="pair", disable=not progress):
            keys = model.input_keys if flow_source == "network" else ("flow",)
            batch = _batch_of_one(sample, keys, device)
            scale = None
            if scale_from_gt:
                if "T_prev_curr" not in sample:
                    raise ValueError(
                        "run_odometry: scale_from_gt=True but sample "
                        f"{sample.get('index', '?')} has no T_prev_curr"
                    )
                t_gt = torch.as_tensor(sample["T_prev_curr"], dtype=torch.float64)[:3, 3]
                scale = torch.linalg.vector_norm(t_gt).reshape(1).to(device)
            if flow_source == "network":
                inputs = (batch[keys[0]], batch[keys[1]], batch["intrinsics"])
                pose = model(*inputs, scale=scale, **flow_options).pose
            else:
                flow = batch["flow"].float()
                extra = {}
                if getattr(model.pose_head, "accepts_weights", False) and "flow_valid" in sample:
                    # the geometric head excludes the pixels whose ground-truth flow is not valid
                    valid = torch.as_tensor(sample["flow_valid"]).to(device=device, dtype=flow.dtype)
                    extra["weights"] = valid.unsqueeze(0)
                pose = model.pose_head(flow, batch["intrinsics"].to(flow.dtype), scale=scale, **extra)
            motions.append(pose.T_prev_curr[0].double().cpu())
            kept.append({k: v for k, v in sample.items() if k not in keys and k not in _DROPPED_KEYS})
    finally:
        model.train(was_training)
    if not kept:
        raise ValueError("run_odometry: no samples")
    reference = sample_reference_trajectory(kept)
    T_prev_curr = torch.stack(motions)
    estimate = integrate(
        T_prev_curr,
        reference.poses[0] if reference is not None else None,
        timestamps_us=sample_timestamps(kept),
    )
    return OdometryResult(
        estimate=estimate,
        reference=reference,
        T_prev_curr=T_prev_curr,
        scale_source="ground_truth" if scale_from_gt else "network",
        sequence=str(kept[0].get("sequence", "")),
        flow_source=flow_source,
    )


def run_frame_odometry(
    model: FrameTartanVO, samples: Iterable[Mapping[str, Any]], **kwargs: Any
) -> OdometryResult:
    """:func:`run_odometry` for the frame baseline (samples need ``image_t0`` / ``image_t1``)."""
    if not isinstance(model, FrameTartanVO):
        raise TypeError(f"run_frame_odometry: expected a FrameTartanVO, got {type(model).__name__}")
    return run_odometry(model, samples, **kwargs)
