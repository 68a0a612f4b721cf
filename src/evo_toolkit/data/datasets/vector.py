"""VECtor odometry dataset (as DEVO consumes VECtor): voxel pairs over frame windows plus GT poses.

See :mod:`evo_toolkit.formats.vector` for the layout and conventions. Windows are defined on the
left camera's frame timestamps: sample ``i`` uses ``t0 = ts[i]``, ``t1 = ts[i + dt_frames]``;
``voxel_t1`` holds the events of ``[t0, t1)``, ``voxel_t0`` those of ``[t0 - (t1 - t0), t0)``. DEVO
itself slices ``[ts[i], ts[i] + 2 x mean period)`` (half for ``*_fast``), i.e. ``dt_frames=2`` here
gives its window length (not its overlap pattern).

``include_histogram=True`` adds ``histogram`` ``(2, H, W)`` float32, EV-FlowNet's per-polarity counts
of ``[t0, t1)`` (of the undistorted float coordinates when ``undistort=True``, truncated to pixels).
Frames are not offered: VECtor's ``<seq>1.synced.left_camera/*.png`` come from the regular camera
(1224x1024, another sensor and viewpoint), not from the 640x480 event camera, so there are no frames
registered to the event samples; ``include_images=True`` raises.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from evo_toolkit.data.datasets._common import (
    apply_rectify_map,
    event_sample,
    flow_window_events,
    frame_window,
    pose_at_time,
    reject_images,
)
from evo_toolkit.events import Events
from evo_toolkit.events.h5 import EventReader
from evo_toolkit.formats import vector as fmt
from evo_toolkit.geometry.se3 import relative_pose
from evo_toolkit.utils.errors import DataFormatError

__all__ = ["VECtorOdometry"]


class VECtorOdometry(Dataset):
    """VECtor sequences for event odometry: ``voxel_t0``, ``voxel_t1``, ``T_prev_curr``, ``T_world_cam``.

    GT ``T_world_body`` (mocap) is moved to the left event camera with the calibration
    (``T_world_ev = T_world_body @ inv(T_cam0_body) @ T_cam0_cam2``) and interpolated at ``t0``/``t1``
    (linear translation, slerp rotation); windows outside the GT range are dropped. With
    ``undistort=True`` events are undistorted like DEVO (``getOptimalNewCameraMatrix(alpha=0)`` +
    ``undistortPointsIter``) into float coordinates and ``intrinsics`` is the new camera matrix;
    otherwise raw integer events and the raw ``[fx, fy, cx, cy]`` (distortion ignored).

    Keys: ``voxel_t0``, ``voxel_t1`` ``(num_bins, 480, 640)``, ``event_mask``, ``T_prev_curr``,
    ``T_world_cam`` ``(4, 4)`` float64, ``intrinsics`` ``(4,)``, ``dt_us``, ``t0_us``,
    ``timestamp_us``, ``sequence``, ``index`` (frame ``i``). No flow: VECtor has no flow GT.

    Args:
        root: VECtor root (sequence folders and ``0_calib/``).
        sequence: e.g. ``"corner_slow"``.
        dt_frames: window length in camera frames (~33.3 ms each).
        num_bins: voxel bins.
        undistort: undistort events (DEVO does).
        normalize: voxel normalisation.
        voxel_mode: ``"dsec"`` (trilinear; needed for undistorted float coordinates) or ``"mvsec"``.
        frame_range: ``(start, stop)`` inclusive frame indices (DEVO's per-sequence start/stop frames
            are not in the spec) or ``None`` for all.
        stride: frames between window starts.
        transform: callable applied to each sample dict.
        include_histogram: add ``histogram`` (EV-FlowNet's 2-channel counts of ``[t0, t1)``).
        include_images: must stay ``False`` (see the module docstring).

    Raises:
        FileNotFoundError: a missing file (named).
        DataFormatError: malformed files, no window with GT, or ``include_images=True``.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        sequence: str,
        dt_frames: int = 2,
        num_bins: int = 15,
        undistort: bool = True,
        normalize: bool = True,
        voxel_mode: Literal["dsec", "mvsec"] = "dsec",
        frame_range: tuple[int, int] | None = None,
        stride: int = 1,
        transform: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
        include_histogram: bool = False,
        include_images: bool = False,
    ) -> None:
        if dt_frames < 1 or num_bins < 1 or stride < 1:
            raise ValueError("dt_frames, num_bins and stride must be >= 1, got "
                             f"{(dt_frames, num_bins, stride)}")
        reject_images(
            include_images,
            f"VECtorOdometry({sequence!r})",
            "VECtor's frames (<seq>1.synced.left_camera/*.png) come from the 1224x1024 regular camera, not "
            "from the 640x480 event camera, so no frames are registered to the event samples",
        )
        self.root, self.sequence = Path(root), sequence
        self.dt_frames, self.num_bins, self.stride = int(dt_frames), int(num_bins), int(stride)
        self.undistort, self.normalize, self.voxel_mode = undistort, normalize, voxel_mode
        self.transform = transform
        self.include_histogram = bool(include_histogram)
        self.paths = fmt.vector_paths(root, sequence)
        for key in ("events", "frame_timestamps", "gt", "intrinsics", "mocap_extrinsic", "joint_extrinsic"):
            if not self.paths[key].is_file():
                raise FileNotFoundError(f"VECtor {sequence}: missing {key} file {self.paths[key]}")
        cam = fmt.read_ros_camera_info(self.paths["intrinsics"])
        size = (cam["height"], cam["width"]) if cam["height"] and cam["width"] else fmt.VECTOR_EVENT_SIZE
        self.sensor_size = (int(size[0]), int(size[1]))
        self.reader = EventReader(self.paths["events"], sensor_size=self.sensor_size)
        self.frame_ts = fmt.read_vector_frame_timestamps(self.paths["frame_timestamps"])
        gt_ts, T_world_body = fmt.read_vector_gt(self.paths["gt"])
        T_cam0_body = fmt.read_vector_extrinsic(self.paths["mocap_extrinsic"], "cam0", "T_cam_body")
        T_cam0_cam2 = fmt.read_vector_extrinsic(self.paths["joint_extrinsic"], "cam2", "T_cam0_cam2")
        self.pose_ts, self.poses = gt_ts, fmt.event_camera_poses(T_world_body, T_cam0_body, T_cam0_cam2)
        if undistort:
            self.rectify_map, K_new = fmt.undistort_rectify_map(cam["K"], cam["dist"], self.sensor_size)
            self.intrinsics = np.array([K_new[0, 0], K_new[1, 1], K_new[0, 2], K_new[1, 2]], np.float32)
        else:
            self.rectify_map = None
            self.intrinsics = cam["intrinsics"]
        n = self.frame_ts.size
        lo, hi = (0, n - 1) if frame_range is None else (int(frame_range[0]), int(frame_range[1]))
        if not 0 <= lo < hi < n:
            raise ValueError(f"frame_range {(lo, hi)} must satisfy 0 <= start < stop < {n} (frames in "
                             f"{self.paths['frame_timestamps']})")
        frames = []
        for i in range(lo, hi - self.dt_frames + 1, self.stride):
            t0, t1 = int(self.frame_ts[i]), int(self.frame_ts[i + self.dt_frames])
            if any(pose_at_time(gt_ts, self.poses, t) is None for t in (t0, t1)):
                continue
            frames.append(i)
        if not frames:
            raise DataFormatError(f"{self.paths['gt']}: no frame window lies inside the GT time range")
        self.frames = np.asarray(frames, np.int64)

    def __len__(self) -> int:
        return int(self.frames.size)

    def window(self, index: int) -> tuple[int, int, int]:
        """``(frame i, t0_us, t1_us)`` of item ``index``."""
        return frame_window(self.frames, self.frame_ts, self.dt_frames, index)

    def window_events(self, index: int) -> tuple[Events, Events]:
        """Events of ``[t0 - (t1 - t0), t0)`` and ``[t0, t1)`` (undistorted if ``undistort``)."""
        _, t0, t1 = self.window(index)
        prev, curr = flow_window_events(self.reader, t0, t1)
        if self.rectify_map is not None:
            where = f"VECtor {self.sequence} undistortion map"
            prev, curr = (apply_rectify_map(e, self.rectify_map, where) for e in (prev, curr))
        return prev, curr

    def __getitem__(self, index: int) -> dict[str, Any]:
        i, t0, t1 = self.window(index)
        prev, curr = self.window_events(index)
        p0 = pose_at_time(self.pose_ts, self.poses, t0)
        p1 = pose_at_time(self.pose_ts, self.poses, t1)
        if p0 is None or p1 is None:  # pragma: no cover - filtered in __init__
            raise DataFormatError(f"{self.paths['gt']}: no GT pose at {t0} or {t1} µs")
        sample = event_sample(
            prev, curr, (t0, t1), self.sequence, i, self.num_bins, self.normalize, self.voxel_mode,
            self.include_histogram,
        )
        sample["T_prev_curr"] = relative_pose(torch.from_numpy(p0), torch.from_numpy(p1))
        sample["T_world_cam"] = torch.from_numpy(p1)
        sample["intrinsics"] = torch.from_numpy(self.intrinsics.copy())
        if self.transform is not None:
            sample = self.transform(sample)
        return sample
