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

Flow source. ``run_odometry(..., flow_source="ground_truth")`` feeds each sample's ground-truth flow
to the pose head instead of the flow network's estimate: the thesis' stage-1 setting, which measures
the pose head alone and so separates flow error from pose error. A checkpoint file can carry the
stage-1 head (trained on ground-truth flow) beside the stage-2 head (``load_tartanevo(...,
pose_head="stage1")``); every result carries its ``flow_source``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import torch
from torch import nn
from tqdm.auto import tqdm

from evo_toolkit.pose import FlowPoseHead, PoseHeadOutput
from evo_toolkit.trajectory import Trajectory, integrate
from evo_toolkit.utils.checks import check_shape

__all__ = [
    "FLOW_SOURCES",
    "OdometryOutput",
    "OdometryResult",
    "POSE_HEAD_CHOICES",
    "TartanEVO",
    "checkpoint_pose_heads",
    "default_checkpoint",
    "load_pose_head",
    "load_tartanevo",
    "load_tartanevo_for",
    "run_odometry",
    "sample_reference_trajectory",
    "save_tartanevo",
]

#: Where the pose head's flow comes from (:func:`run_odometry`).
FLOW_SOURCES = ("network", "ground_truth")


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

    def forward(
        self,
        voxel_t0: torch.Tensor,
        voxel_t1: torch.Tensor,
        intrinsics: torch.Tensor,
        scale: torch.Tensor | float | None = None,
        flow_init: torch.Tensor | None = None,
    ) -> OdometryOutput:
        """Run the network on a batch of voxel-grid pairs."""
        return self._step(voxel_t0, voxel_t1, intrinsics, scale, flow_init)

    def _step(
        self,
        input_t0: torch.Tensor,
        input_t1: torch.Tensor,
        intrinsics: torch.Tensor,
        scale: torch.Tensor | float | None,
        flow_init: torch.Tensor | None,
    ) -> OdometryOutput:
        from evo_toolkit.flow.predict import predict_flow

        k0, k1 = self.input_keys
        check_shape(input_t0, "B C H W", k0)
        check_shape(input_t1, "B C H W", k1)
        check_shape(intrinsics, "B 4", "intrinsics")
        preds, flow_low = predict_flow(
            self.flow_net, {k0: input_t0, k1: input_t1}, iters=self.flow_iters, flow_init=flow_init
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
        flow_source: ``"network"`` (the flow backbone's estimate) or ``"ground_truth"`` (the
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
    T_first = T1 @ torch.linalg.inv(torch.as_tensor(first["T_prev_curr"], dtype=torch.float64).reshape(4, 4))
    poses = [T_first] + [
        torch.as_tensor(s["T_world_cam"], dtype=torch.float64).reshape(4, 4) for s in samples
    ]
    return Trajectory(_timestamps(samples), torch.stack(poses))


def _timestamps(samples: list[Mapping[str, Any]]) -> torch.Tensor:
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
                pose = model(batch[keys[0]], batch[keys[1]], batch["intrinsics"], scale=scale).pose
            else:
                flow = batch["flow"].float()
                pose = model.pose_head(flow, batch["intrinsics"].to(flow.dtype), scale=scale)
            motions.append(pose.T_prev_curr[0].double().cpu())
            kept.append({k: v for k, v in sample.items() if k not in keys and k not in _DROPPED_KEYS})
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
        flow_source=flow_source,
    )


# ------------------------------------------------------------------------------- checkpoints
CHECKPOINT_FORMAT = "evo_toolkit-tartanevo"
DEFAULT_CHECKPOINT_NAME = "tartanevo_small.pt"


def default_checkpoint() -> Path:
    """Path of the small TartanEVO checkpoint shipped in the package (``evo_toolkit/assets/``).

    Raises:
        FileNotFoundError: if the package was installed without it.
    """
    path = Path(__file__).resolve().parent / "assets" / DEFAULT_CHECKPOINT_NAME
    if not path.is_file():
        raise FileNotFoundError(
            f"the shipped checkpoint is missing: {path} (reinstall the package, or pass --checkpoint)"
        )
    return path


def _eraft_from_state_dict(sd: Mapping[str, torch.Tensor]) -> nn.Module:
    """Build the :class:`~evo_toolkit.flow.ERAFT` preset whose state_dict shapes match ``sd`` exactly."""
    from evo_toolkit.flow import ERAFT, ERAFT_PRESETS
    from evo_toolkit.utils.errors import CheckpointError

    first = next((v for k, v in sd.items() if k.startswith("fnet.conv1.") and k.endswith("weight")), None)
    if first is None:
        raise CheckpointError("flow weights: no E-RAFT feature encoder (fnet.conv1.weight) found")
    in_channels = int(first.shape[1])
    for preset in ERAFT_PRESETS:
        net = ERAFT(in_channels=in_channels, preset=preset)
        own = net.state_dict()
        if set(own) == set(sd) and all(own[k].shape == sd[k].shape for k in own):
            net.load_state_dict(dict(sd), strict=True)
            return net
    raise CheckpointError(
        f"flow weights: shapes match no E-RAFT preset ({sorted(ERAFT_PRESETS)}) "
        f"with in_channels={in_channels}"
    )


def _pose_head_from_state_dict(sd: Mapping[str, torch.Tensor], where: str) -> FlowPoseHead:
    """Build the :class:`~evo_toolkit.pose.FlowPoseHead` whose pose-net preset matches ``sd`` exactly."""
    from evo_toolkit.pose.tartanvo import POSE_NET_PRESETS, TartanVOPoseNet
    from evo_toolkit.utils.errors import CheckpointError

    for preset in POSE_NET_PRESETS:
        head = FlowPoseHead(TartanVOPoseNet(preset))
        own = head.state_dict()
        if set(own) == set(sd) and all(own[k].shape == sd[k].shape for k in own):
            head.load_state_dict(dict(sd), strict=True)
            return head
    raise CheckpointError(
        f"{where}: pose-head weights match no TartanVOPoseNet preset ({sorted(POSE_NET_PRESETS)})"
    )


def _read_torch_file(path: Path) -> Any:
    """``torch.load(path, weights_only=True)`` on the CPU, with the errors of the loaders below.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if it cannot be read as a torch file (corrupt, truncated, other format).
    """
    from evo_toolkit.utils.errors import CheckpointError

    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # corrupt / truncated / not a torch file
        raise CheckpointError(
            f"{path}: cannot be read as a torch checkpoint ({type(e).__name__}: {e})"
        ) from e


def load_pose_head(path: str | Path) -> FlowPoseHead:
    """The pose head of a PoseModule Lightning checkpoint (stage 1 or 2), preset recognised from shapes.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the file is unreadable, has no ``pose_head.*`` weights, or they match no preset.
    """
    from evo_toolkit.utils.errors import CheckpointError

    path = Path(path)
    blob = _read_torch_file(path)
    sd = blob.get("state_dict") if isinstance(blob, dict) else None
    pose_sd = {k[len("pose_head.") :]: v for k, v in (sd or {}).items() if k.startswith("pose_head.")}
    if not pose_sd:
        raise CheckpointError(f"{path}: not a PoseModule Lightning checkpoint (no pose_head.* weights)")
    return _pose_head_from_state_dict(pose_sd, str(path)).eval()


def _atomic_torch_save(obj: Any, path: Path) -> Path:
    """``torch.save`` to a temporary file next to ``path``, renamed on success."""
    import os
    import tempfile

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_tartanevo(
    model: TartanEVO,
    path: str | Path,
    metadata: Mapping[str, Any] | None = None,
    half: bool = False,
    stage1_head: FlowPoseHead | None = None,
) -> Path:
    """Save a TartanEVO network as one self-describing file (atomic write).

    The file is ``{"format": "evo_toolkit-tartanevo", "flow_net": state_dict, "pose_head": state_dict,
    "flow_iters": int, "metadata": {...}}`` (plus ``"stage1_pose_head"`` when given);
    :func:`load_tartanevo` rebuilds the E-RAFT and pose-net presets from the weight shapes, so no
    config file is needed.

    Args:
        model: the network.
        path: destination file.
        metadata: JSON-like information stored beside the weights (training recipe, data, metrics).
        half: store floating-point tensors as float16 (half the size; :func:`load_tartanevo` converts
            them back to float32, so a reloaded model differs from the original by float16 rounding).
        stage1_head: the stage-1 pose head (trained on ground-truth flow), stored beside the model's
            stage-2 head for ground-truth-flow evaluation (``load_tartanevo(..., pose_head="stage1")``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def _pack(sd: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        out = {}
        for k, v in sd.items():
            v = v.detach().cpu()
            out[k] = v.half() if half and v.is_floating_point() else v
        return out

    blob = {
        "format": CHECKPOINT_FORMAT,
        "flow_net": _pack(model.flow_net.state_dict()),
        "pose_head": _pack(model.pose_head.state_dict()),
        "flow_iters": int(model.flow_iters),
        "metadata": dict(metadata or {}),
    }
    if stage1_head is not None:
        blob["stage1_pose_head"] = _pack(stage1_head.state_dict())
    return _atomic_torch_save(blob, path)


#: Which pose head :func:`load_tartanevo` puts into the model.
PoseHeadChoice = Literal["stage2", "stage1"]
#: The ``pose_head`` values of :func:`load_tartanevo_for` (``"auto"``: chosen for the flow source).
POSE_HEAD_CHOICES = ("auto", "stage2", "stage1")


def load_tartanevo(
    path: str | Path, flow_iters: int | None = None, pose_head: PoseHeadChoice = "stage2"
) -> tuple[TartanEVO, dict[str, Any]]:
    """Load TartanEVO from a :func:`save_tartanevo` file or a stage-2 PoseModule Lightning checkpoint.

    Both weight sets load with ``strict=True``; the E-RAFT preset is recognised from the shapes.

    Args:
        path: the file.
        flow_iters: E-RAFT iterations (default: the file's).
        pose_head: ``"stage2"`` (the head fine-tuned on the flow network's output: TartanEVO) or
            ``"stage1"`` (the head trained on ground-truth flow, for ``run_odometry(...,
            flow_source="ground_truth")``; only in files exported with one).

    Returns:
        ``(model, metadata)`` — the model on the CPU in eval mode, and the file's metadata (for a
        Lightning checkpoint: its epoch and global step) with ``"pose_heads"``: the heads the file holds.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the file holds neither format, weights do not match, or the requested
            pose head is not in the file.
        ValueError: on an unknown ``pose_head``.
    """
    if pose_head not in ("stage2", "stage1"):
        raise ValueError(f"load_tartanevo: pose_head must be 'stage2' or 'stage1', got {pose_head!r}")
    path = Path(path)
    return _build_tartanevo(_read_torch_file(path), path, flow_iters, pose_head)


def _pose_heads_in(blob: Any) -> list[PoseHeadChoice]:
    """The pose heads a read checkpoint holds (a Lightning stage-2 checkpoint: only ``"stage2"``)."""
    is_file = isinstance(blob, dict) and blob.get("format") == CHECKPOINT_FORMAT
    return ["stage2", "stage1"] if is_file and "stage1_pose_head" in blob else ["stage2"]


def _build_tartanevo(
    blob: Any, path: Path, flow_iters: int | None, pose_head: PoseHeadChoice
) -> tuple[TartanEVO, dict[str, Any]]:
    """:func:`load_tartanevo` on a file already read by :func:`_read_torch_file`."""
    from evo_toolkit.utils.errors import CheckpointError

    heads = _pose_heads_in(blob)
    if isinstance(blob, dict) and blob.get("format") == CHECKPOINT_FORMAT:
        if pose_head not in heads:
            raise CheckpointError(
                f"{path}: holds no stage-1 pose head (export one with "
                "`evo-toolkit export STAGE2.ckpt --stage1 STAGE1.ckpt`)"
            )
        head_key = "pose_head" if pose_head == "stage2" else "stage1_pose_head"
        flow_sd, pose_sd = (
            {k: v.float() if v.is_floating_point() else v for k, v in blob[key].items()}
            for key in ("flow_net", head_key)
        )
        iters = int(blob.get("flow_iters", 12))
        meta = {**dict(blob.get("metadata", {})), "pose_heads": list(heads)}
    elif isinstance(blob, dict) and "state_dict" in blob:
        sd = blob["state_dict"]
        flow_sd = {k[len("flow_net.") :]: v for k, v in sd.items() if k.startswith("flow_net.")}
        pose_sd = {k[len("pose_head.") :]: v for k, v in sd.items() if k.startswith("pose_head.")}
        if not flow_sd or not pose_sd:
            raise CheckpointError(
                f"{path}: a Lightning checkpoint without both flow_net.* and pose_head.* weights "
                "(a stage-2 PoseModule checkpoint is needed; a stage-1 one has no flow network)"
            )
        if pose_head != "stage2":
            raise CheckpointError(f"{path}: a stage-2 Lightning checkpoint holds no stage-1 pose head")
        iters = int(blob.get("hyper_parameters", {}).get("flow_iters", 12))
        meta = {"epoch": blob.get("epoch"), "global_step": blob.get("global_step"), "pose_heads": list(heads)}
    else:
        raise CheckpointError(f"{path}: not an {CHECKPOINT_FORMAT} file nor a Lightning checkpoint")
    flow_net = _eraft_from_state_dict(flow_sd)
    head = _pose_head_from_state_dict(pose_sd, str(path))
    model = TartanEVO(flow_net, head, flow_iters=flow_iters if flow_iters is not None else iters)
    return model.eval(), meta


def load_tartanevo_for(
    path: str | Path,
    flow_source: Literal["network", "ground_truth"] = "network",
    pose_head: Literal["auto", "stage2", "stage1"] = "auto",
    flow_iters: int | None = None,
) -> tuple[TartanEVO, dict[str, Any], PoseHeadChoice]:
    """:func:`load_tartanevo` with the pose head that suits ``flow_source``.

    ``pose_head="auto"`` takes the stage-1 head (trained on ground-truth flow) for
    ``flow_source="ground_truth"`` when the file has one, and the stage-2 head otherwise.

    Returns:
        ``(model, metadata, head)`` with ``head`` the pose head put into the model.

    Raises:
        ValueError: on an unknown ``flow_source`` or ``pose_head``.
        FileNotFoundError, CheckpointError: as :func:`load_tartanevo` (also for ``"stage1"`` on a
            file without one).
    """
    if flow_source not in FLOW_SOURCES:
        raise ValueError(f"flow_source must be one of {FLOW_SOURCES}, got {flow_source!r}")
    if pose_head not in POSE_HEAD_CHOICES:
        raise ValueError(f"pose_head must be one of {POSE_HEAD_CHOICES}, got {pose_head!r}")
    path = Path(path)
    blob = _read_torch_file(path)
    head: PoseHeadChoice
    if pose_head == "auto":
        head = "stage1" if flow_source == "ground_truth" and "stage1" in _pose_heads_in(blob) else "stage2"
    else:
        head = pose_head
    model, meta = _build_tartanevo(blob, path, flow_iters, head)
    return model, meta, head


def checkpoint_pose_heads(path: str | Path) -> list[PoseHeadChoice]:
    """The pose heads a TartanEVO file or stage-2 checkpoint holds (``["stage2"]`` or with ``"stage1"``).

    Raises:
        FileNotFoundError, CheckpointError: as :func:`load_tartanevo` for a missing or unreadable file.
    """
    return _pose_heads_in(_read_torch_file(Path(path)))


# ------------------------------------------------------------------ frame baseline (TartanVO on frames)
FRAME_CHECKPOINT_FORMAT = "evo_toolkit-frame-tartanvo"

import typing as _typing  # noqa: E402 - the frame-baseline block is appended to this module

if _typing.TYPE_CHECKING:
    from evo_toolkit.flow.frames import FrameRAFT

__all__ += [  # extended here so the frame baseline stays in one block
    "FrameTartanVO",
    "load_frame_tartanvo",
    "run_frame_odometry",
    "save_frame_tartanvo",
]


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

    def forward(
        self,
        image_t0: torch.Tensor,
        image_t1: torch.Tensor,
        intrinsics: torch.Tensor,
        scale: torch.Tensor | float | None = None,
        flow_init: torch.Tensor | None = None,
    ) -> OdometryOutput:
        """Run the network on a batch of frame pairs."""
        return self._step(image_t0, image_t1, intrinsics, scale, flow_init)


def run_frame_odometry(
    model: FrameTartanVO, samples: Iterable[Mapping[str, Any]], **kwargs: Any
) -> OdometryResult:
    """:func:`run_odometry` for the frame baseline (samples need ``image_t0`` / ``image_t1``)."""
    if not isinstance(model, FrameTartanVO):
        raise TypeError(f"run_frame_odometry: expected a FrameTartanVO, got {type(model).__name__}")
    return run_odometry(model, samples, **kwargs)


def _frame_raft_config(net: FrameRAFT) -> dict[str, Any]:
    """The :class:`~evo_toolkit.flow.FrameRAFT` constructor arguments that rebuild ``net`` exactly."""
    sd = net.state_dict()

    def out(key: str) -> int:
        return int(sd[key].shape[0])

    return {
        "in_channels": int(sd["fnet.conv1.weight"].shape[1]),
        "iters": int(net.iters),
        "preset": str(net.preset),
        "feature_dim": int(net.feature_dim),
        "context_dim": int(net.context_dim),
        "hidden_dim": int(net.hidden_dim),
        "corr_levels": int(net.corr_levels),
        "corr_radius": int(net.corr_radius),
        "encoder_dims": [
            out("fnet.conv1.weight"),
            out("fnet.layer2.0.conv1.weight"),
            out("fnet.layer3.0.conv1.weight"),
        ],
        "motion_dims": [
            out("update_block.encoder.convc1.weight"),
            out("update_block.encoder.convc2.weight"),
            out("update_block.encoder.convf1.weight"),
            out("update_block.encoder.convf2.weight"),
            out("update_block.encoder.conv.weight") + 2,
        ],
        "head_dim": out("update_block.flow_head.conv1.weight"),
        "warm_start": bool(net.warm_start),
        "corr_impl": str(net.corr_impl),
        "context_from": str(net.context_from),
    }


def save_frame_tartanvo(
    model: FrameTartanVO, path: str | Path, metadata: Mapping[str, Any] | None = None
) -> Path:
    """Save the frame baseline as one self-describing file (atomic write), like :func:`save_tartanevo`.

    The file is ``{"format": "evo_toolkit-frame-tartanvo", "flow_net": state_dict, "flow_config":
    FrameRAFT arguments, "pose_head": state_dict, "flow_iters": int, "metadata": {...}}``; plain tensors
    and containers only, so :func:`load_frame_tartanvo` reads it with ``weights_only=True``.

    Raises:
        TypeError: if ``model`` is not a :class:`FrameTartanVO`.
    """
    if not isinstance(model, FrameTartanVO):
        raise TypeError(f"save_frame_tartanvo: expected a FrameTartanVO, got {type(model).__name__}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": FRAME_CHECKPOINT_FORMAT,
        "flow_net": {k: v.detach().cpu() for k, v in model.flow_net.state_dict().items()},
        "flow_config": _frame_raft_config(model.flow_net),
        "pose_head": {k: v.detach().cpu() for k, v in model.pose_head.state_dict().items()},
        "flow_iters": int(model.flow_iters),
        "metadata": dict(metadata or {}),
    }
    return _atomic_torch_save(blob, path)


def load_frame_tartanvo(
    path: str | Path, flow_iters: int | None = None
) -> tuple[FrameTartanVO, dict[str, Any]]:
    """Load the frame baseline saved by :func:`save_frame_tartanvo` (both weight sets with ``strict=True``).

    Args:
        path: the file.
        flow_iters: override the saved RAFT iteration count.

    Returns:
        ``(model, metadata)``: the model on the CPU in eval mode and the file's metadata.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the file is not a frame-baseline file (e.g. a TartanEVO one) or the weights
            do not match.
    """
    from evo_toolkit.flow.frames import FrameRAFT
    from evo_toolkit.flow.weights import load_state_dict_strict
    from evo_toolkit.utils.errors import CheckpointError

    path = Path(path)
    blob = _read_torch_file(path)
    if not isinstance(blob, dict) or blob.get("format") != FRAME_CHECKPOINT_FORMAT:
        found = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        hint = " (a TartanEVO file: use load_tartanevo)" if found == CHECKPOINT_FORMAT else ""
        raise CheckpointError(f"{path}: not an {FRAME_CHECKPOINT_FORMAT} file (found {found!r}){hint}")
    for key in ("flow_net", "flow_config", "pose_head"):
        if not isinstance(blob.get(key), dict):
            raise CheckpointError(f"{path}: field {key!r} missing or not a mapping")
    try:
        flow_net = FrameRAFT(**blob["flow_config"])
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: flow_config does not build a FrameRAFT ({e})") from e
    load_state_dict_strict(flow_net, blob["flow_net"], f"{path} [flow_net]")
    head = _pose_head_from_state_dict(blob["pose_head"], str(path))
    iters = flow_iters if flow_iters is not None else int(blob.get("flow_iters", 12))
    model = FrameTartanVO(flow_net, head, flow_iters=iters)
    return model.eval(), dict(blob.get("metadata", {}))
