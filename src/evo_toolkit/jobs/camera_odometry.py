"""``evo-toolkit odometry --data <camera file>``: TartanEVO on a user's own recording (no ground truth).

:func:`run_odometry_any` is the ``odometry`` subcommand's job: a camera recording (any format of
:mod:`evo_toolkit.formats.cameras`) or a single ``events.h5`` goes to :func:`run_camera_odometry`,
folders of sequences to :func:`evo_toolkit.jobs.odometry.run_odometry_command` as before.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["run_camera_odometry", "run_odometry_any", "is_event_file"]

_CAMERA_ONLY = ("intrinsics", "height", "width", "t_start", "t_end")


def is_event_file(path: str | os.PathLike) -> bool:
    """A camera recording or a lone ``.h5`` event file (not a dataset folder)."""
    from evo_toolkit.formats.cameras import is_camera_file

    p = Path(path)
    return is_camera_file(p) or (p.is_file() and p.suffix.lower() in (".h5", ".hdf5"))


def _cached_h5(data: Path, out: Path, height: int | None, width: int | None, progress: bool) -> Path:
    """``data`` itself if it is an ``.h5``, else its conversion under ``out`` (reused while unchanged)."""
    if data.suffix.lower() in (".h5", ".hdf5"):
        return data
    from evo_toolkit.formats._io import write_text_atomic
    from evo_toolkit.jobs.convert import convert_events

    h5, stamp = out / "events.h5", out / "events_source.json"
    st = data.stat()
    source = {"path": str(data.resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns}
    if h5.is_file() and stamp.is_file() and json.loads(stamp.read_text()) == source:
        print(f"events: reusing {h5} (converted from {data})")
        return h5
    info = convert_events(data, h5, height=height, width=width, progress=progress, overwrite=True)
    write_text_atomic(stamp, json.dumps(source))
    print(f"events: {info['num_events']:,} events of {data} ({info['format']}) converted to {h5}")
    return h5


def run_camera_odometry(
    data: str | os.PathLike,
    intrinsics: Sequence[float],
    output: str | os.PathLike = "outputs/odometry",
    checkpoint: str | None = None,
    frame_rate_hz: float = 10.0,
    height: int | None = None,
    width: int | None = None,
    t_start_us: int | None = None,
    t_end_us: int | None = None,
    device: str = "cpu",
    num_bins: int | None = None,
    flow_iters: int | None = None,
    progress: bool = True,
    pose_head: str = "geometric",
) -> dict[str, Any]:
    """TartanEVO over one event recording: a TUM trajectory and a plot (translation scale: the network's).

    Args:
        data: a camera recording or an ``events.h5``.
        intrinsics: ``[fx, fy, cx, cy]`` (px) of the event camera.
        output: folder of the outputs (``<name>_estimate.tum``, ``<name>_trajectory.png``,
            ``metrics.json``, and the converted ``events.h5``).
        checkpoint: TartanEVO file (default: the shipped small checkpoint).
        frame_rate_hz: pose rate; each voxel window lasts ``1 / frame_rate_hz`` s.
        height: sensor height for files that do not state it (with ``width``).
        width: sensor width.
        t_start_us: first µs used (the recording's clock).
        t_end_us: last µs used.
        device: torch device.
        num_bins: voxel-grid bins (default: the checkpoint's; another value is an error).
        flow_iters: E-RAFT iterations (default: the checkpoint's).
        progress: progress bars.
        pose_head: ``"auto"`` (the checkpoint's stage-2 head), ``"stage2"``, ``"stage1"`` or
            ``"geometric"`` (two-view geometry on the network's flow), as ``--pose-head``.

    Returns:
        ``{"sequence", "num_poses", "trajectory"}`` (the TUM file's path).
    """
    import torch

    from evo_toolkit.data.datasets.event_file import EventFileSequence
    from evo_toolkit.evaluation import write_odometry_outputs
    from evo_toolkit.odometry import default_checkpoint, load_tartanevo_for, resolve_num_bins, run_odometry

    ckpt = checkpoint or default_checkpoint()
    model, _, pose_head = load_tartanevo_for(ckpt, "network", pose_head, flow_iters=flow_iters)  # type: ignore[arg-type]
    model.to(torch.device(device))
    num_bins = resolve_num_bins(model, num_bins, str(ckpt))
    out = Path(output)
    src = Path(data)
    h5 = _cached_h5(src, out, height, width, progress)
    name = src.stem if src.is_file() else src.name
    dataset = EventFileSequence(
        h5, intrinsics, frame_rate_hz=frame_rate_hz, num_bins=num_bins, t_start_us=t_start_us,
        t_end_us=t_end_us, name=name,
    )  # fmt: skip
    samples = (dataset[i] for i in range(len(dataset)))
    result = run_odometry(model, samples, scale_from_gt=False, progress=progress, total=len(dataset))
    meta = {
        "scale_source": "network",
        "flow_source": "network",
        "pose_head": pose_head,
        "checkpoint": str(ckpt),
        "source": str(src),
        "frame_rate_hz": frame_rate_hz,
        "intrinsics": list(dataset.intrinsics),
        "sequences": {},
    }
    write_odometry_outputs([result], meta, out)
    tum = out / f"{result.sequence}_estimate.tum"
    print(
        f"written: {tum} ({len(dataset) + 1} poses at {frame_rate_hz:g} Hz, translation scale from the "
        f"network: no ground truth), {out / (result.sequence + '_trajectory.png')}"
    )
    return {"sequence": result.sequence, "num_poses": len(dataset) + 1, "trajectory": str(tum)}


def run_odometry_any(data: str, **kwargs: Any) -> Any:
    """The ``odometry`` subcommand: an event file -> :func:`run_camera_odometry`, a folder -> the dataset job.

    Raises:
        ValueError: camera-only options for a folder, a missing ``--intrinsics`` for a file, or
            options that need ground truth (``--scale gt``, ``--flow-source ground_truth``).
    """
    extras = {k: kwargs.pop(k, None) for k in _CAMERA_ONLY}
    if not is_event_file(data):
        given = [k for k, v in extras.items() if v is not None]
        if given:
            raise ValueError(
                f"--{', --'.join(g.replace('_', '-') for g in given)}: only for a camera recording or an "
                f"events.h5 as --data, not a dataset folder ({data})"
            )
        from evo_toolkit.jobs.odometry import run_odometry_command

        return run_odometry_command(data, **kwargs)
    if extras["intrinsics"] is None:
        raise ValueError(f"{data}: an event file has no calibration; pass --intrinsics FX FY CX CY (px)")
    if kwargs.get("flow_source", "network") != "network":
        raise ValueError(
            f"{data}: --flow-source ground_truth needs ground-truth flow, which a recording lacks"
        )
    if kwargs.get("scale") == "gt":
        print("note: no ground truth in an event file: translation scale from the network (--scale network)")
    return run_camera_odometry(
        data,
        extras["intrinsics"],
        output=kwargs.get("output", "outputs/odometry"),
        checkpoint=kwargs.get("checkpoint"),
        frame_rate_hz=kwargs.get("frame_rate_hz") or 10.0,
        height=extras["height"],
        width=extras["width"],
        t_start_us=extras["t_start"],
        t_end_us=extras["t_end"],
        device=kwargs.get("device", "cpu"),
        num_bins=kwargs.get("num_bins"),
        flow_iters=kwargs.get("flow_iters"),
        progress=kwargs.get("progress", True),
        pose_head=kwargs.get("pose_head", "auto"),
    )
