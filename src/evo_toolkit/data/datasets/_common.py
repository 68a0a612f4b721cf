"""Helpers shared by the dataset loaders: voxel grids, histograms, event masks, frames, poses.

Private to ``evo_toolkit.data.datasets``. Pose maths is :mod:`evo_toolkit.geometry.se3`'s; this module
only looks up the samples of a pose track that bracket a query time (:func:`pose_at_time`).
"""

from __future__ import annotations

from typing import Any, Literal, Protocol

import numpy as np
import torch

from evo_toolkit.events import Events
from evo_toolkit.geometry.se3 import interpolate_pose
from evo_toolkit.utils.errors import DataFormatError

VoxelMode = Literal["dsec", "mvsec"]


def voxel_grid(events: Events, num_bins: int, normalize: bool, mode: VoxelMode = "dsec") -> torch.Tensor:
    """``(num_bins, H, W)`` float32 voxel grid of ``events`` (``representations.events_to_voxel_grid``).

    ``mode="dsec"`` is E-RAFT's DSEC grid (trilinear in x, y, t); ``mode="mvsec"`` is E-RAFT's MVSEC
    grid (linear in t, integer pixels). Imported lazily, so codecs and event windows work without it.
    """
    from evo_toolkit.representations import events_to_voxel_grid

    return events_to_voxel_grid(events, num_bins=num_bins, normalize=normalize, mode=mode)


def histogram(events: Events) -> torch.Tensor:
    """``(2, H, W)`` float32 per-polarity event counts (EV-FlowNet's input) of ``events``.

    :func:`evo_toolkit.representations.events_to_histogram`: channel 0 = positive, channel 1 = negative
    events (both >= 0); float (rectified) coordinates are truncated toward zero and pixels outside the
    sensor are dropped. Imported lazily, like :func:`voxel_grid`.
    """
    from evo_toolkit.representations import events_to_histogram

    return events_to_histogram(events)


def gray_frame(image: np.ndarray, size: tuple[int, int], where: str) -> torch.Tensor:
    """An 8-bit grayscale frame ``(H, W)`` as a ``(1, H, W)`` float32 tensor in ``[0, 1]`` (``value / 255``).

    Args:
        image: ``(H, W)`` uint8 frame.
        size: the sample's ``(height, width)``; the frame must have it (no resizing here).
        where: file / dataset name for error messages.

    Raises:
        DataFormatError: if the frame is not ``(H, W)`` uint8 of the expected size.
    """
    a = np.asarray(image)
    if a.dtype != np.uint8 or a.ndim != 2:
        raise DataFormatError(f"{where}: expected an (H, W) uint8 grayscale frame, got {a.shape} {a.dtype}")
    if tuple(a.shape) != tuple(size):
        raise DataFormatError(f"{where}: frame is {tuple(a.shape)} but the sample is {tuple(size)} (H, W)")
    return torch.from_numpy(a.astype(np.float32) / np.float32(255.0)).unsqueeze(0)


def event_mask(events: Events) -> torch.Tensor:
    """``(H, W)`` bool: pixels holding >= 1 event.

    Float coordinates are rounded to the nearest pixel; events that round outside the sensor are ignored.
    """
    h, w = events.height, events.width
    mask = torch.zeros(h * w, dtype=torch.bool, device=events.device)
    if len(events) == 0:
        return mask.view(h, w)
    if events.is_rectified:
        x = torch.round(events.x).long()
        y = torch.round(events.y).long()
    else:
        x, y = events.x.long(), events.y.long()
    keep = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    mask[(y[keep] * w + x[keep])] = True
    return mask.view(h, w)


def apply_rectify_map(events: Events, rectify_map: np.ndarray | torch.Tensor, where: str) -> Events:
    """Map raw integer events through ``rectify_map[y, x] = (x_rect, y_rect)``: float32 coordinates.

    No event is dropped here: coordinates that land outside the sensor stay as they are and the
    voxel grid drops the splat corners outside the sensor, as E-RAFT does.
    """
    m = torch.as_tensor(rectify_map)
    h, w = int(m.shape[0]), int(m.shape[1])
    if (events.height, events.width) != (h, w):
        raise DataFormatError(f"{where}: rectify map is {(h, w)} but events are "
                              f"{(events.height, events.width)}")
    if events.is_rectified:
        raise DataFormatError(f"{where}: events are already rectified (float coordinates)")
    xy = m[events.y.long(), events.x.long()]
    return Events(x=xy[:, 0].contiguous().to(torch.float32), y=xy[:, 1].contiguous().to(torch.float32),
                  t=events.t, p=events.p, height=h, width=w, validate=False)


def pose_at_time(timestamps_us: np.ndarray, poses: np.ndarray, t_us: int) -> np.ndarray | None:
    """Pose at ``t_us`` from a sorted pose track: linear in translation, slerp in rotation (float64).

    The bracketing samples are interpolated with :func:`evo_toolkit.geometry.se3.interpolate_pose`.

    Args:
        timestamps_us: ``(P,)`` int64 µs, sorted.
        poses: ``(P, 4, 4)`` float64 ``T_world_cam``.
        t_us: query time (µs).

    Returns:
        ``(4, 4)`` float64, or ``None`` when ``t_us`` is outside ``[timestamps_us[0], timestamps_us[-1]]``
        (no extrapolation).
    """
    ts = timestamps_us
    if ts.size == 0 or t_us < ts[0] or t_us > ts[-1]:
        return None
    j = int(np.searchsorted(ts, t_us, side="right"))
    if j >= ts.size:
        return poses[-1].copy()
    i = j - 1
    if ts[i] == t_us:
        return poses[i].copy()
    a = (t_us - ts[i]) / float(ts[j] - ts[i])
    out = interpolate_pose(torch.from_numpy(poses[i]), torch.from_numpy(poses[j]), a)
    return out.numpy()


class _WindowReader(Protocol):
    def window(self, t0_us: int, t1_us: int) -> Events: ...


def frame_window(
    frames: np.ndarray, frame_ts: np.ndarray, dt_frames: int, index: int
) -> tuple[int, int, int]:
    """``(frame i, t0_us, t1_us)`` of item ``index`` of a frame-paced dataset.

    ``frames`` holds the first frame of every item, ``frame_ts`` the frame times (µs); the item spans
    frames ``i`` to ``i + dt_frames``.

    Raises:
        IndexError: for an index outside ``[-len(frames), len(frames))``.
    """
    n = int(frames.size)
    if not -n <= index < n:
        raise IndexError(f"index {index} out of range for {n} samples")
    i = int(frames[index])
    return i, int(frame_ts[i]), int(frame_ts[i + dt_frames])


def flow_window_events(reader: _WindowReader, t0_us: int, t1_us: int) -> tuple[Events, Events]:
    """The events of ``[t0 - (t1 - t0), t0)`` and of ``[t0, t1)`` (E-RAFT's two voxel-grid windows)."""
    return reader.window(t0_us - (t1_us - t0_us), t0_us), reader.window(t0_us, t1_us)


def reject_images(include_images: bool, dataset: str, why: str) -> None:
    """Raise ``DataFormatError`` when frames are asked of a dataset without event-aligned frames."""
    if include_images:
        raise DataFormatError(f"{dataset}: include_images=True, but {why}")


def event_sample(
    prev: Events,
    curr: Events,
    window_us: tuple[int, int],
    sequence: str,
    index: int,
    num_bins: int,
    normalize: bool,
    mode: VoxelMode = "dsec",
    include_histogram: bool = False,
) -> dict[str, Any]:
    """The event part of a sample dict (``docs/conventions.md``, Samples).

    Args:
        prev: events of the window before the flow window (-> ``voxel_t0``).
        curr: events of the flow window ``[t0, t1)`` (-> ``voxel_t1``, ``event_mask``, ``histogram``).
        window_us: ``(t0, t1)`` of the flow window, µs.
        sequence: sequence name.
        index: the dataset's own index of the sample (frame or row number).
        num_bins: voxel-grid bins.
        normalize: normalise the voxel grids (E-RAFT).
        mode: voxel-grid construction, ``"dsec"`` or ``"mvsec"``.
        include_histogram: add ``histogram`` (per-polarity counts of ``curr``).

    Returns:
        ``{"voxel_t0", "voxel_t1", "event_mask", "dt_us", "t0_us", "timestamp_us", "sequence", "index"}``
        (+ ``"histogram"``).
    """
    t0, t1 = window_us
    sample: dict[str, Any] = {
        "voxel_t0": voxel_grid(prev, num_bins, normalize, mode),
        "voxel_t1": voxel_grid(curr, num_bins, normalize, mode),
        "event_mask": event_mask(curr),
        "dt_us": t1 - t0,
        "t0_us": t0,
        "timestamp_us": t1,
        "sequence": sequence,
        "index": index,
    }
    if include_histogram:
        sample["histogram"] = histogram(curr)
    return sample
