"""MVSEC datasets: optical flow with EV-FlowNet's dt=1 / dt=4 protocol, and odometry with GT poses.

Files of sequence ``<seq>`` (e.g. ``indoor_flying1``, scene ``indoor_flying``) are looked up in
``<root>/``, ``<root>/<scene>/`` and ``<root>/<seq>/``: ``<seq>_data.hdf5`` (events, images),
``<seq>_gt.hdf5`` (poses, depth), ``<seq>_gt_flow_dist.npz`` (EV-FlowNet GT flow) and the Kalibr
``camchain-imucam-<scene>.yaml`` (also inside ``<scene>_calib/``). Timestamps are int64 µs of ROS
time (:mod:`evo_toolkit.formats.mvsec`).

Windows are defined on the left grayscale frames: sample ``i`` uses ``t0 = ts[i]``, ``t1 = ts[i + dt]``;
``voxel_t1`` holds the events of ``[t0, t1)`` and ``voxel_t0`` those of ``[t0 - (t1 - t0), t0)``
(the contract's previous window of equal length; E-RAFT's MVSEC loader uses the previous
inter-frame interval, which differs by the frame-period jitter). Events stay in raw (distorted)
pixel coordinates, where MVSEC's GT flow also lives.

Extra inputs (off by default): ``include_histogram=True`` adds ``histogram`` ``(2, H, W)`` float32,
EV-FlowNet's per-polarity counts of ``[t0, t1)`` (channel 0 positive, 1 negative);
``include_images=True`` adds ``image_t0`` / ``image_t1`` ``(1, H, W)`` float32 in ``[0, 1]``: the
DAVIS grayscale frames ``davis/left/image_raw[i]`` and ``[i + dt]`` (the same sensor as the events,
raw/distorted pixels, 8-bit values / 255), exactly at ``t0`` and ``t1``. The file is opened per read
(no handle is kept), so workers are safe.
"""

from __future__ import annotations

import os
import re
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from evo_toolkit.data.datasets._common import (
    event_sample,
    flow_window_events,
    frame_window,
    gray_frame,
    pose_at_time,
)
from evo_toolkit.events import Events
from evo_toolkit.formats import mvsec as fmt
from evo_toolkit.geometry.se3 import relative_pose
from evo_toolkit.utils.errors import DataFormatError

__all__ = ["MVSECFlow", "MVSECOdometry", "find_mvsec_files", "mvsec_scene"]

FrameRange = tuple[int, int] | Literal["eval", "all"]


def mvsec_scene(sequence: str) -> str:
    """``"indoor_flying1" -> "indoor_flying"`` (the name without its trailing number)."""
    return re.sub(r"\d+$", "", sequence)


def find_mvsec_files(root: str | os.PathLike, sequence: str) -> dict[str, Path | None]:
    """Locate ``data``, ``gt``, ``flow`` (npz) and ``calib`` files of a sequence (``None`` if absent).

    Raises:
        FileNotFoundError: no ``<seq>_data.hdf5`` in any of the searched folders.
    """
    r = Path(root)
    scene = mvsec_scene(sequence)
    dirs = [r, r / scene, r / sequence]
    data = next((d / f"{sequence}_data.hdf5" for d in dirs if (d / f"{sequence}_data.hdf5").is_file()), None)
    if data is None:
        raise FileNotFoundError(f"{sequence}_data.hdf5 not found in {[str(d) for d in dirs]}")
    d = data.parent

    def opt(name: str) -> Path | None:
        return d / name if (d / name).is_file() else None

    calib = fmt.find_calibration(d, scene) or fmt.find_calibration(r, scene)
    return {"data": data, "gt": opt(f"{sequence}_gt.hdf5"), "flow": opt(f"{sequence}_gt_flow_dist.npz"),
            "calib": calib}


class _MVSECWindows(Dataset):
    """Frame-pair windows over one MVSEC sequence (base: :class:`MVSECFlow` and :class:`MVSECOdometry`)."""

    def __init__(
        self,
        root: str | os.PathLike,
        sequence: str,
        dt_frames: int,
        num_bins: int,
        frame_range: FrameRange,
        stride: int,
        normalize: bool,
        voxel_mode: Literal["mvsec", "dsec"],
        with_flow: bool,
        with_poses: Literal["required", "if_available", "never"],
        pose_source: Literal["pose", "odometry"],
        transform: Callable[[dict[str, Any]], dict[str, Any]] | None,
        include_histogram: bool = False,
        include_images: bool = False,
    ) -> None:
        if dt_frames < 1:
            raise ValueError(f"dt must be >= 1 frame, got {dt_frames}")
        if num_bins < 1:
            raise ValueError(f"num_bins must be >= 1, got {num_bins}")
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        if voxel_mode not in ("mvsec", "dsec"):
            raise ValueError(f"voxel_mode must be 'mvsec' or 'dsec', got {voxel_mode!r}")
        self.sequence, self.dt_frames, self.num_bins = sequence, int(dt_frames), int(num_bins)
        self.normalize, self.voxel_mode, self.transform = normalize, voxel_mode, transform
        self.files = find_mvsec_files(root, sequence)
        data = self.files["data"]
        self.image_ts = fmt.read_mvsec_image_timestamps(data)
        self.reader = fmt.MVSECEventReader(data, "left")
        m = self.image_ts.size
        self.include_histogram, self.include_images = bool(include_histogram), bool(include_images)
        if self.include_images:
            _check_image_count(data, m)
        if frame_range == "all":
            lo, hi = 0, m - 1
        elif frame_range == "eval":
            if sequence not in fmt.MVSEC_VALID_TIME_INDEX:
                raise ValueError(f"no evaluation frame range known for {sequence!r}; pass "
                                 "frame_range=(start, stop) or 'all' "
                                 f"(known: {sorted(fmt.MVSEC_VALID_TIME_INDEX)})")
            lo, hi = fmt.MVSEC_VALID_TIME_INDEX[sequence]
        else:
            lo, hi = (int(v) for v in frame_range)
        if not 0 <= lo < hi:
            raise ValueError(f"frame_range must satisfy 0 <= start < stop, got {(lo, hi)}")
        if hi >= m:
            raise DataFormatError(f"{data}: frame range [{lo}, {hi}] needs {hi + 1} images, the file has {m}")
        self.frame_range = (lo, hi)
        self._flow_ts: np.ndarray | None = None
        if with_flow:
            if self.files["flow"] is None:
                raise FileNotFoundError(f"{data.parent}: missing {sequence}_gt_flow_dist.npz "
                                        "(EV-FlowNet GT flow)")
            self._flow_ts = _npz_timestamps(self.files["flow"])
        self.pose_ts: np.ndarray | None = None
        self.poses: np.ndarray | None = None
        if with_poses == "required" and self.files["gt"] is None:
            raise FileNotFoundError(f"{data.parent}: missing {sequence}_gt.hdf5 (GT poses)")
        if with_poses != "never" and self.files["gt"] is not None:
            self.pose_ts, self.poses = fmt.read_mvsec_poses(self.files["gt"], pose_source)
        frames = []
        for i in range(lo, hi - self.dt_frames + 1, stride):
            t0, t1 = int(self.image_ts[i]), int(self.image_ts[i + self.dt_frames])
            if t1 <= t0:
                continue  # duplicated frame timestamps: no window
            if self._flow_ts is not None and not (self._flow_ts[0] <= t0 and t1 <= self._flow_ts[-1]):
                continue  # outside the GT flow range: no GT for this window
            if with_poses == "required" and (self._pose(t0) is None or self._pose(t1) is None):
                continue
            frames.append(i)
        if not frames:
            raise DataFormatError(f"{data}: no usable window of {self.dt_frames} frame(s) in frames "
                                  f"[{lo}, {hi}]")
        self.frames = np.asarray(frames, dtype=np.int64)
        self._flow: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._intrinsics = self._load_intrinsics()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_flow"] = None  # a few GB for real sequences: reloaded per worker
        return state

    def __len__(self) -> int:
        return int(self.frames.size)

    def _load_intrinsics(self) -> np.ndarray | None:
        if self.files["calib"] is not None:
            return fmt.read_mvsec_calibration(self.files["calib"], "cam0")["intrinsics"]
        if mvsec_scene(self.sequence) == "indoor_flying":
            return np.asarray(fmt.INDOOR_FLYING_INTRINSICS, np.float32)
        return None

    def _pose(self, t_us: int) -> np.ndarray | None:
        if self.poses is None or self.pose_ts is None:
            return None
        return pose_at_time(self.pose_ts, self.poses, t_us)

    def window(self, index: int) -> tuple[int, int, int]:
        """``(frame i, t0_us, t1_us)`` of item ``index``."""
        return frame_window(self.frames, self.image_ts, self.dt_frames, index)

    def window_events(self, index: int) -> tuple[Events, Events]:
        """Events of ``[t0 - (t1 - t0), t0)`` and ``[t0, t1)`` (µs ROS time, integer pixels)."""
        _, t0, t1 = self.window(index)
        return flow_window_events(self.reader, t0, t1)

    def gt_flow(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """GT flow over item ``index``'s window: ``((2, H, W) float32 px, (H, W) bool valid)``.

        Valid = finite and not ``(0, 0)`` (MVSEC's "no GT" markers).
        """
        if self._flow_ts is None:
            raise RuntimeError("this dataset was built without GT flow")
        if self._flow is None:
            self._flow = fmt.read_mvsec_gt_flow(self.files["flow"])  # type: ignore[arg-type]
        ts, fx, fy = self._flow
        _, t0, t1 = self.window(index)
        flow = fmt.estimate_corresponding_gt_flow(fx, fy, ts, t0, t1)
        valid = np.isfinite(flow).all(axis=0) & ((flow[0] != 0) | (flow[1] != 0))
        flow = np.where(valid[None], flow, np.float32(0)).astype(np.float32)
        return flow, valid

    def __getitem__(self, index: int) -> dict[str, Any]:
        i, t0, t1 = self.window(index)
        prev, curr = self.window_events(index)
        sample = event_sample(
            prev, curr, (t0, t1), self.sequence, i, self.num_bins, self.normalize, self.voxel_mode,
            self.include_histogram,
        )
        if self.include_images:
            frames = fmt.read_mvsec_images(self.files["data"], [i, i + self.dt_frames])
            where = f"{self.files['data']}: davis/left/image_raw"
            size = (curr.height, curr.width)
            sample["image_t0"] = gray_frame(frames[0], size, f"{where}[{i}]")
            sample["image_t1"] = gray_frame(frames[1], size, f"{where}[{i + self.dt_frames}]")
        if self._flow_ts is not None:
            flow, valid = self.gt_flow(index)
            sample["flow"], sample["flow_valid"] = torch.from_numpy(flow), torch.from_numpy(valid)
        p0, p1 = self._pose(t0), self._pose(t1)
        if p0 is not None and p1 is not None:
            sample["T_prev_curr"] = relative_pose(torch.from_numpy(p0), torch.from_numpy(p1))
            sample["T_world_cam"] = torch.from_numpy(p1)
        if self._intrinsics is not None:
            sample["intrinsics"] = torch.from_numpy(self._intrinsics.copy())
        if self.transform is not None:
            sample = self.transform(sample)
        return sample


def _check_image_count(data: Path, num_timestamps: int) -> None:
    """``davis/left/image_raw`` must exist with one uint8 ``(H, W)`` frame per ``image_raw_ts`` entry."""
    key = "davis/left/image_raw"
    try:
        with h5py.File(data, "r") as f:
            if key not in f or not isinstance(f[key], h5py.Dataset):
                raise DataFormatError(f"{data}: missing dataset '{key}' (needed for include_images=True)")
            shape, dtype = f[key].shape, f[key].dtype
    except OSError as e:
        raise DataFormatError(f"{data}: not a readable HDF5 file ({e})") from e
    if len(shape) != 3 or dtype != np.uint8:
        raise DataFormatError(f"{data}: {key} is {shape} {dtype}, expected (M, H, W) uint8")
    if shape[0] != num_timestamps:
        raise DataFormatError(f"{data}: {key} has {shape[0]} frames but image_raw_ts has {num_timestamps}")


def _npz_timestamps(path: Path) -> np.ndarray:
    """Only the ``timestamps`` member of a GT-flow npz (the flow arrays are not loaded)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if "timestamps" not in z.files:
                raise DataFormatError(f"{path}: missing key 'timestamps' (have {sorted(z.files)})")
            return fmt.seconds_to_us(z["timestamps"])
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise DataFormatError(f"{path}: not a readable .npz file ({e})") from e


class MVSECFlow(_MVSECWindows):
    """MVSEC optical flow, EV-FlowNet protocol: windows of ``dt`` = 1 or 4 grayscale frames.

    The GT for window ``[ts[i], ts[i+dt]]`` comes from :func:`~evo_toolkit.formats.mvsec.
    estimate_corresponding_gt_flow` (scaled or propagated GT). ``frame_range="eval"`` uses
    EV-FlowNet's ``Valid_Time_Index`` (indoor_flying1-3: frames 314..2199, indoor_flying4: 196..570;
    both ends inclusive, so the last window ends at the stop frame). Crops (256x256 centre) and the
    outdoor car-hood mask are protocol matters (``data/protocols.py``), not applied here. Each sample
    also carries ``T_prev_curr``/``T_world_cam`` when ``<seq>_gt.hdf5`` covers the window.

    Keys: ``voxel_t0``, ``voxel_t1`` ``(num_bins, H, W)``; ``flow`` ``(2, H, W)`` px; ``flow_valid``;
    ``event_mask``; ``dt_us``, ``t0_us``, ``timestamp_us``; ``intrinsics`` (cam0 pinhole part of the
    distorted camera: from the calibration yaml, or the published indoor_flying values); ``sequence``;
    ``index`` (the image index ``i``); optional poses.

    Args:
        root: MVSEC root (see the module docstring for the folders searched).
        sequence: e.g. ``"indoor_flying1"``.
        dt_frames: the window, 1 or 4 grayscale frames (``dt`` is its old name: still accepted, with
            a warning).
        num_bins: voxel bins (E-RAFT: 15 at 20 Hz, 5 at 45 Hz).
        frame_range: ``"eval"``, ``"all"`` or ``(start, stop)`` image indices (inclusive).
        stride: step between window starts, in frames (1: every frame; the stride EV-FlowNet used
            for dt=4 is not confirmed).
        normalize: voxel normalisation (non-zero mean/std).
        voxel_mode: ``"mvsec"`` (E-RAFT's MVSEC grid: linear in time, integer pixels) or ``"dsec"``.
        transform: callable applied to each sample dict.
        include_histogram: add ``histogram`` (EV-FlowNet's 2-channel counts of ``[t0, t1)``).
        include_images: add ``image_t0`` / ``image_t1`` (DAVIS frames ``i`` and ``i + dt``).

    Raises:
        FileNotFoundError: missing data file or GT-flow npz (named).
        DataFormatError: malformed files, or a frame range beyond the recording.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        sequence: str,
        dt_frames: Literal[1, 4] = 1,
        num_bins: int = 15,
        frame_range: FrameRange = "eval",
        stride: int = 1,
        normalize: bool = True,
        voxel_mode: Literal["mvsec", "dsec"] = "mvsec",
        transform: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
        include_histogram: bool = False,
        include_images: bool = False,
        dt: Literal[1, 4] | None = None,
    ) -> None:
        if dt is not None:
            warnings.warn("MVSECFlow: 'dt' is now 'dt_frames'", DeprecationWarning, stacklevel=2)
            dt_frames = dt
        if dt_frames not in (1, 4):
            raise ValueError(f"dt_frames must be 1 or 4 frames, got {dt_frames}")
        super().__init__(root, sequence, dt_frames, num_bins, frame_range, stride, normalize, voxel_mode,
                         with_flow=True, with_poses="if_available", pose_source="pose", transform=transform,
                         include_histogram=include_histogram, include_images=include_images)


class MVSECOdometry(_MVSECWindows):
    """MVSEC odometry: voxel pairs over frame windows plus GT relative poses.

    Poses come from ``davis/left/pose`` (Cartographer; DEVO's choice) or ``odometry`` (LOAM),
    interpolated at ``t0``/``t1`` (linear translation, slerp rotation); windows outside the GT pose
    range are dropped. ``T_prev_curr = inv(T_world_cam(t0)) @ T_world_cam(t1)``. GT flow is added when
    ``with_flow=True`` (needs the npz).

    Args:
        root: MVSEC root.
        sequence: e.g. ``"indoor_flying1"`` (DEVO's VO split is indoor_flying1-4).
        dt_frames: window length in grayscale frames.
        num_bins: voxel bins.
        frame_range: ``"all"`` (default), ``"eval"`` or ``(start, stop)`` inclusive image indices.
        stride: frames between window starts.
        normalize: voxel normalisation.
        voxel_mode: ``"mvsec"`` or ``"dsec"``.
        pose_source: ``"pose"`` or ``"odometry"``.
        with_flow: also return EV-FlowNet GT flow.
        transform: callable applied to each sample dict.
        include_histogram: add ``histogram`` (EV-FlowNet's 2-channel counts of ``[t0, t1)``).
        include_images: add ``image_t0`` / ``image_t1`` (DAVIS frames ``i`` and ``i + dt_frames``).
    """

    def __init__(
        self,
        root: str | os.PathLike,
        sequence: str,
        dt_frames: int = 1,
        num_bins: int = 15,
        frame_range: FrameRange = "all",
        stride: int = 1,
        normalize: bool = True,
        voxel_mode: Literal["mvsec", "dsec"] = "mvsec",
        pose_source: Literal["pose", "odometry"] = "pose",
        with_flow: bool = False,
        transform: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
        include_histogram: bool = False,
        include_images: bool = False,
    ) -> None:
        super().__init__(root, sequence, dt_frames, num_bins, frame_range, stride, normalize, voxel_mode,
                         with_flow=with_flow, with_poses="required", pose_source=pose_source,
                         transform=transform, include_histogram=include_histogram,
                         include_images=include_images)
