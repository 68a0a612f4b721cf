"""MVSEC codecs: ``*_data.hdf5`` events and images, ``*_gt.hdf5`` poses and depth, EV-FlowNet GT flow.

Formats (``docs/formats.md`` §3):

* ``<seq>_data.hdf5``: ``davis/{left,right}/events`` float64 ``(N, 4)`` = ``[x, y, t, p]`` with ``t``
  in ROS seconds and ``p`` = ±1; ``image_raw`` uint8 ``(M, 260, 346)`` with ``image_raw_ts`` (s).
* ``<seq>_gt.hdf5``: ``davis/left/pose`` (Cartographer) and ``davis/left/odometry`` (LOAM), each
  ``(P, 4, 4)`` ``T_world_cam`` of the left DAVIS with ``*_ts`` (s); ``depth_image_{raw,rect}``
  float32 ``(D, 260, 346)`` metres, NaN = no depth, with ``*_ts``.
* ``<seq>_gt_flow_dist.npz``: ``timestamps`` (D,) s, ``x_flow_dist``/``y_flow_dist`` ``(D, 260, 346)``
  px in the **distorted** image over ``[timestamps[i], timestamps[i+1]]``; 0 or inf = no GT.

**Time origin.** Every timestamp is converted once, here, to int64 **µs of ROS time** (µs since the
Unix epoch): ``t_us = rint(t_s * 1e6)``. Float64 seconds near 1.5e9 resolve ~0.24 µs, so the rounding
is exact to the µs; no per-sequence offset is subtracted, so events, images, poses, depth and flow
share one clock.

**Pose convention.** MVSEC's poses are used as stored: ``T_world_cam`` of the left DAVIS optical
frame (x right, y down, z forward; MVSEC projects its depth maps in this frame). That the stored
camera axes are the optical frame is our reading of the dataset, not stated in the spec.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

import cv2
import h5py
import numpy as np
import torch
import yaml

from evo_toolkit.events import Events
from evo_toolkit.formats._io import (
    LazyH5File,
    PathLike,
    load_npz,
    read_h5,
    require_file,
    search_sorted_column,
)
from evo_toolkit.utils.errors import DataFormatError, EventFormatError

__all__ = [
    "INDOOR_FLYING_DISTORTION",
    "INDOOR_FLYING_INTRINSICS",
    "MVSEC_SIZE",
    "MVSEC_VALID_TIME_INDEX",
    "MVSECEventReader",
    "estimate_corresponding_gt_flow",
    "find_calibration",
    "read_mvsec_calibration",
    "read_mvsec_depth",
    "read_mvsec_events",
    "read_mvsec_gt_flow",
    "read_mvsec_image_timestamps",
    "read_mvsec_images",
    "read_mvsec_poses",
    "seconds_to_us",
]

MVSEC_SIZE = (260, 346)
"""``(height, width)`` of the DAVIS 346 cameras."""

MVSEC_VALID_TIME_INDEX: dict[str, tuple[int, int]] = {
    "indoor_flying1": (314, 2199),
    "indoor_flying2": (314, 2199),
    "indoor_flying3": (314, 2199),
    "indoor_flying4": (196, 570),
    "outdoor_day1": (245, 3000),
    "outdoor_day2": (4375, 7002),
}
"""EV-FlowNet's ``Valid_Time_Index`` (grayscale image indices, both ends inclusive). From the
literature, not an official MVSEC file; other repositories use other lists."""

INDOOR_FLYING_INTRINSICS = (226.38018519795807, 226.15002947047415, 173.6470807871759, 133.73271487507847)
"""``[fx, fy, cx, cy]`` of the left DAVIS (cam0) in ``camchain-imucam-indoor_flying.yaml``."""
INDOOR_FLYING_DISTORTION = (-0.048031442223833355, 0.011330957517194437, -0.055378166304281135,
                            0.021500973881459395)
"""Equidistant (``cv2.fisheye``) distortion coefficients of the same camera."""


def seconds_to_us(t_s: Any, where: str = "timestamps") -> np.ndarray:
    """ROS seconds (float64) -> int64 µs, ``rint(t_s * 1e6)`` (the module's one time conversion).

    Raises:
        DataFormatError: (message starting with ``where``) for non-finite values or times beyond the
            int64 µs range (|t| >= 9.2e12 s).
    """
    try:
        t = np.asarray(t_s, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise DataFormatError(f"{where}: expected numeric timestamps in seconds ({e})") from e
    if t.size and not np.isfinite(t).all():
        raise DataFormatError(f"{where}: timestamps hold non-finite values")
    if t.size and float(np.abs(t).max()) >= 9.2e12:
        raise DataFormatError(f"{where}: timestamp {float(np.abs(t).max())} s is outside the int64 µs range")
    return np.rint(t * 1e6).astype(np.int64)


def _dataset(f: h5py.File, key: str, path: PathLike) -> h5py.Dataset:
    if key not in f:
        raise DataFormatError(f"{path}: missing dataset '{key}'")
    d = f[key]
    if not isinstance(d, h5py.Dataset):
        raise DataFormatError(f"{path}: '{key}' is a group, expected a dataset")
    return d


# ============================================================================================ events
class MVSECEventReader(LazyH5File):
    """Windowed reader of ``davis/<camera>/events`` in an MVSEC ``*_data.hdf5``; lazy and picklable.

    The file is opened on first use and the handle is dropped when pickled (DataLoader workers), as
    for every reader built on :class:`~evo_toolkit.formats._io.LazyH5File`. Windows are found by
    binary search on the time column, reading only the rows needed.

    Args:
        path: the ``*_data.hdf5`` file.
        camera: ``"left"`` or ``"right"``.
        sensor_size: ``(height, width)``; default: the ``image_raw`` shape if present, else (260, 346).

    Raises:
        FileNotFoundError: missing file.
        DataFormatError: (on first use) no events dataset, wrong shape or dtype.
    """

    def __init__(self, path: PathLike, camera: Literal["left", "right"] = "left",
                 sensor_size: tuple[int, int] | None = None) -> None:
        super().__init__(path)
        if camera not in ("left", "right"):
            raise ValueError(f"camera must be 'left' or 'right', got {camera!r}")
        self.camera = camera
        self.key = f"davis/{camera}/events"
        self._size = sensor_size

    def _on_open(self, f: h5py.File) -> None:
        d = _dataset(f, self.key, self.path)
        if d.ndim != 2 or d.shape[1] != 4:
            raise DataFormatError(f"{self.path}: {self.key} has shape {d.shape}, "
                                  "expected (N, 4) [x, y, t, p]")
        if not np.issubdtype(d.dtype, np.floating):
            raise DataFormatError(f"{self.path}: {self.key} has dtype {d.dtype}, expected float64")
        if self._size is None:
            img = f.get(f"davis/{self.camera}/image_raw")
            self._size = (int(img.shape[1]), int(img.shape[2])) if img is not None and img.ndim == 3 \
                else MVSEC_SIZE
        if min(self._size) <= 0:
            raise DataFormatError(f"{self.path}: sensor size {self._size} (davis/{self.camera}/image_raw), "
                                  "expected positive height and width")

    def _dset(self) -> h5py.Dataset:
        return self._h5()[self.key]

    @property
    def sensor_size(self) -> tuple[int, int]:
        """``(height, width)``."""
        self._dset()
        return self._size  # type: ignore[return-value]

    def __len__(self) -> int:
        return int(self._dset().shape[0])

    @property
    def t_start_us(self) -> int:
        """Time of the first event (µs ROS time)."""
        return int(seconds_to_us(self._read_rows(self.key, np.s_[0, 2]), self._where()))

    @property
    def t_end_us(self) -> int:
        """Time of the last event (µs ROS time)."""
        return int(seconds_to_us(self._read_rows(self.key, np.s_[len(self) - 1, 2]), self._where()))

    def _search(self, t_us: int) -> int:
        """Index of the first event with ``rint(t * 1e6) >= t_us``."""
        n = len(self)
        return search_sorted_column(
            lambda i0, i1: seconds_to_us(self._read_rows(self.key, np.s_[i0:i1, 2]), self._where()),
            0,
            n,
            t_us,
        )

    def _where(self) -> str:
        return f"{self.path}: {self.key} (column t)"

    def index_range(self, t0_us: int, t1_us: int) -> tuple[int, int]:
        """Row indices ``[i0, i1)`` of the half-open window ``[t0_us, t1_us)``."""
        if t1_us < t0_us:
            raise ValueError(f"{self.path}: window end {t1_us} < start {t0_us}")
        return self._search(int(t0_us)), self._search(int(t1_us))

    def read_range(self, i0: int, i1: int) -> Events:
        """Rows ``[i0, i1)`` as :class:`Events` (integer pixels, µs, p ±1)."""
        a = self._read_rows(self.key, np.s_[i0:i1])
        h, w = self.sensor_size
        x, y = a[:, 0], a[:, 1]
        if a.shape[0] and (not np.array_equal(x, np.round(x)) or not np.array_equal(y, np.round(y))):
            raise DataFormatError(f"{self.path}: {self.key} rows [{i0}, {i1}) hold non-integer pixel "
                                  "coordinates")
        for name, v, size in (("x", x, w), ("y", y, h)):  # before the int32 cast (no wrap-around)
            out = (v < 0) | (v >= size)
            if out.any():
                k = int(np.argmax(out))
                raise DataFormatError(f"{self.path}: {self.key}[{i0 + k}] {name} = {v[k]}, expected 0 <= "
                                      f"{name} < {size}")
        p = a[:, 3]
        bad = (p != 1) & (p != -1) & (p != 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise DataFormatError(f"{self.path}: {self.key}[{i0 + i}, 3] = {p[i]}, expected polarity ±1")
        try:
            return Events(x=torch.from_numpy(x.astype(np.int32)), y=torch.from_numpy(y.astype(np.int32)),
                          t=torch.from_numpy(seconds_to_us(a[:, 2], self._where())),
                          p=torch.from_numpy(np.where(p > 0, 1, -1).astype(np.int8)), height=h, width=w)
        except EventFormatError as e:
            raise DataFormatError(f"{self.path}: {self.key} rows [{i0}, {i1}) are invalid: {e}") from e

    def window(self, t0_us: int, t1_us: int) -> Events:
        """Events of ``[t0_us, t1_us)`` (µs ROS time); empty outside the recording."""
        return self.read_range(*self.index_range(t0_us, t1_us))


def read_mvsec_events(
    data_h5: PathLike,
    t0_s: float | None = None,
    t1_s: float | None = None,
    camera: Literal["left", "right"] = "left",
) -> Events:
    """Events of ``[t0_s, t1_s)`` (ROS seconds; ``None`` = start/end of the recording) as :class:`Events`.

    Returns:
        Events with int32 pixels, ``t`` int64 µs of ROS time (see the module docstring), p ±1.

    Raises:
        FileNotFoundError, DataFormatError: as :class:`MVSECEventReader`.
    """
    r = MVSECEventReader(data_h5, camera)
    try:
        if len(r) == 0:
            h, w = r.sensor_size
            return Events.empty(h, w, coord_dtype=torch.int32)
        t0 = r.t_start_us if t0_s is None else int(seconds_to_us(t0_s))
        t1 = r.t_end_us + 1 if t1_s is None else int(seconds_to_us(t1_s))
        if t0_s is None and t1_s is None and t1 <= t0:
            raise DataFormatError(f"{data_h5}: {r.key}: the last event ({t1 - 1} µs) is before the first "
                                  f"({t0} µs); expected events sorted by time")
        return r.window(t0, t1)
    finally:
        r.close()


def read_mvsec_image_timestamps(data_h5: PathLike, camera: Literal["left", "right"] = "left") -> np.ndarray:
    """``davis/<camera>/image_raw_ts`` as ``(M,)`` int64 µs ROS time.

    Raises:
        DataFormatError: missing dataset, wrong shape or decreasing timestamps.
    """
    key = f"davis/{camera}/image_raw_ts"
    with read_h5(data_h5) as f:
        d = _dataset(f, key, data_h5)
        if d.ndim != 1:
            raise DataFormatError(f"{data_h5}: {key} has shape {d.shape}, expected (M,)")
        ts = seconds_to_us(d[()], f"{data_h5}: {key}")
    if ts.size > 1 and (np.diff(ts) < 0).any():
        raise DataFormatError(f"{data_h5}: {key} decreases at index {int(np.argmax(np.diff(ts) < 0)) + 1}")
    return ts


def read_mvsec_images(data_h5: PathLike, indices: Any | None = None,
                      camera: Literal["left", "right"] = "left") -> np.ndarray:
    """Grayscale frames ``davis/<camera>/image_raw`` (all, or the sorted ``indices``): ``(K, H, W)`` uint8."""
    key = f"davis/{camera}/image_raw"
    with read_h5(data_h5) as f:
        d = _dataset(f, key, data_h5)
        if d.ndim != 3 or d.dtype != np.uint8:
            raise DataFormatError(f"{data_h5}: {key} is {d.shape} {d.dtype}, expected (M, H, W) uint8")
        if indices is None:
            return d[()]
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        return np.stack([d[int(i)] for i in idx]) if idx.size else np.zeros((0, *d.shape[1:]), np.uint8)


# ============================================================================================ ground truth
def read_mvsec_poses(
    gt_h5: PathLike, source: Literal["pose", "odometry"] = "pose", camera: Literal["left"] = "left"
) -> tuple[np.ndarray, np.ndarray]:
    """GT poses of the left DAVIS: ``davis/left/pose`` (Cartographer, loop-closed) or ``odometry`` (LOAM).

    Returns:
        ``(timestamps_us (P,) int64, T_world_cam (P, 4, 4) float64)`` in the stored (optical) frame.

    Raises:
        DataFormatError: missing dataset, wrong shape, non-finite values, a last row other than
            ``[0, 0, 0, 1]``, or mismatched timestamp count.
    """
    if source not in ("pose", "odometry"):
        raise ValueError(f"source must be 'pose' or 'odometry', got {source!r}")
    key = f"davis/{camera}/{source}"
    with read_h5(gt_h5) as f:
        d = _dataset(f, key, gt_h5)
        t = _dataset(f, f"{key}_ts", gt_h5)
        if d.ndim != 3 or d.shape[1:] != (4, 4):
            raise DataFormatError(f"{gt_h5}: {key} has shape {d.shape}, expected (P, 4, 4)")
        poses = np.asarray(d[()], dtype=np.float64)
        ts = seconds_to_us(t[()], f"{gt_h5}: {key}_ts")
    if ts.shape != (poses.shape[0],):
        raise DataFormatError(f"{gt_h5}: {key}_ts has shape {ts.shape}, expected ({poses.shape[0]},)")
    if not np.isfinite(poses).all():
        raise DataFormatError(f"{gt_h5}: {key} holds non-finite values")
    if poses.size and not np.allclose(poses[:, 3], [0.0, 0.0, 0.0, 1.0]):
        raise DataFormatError(f"{gt_h5}: {key} rows are not homogeneous transforms "
                              "(last row != [0, 0, 0, 1])")
    if ts.size > 1 and (np.diff(ts) < 0).any():
        raise DataFormatError(f"{gt_h5}: {key}_ts is not sorted")
    return ts, poses


def read_mvsec_depth(
    gt_h5: PathLike,
    index: int | None = None,
    rectified: bool = True,
    camera: Literal["left", "right"] = "left",
) -> tuple[np.ndarray, np.ndarray]:
    """Depth maps ``davis/<camera>/depth_image_{rect,raw}`` (metres, NaN = no depth).

    Args:
        gt_h5: the ``*_gt.hdf5`` file.
        index: one frame (returns ``(H, W)``) or ``None`` for all (``(D, H, W)``).
        rectified: ``depth_image_rect`` (default) or ``depth_image_raw``.
        camera: ``"left"`` or ``"right"``.

    Returns:
        ``(timestamps_us, depth)``: all ``(D,)`` int64 µs timestamps and float32 depth.
    """
    key = f"davis/{camera}/depth_image_{'rect' if rectified else 'raw'}"
    with read_h5(gt_h5) as f:
        d = _dataset(f, key, gt_h5)
        if d.ndim != 3 or not np.issubdtype(d.dtype, np.floating):
            raise DataFormatError(f"{gt_h5}: {key} is {d.shape} {d.dtype}, expected (D, H, W) float32")
        ts = seconds_to_us(_dataset(f, f"{key}_ts", gt_h5)[()], f"{gt_h5}: {key}_ts")
        if index is not None and not 0 <= index < d.shape[0]:
            raise IndexError(f"{gt_h5}: depth index {index} out of range [0, {d.shape[0]})")
        depth = np.asarray(d[()] if index is None else d[int(index)], dtype=np.float32)
    return ts, depth


def read_mvsec_gt_flow(path: PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """EV-FlowNet's ``<seq>_gt_flow_dist.npz``.

    The whole file is loaded (``np.load`` cannot memory-map npz members); a full indoor_flying file
    is a few GB in float64, so datasets load it once per process and keep it.

    Returns:
        ``(timestamps_us (D,) int64, x_flow (D, H, W) float32, y_flow (D, H, W) float32)``; flow
        ``i`` is the displacement over ``[timestamps[i], timestamps[i+1]]`` in the distorted image.

    Raises:
        DataFormatError: not an npz, missing key, or inconsistent shapes.
    """
    p = require_file(path)
    z = load_npz(p, ("timestamps", "x_flow_dist", "y_flow_dist"))
    ts, fx, fy = z["timestamps"], z["x_flow_dist"], z["y_flow_dist"]
    if fx.dtype.kind not in "iuf" or fy.dtype.kind not in "iuf":
        raise DataFormatError(f"{p}: x_flow_dist / y_flow_dist are {fx.dtype} / {fy.dtype}, expected float")
    if ts.ndim != 1 or fx.ndim != 3 or fx.shape != fy.shape or fx.shape[0] != ts.shape[0]:
        raise DataFormatError(f"{p}: timestamps {ts.shape}, x_flow_dist {fx.shape}, y_flow_dist {fy.shape}: "
                              "expected (D,), (D, H, W), (D, H, W)")
    tus = seconds_to_us(ts, f"{p}: timestamps")
    if tus.size > 1 and (np.diff(tus) <= 0).any():
        raise DataFormatError(f"{p}: timestamps are not strictly increasing")
    return tus, fx.astype(np.float32, copy=False), fy.astype(np.float32, copy=False)


def read_mvsec_calibration(path: PathLike, camera: str = "cam0") -> dict[str, Any]:
    """A Kalibr ``camchain-imucam-<scene>.yaml``: one camera's intrinsics and distortion.

    Returns:
        ``{"intrinsics": (4,) float32 [fx, fy, cx, cy], "distortion_coeffs": (K,) float64,
        "distortion_model": str, "resolution": (width, height), "raw": dict of the camera}``.

    Raises:
        DataFormatError: not YAML, missing camera or keys.
    """
    p = require_file(path)
    try:
        data = yaml.safe_load(p.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise DataFormatError(f"{p}: not a valid YAML file ({e})") from e
    if not isinstance(data, dict) or not isinstance(data.get(camera), dict):
        raise DataFormatError(f"{p}: no '{camera}' section")
    cam = data[camera]
    try:
        k = np.asarray(cam["intrinsics"], np.float64).reshape(-1)
        dist = np.asarray(cam.get("distortion_coeffs", []), np.float64).reshape(-1)
        res = tuple(int(v) for v in cam["resolution"])
    except (KeyError, TypeError, ValueError, OverflowError) as e:
        raise DataFormatError(f"{p}: {camera} needs intrinsics [fx, fy, cx, cy] and resolution ({e})") from e
    if k.shape != (4,) or len(res) != 2:
        raise DataFormatError(f"{p}: {camera}.intrinsics must have 4 values and resolution 2")
    if not (np.isfinite(k).all() and np.isfinite(dist).all()) or min(res) <= 0:
        raise DataFormatError(f"{p}: {camera}: intrinsics and distortion_coeffs must be finite and "
                              f"resolution positive, got {k.tolist()}, {dist.tolist()}, {res}")
    return {"intrinsics": k.astype(np.float32), "distortion_coeffs": dist,
            "distortion_model": str(cam.get("distortion_model", "")), "resolution": res, "raw": cam}


# ============================================================================================ GT flow windows
def estimate_corresponding_gt_flow(
    x_flow: np.ndarray, y_flow: np.ndarray, gt_timestamps_us: np.ndarray, t0_us: int, t1_us: int
) -> np.ndarray:
    """GT flow over an arbitrary window ``[t0_us, t1_us]`` from MVSEC's per-interval GT flows.

    EV-FlowNet's ``eval_utils.estimate_corresponding_gt_flow`` semantics (re-implemented):

    * ``i = searchsorted(ts, t0, 'right') - 1``; if the GT interval ``ts[i+1] - ts[i]`` is longer than
      the window, the answer is ``flow[i] * (t1 - t0) / gt_dt`` (even if the window crosses into the
      next interval: EV-FlowNet's behaviour, kept).
    * Otherwise every pixel is tracked through the successive GT flows (nearest-neighbour sampling,
      OpenCV ``remap``), the first and last partial intervals scaled by the covered fraction; the
      result is the tracked displacement. Components whose sampled flow was 0 at some step (no GT,
      or the track left the image) are set to 0, per component as in EV-FlowNet.

    Args:
        x_flow: ``(D, H, W)`` per-interval GT flow along x (px, distorted image).
        y_flow: ``(D, H, W)`` same along y.
        gt_timestamps_us: ``(D,)`` int64 µs.
        t0_us: window start (µs, same clock).
        t1_us: window end (µs).

    Returns:
        ``(2, H, W)`` float32 px (channel 0 = x). Non-finite GT values propagate as they are; the
        caller masks them.

    Raises:
        ValueError: the window is not inside the GT time range.
    """
    ts = np.asarray(gt_timestamps_us, dtype=np.int64)
    if t1_us <= t0_us:
        raise ValueError(f"window end {t1_us} <= start {t0_us}")
    i = int(np.searchsorted(ts, t0_us, side="right")) - 1
    if i < 0 or i + 1 >= ts.size or t1_us > ts[-1]:
        raise ValueError(f"window [{t0_us}, {t1_us}] µs is outside the GT flow range [{ts[0]}, {ts[-1]}] µs")
    gt_dt = float(ts[i + 1] - ts[i])
    dt = float(t1_us - t0_us)
    fx, fy = np.asarray(x_flow[i], np.float32), np.asarray(y_flow[i], np.float32)
    if gt_dt > dt:
        return np.stack([fx * np.float32(dt / gt_dt), fy * np.float32(dt / gt_dt)]).astype(np.float32)
    h, w = fx.shape
    ys0, xs0 = np.mgrid[0:h, 0:w].astype(np.float32)
    xs, ys = xs0.copy(), ys0.copy()
    mx, my = np.ones((h, w), bool), np.ones((h, w), bool)

    def step(k: int, scale: float) -> None:
        ax, ay = np.asarray(x_flow[k], np.float32), np.asarray(y_flow[k], np.float32)
        sx = cv2.remap(ax, xs, ys, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        sy = cv2.remap(ay, xs, ys, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        mx[sx == 0] = False
        my[sy == 0] = False
        xs[...] += sx * np.float32(scale)
        ys[...] += sy * np.float32(scale)

    step(i, (ts[i + 1] - t0_us) / gt_dt)
    i += 1
    while i + 1 < ts.size and ts[i + 1] < t1_us:
        step(i, 1.0)
        i += 1
    if i + 1 >= ts.size:
        raise ValueError(f"window end {t1_us} µs needs GT flow beyond the last interval")
    step(i, (t1_us - ts[i]) / float(ts[i + 1] - ts[i]))
    out = np.stack([xs - xs0, ys - ys0])
    out[0][~mx] = 0
    out[1][~my] = 0
    return out.astype(np.float32)


def find_calibration(directory: str | os.PathLike, scene: str) -> Path | None:
    """``camchain-imucam-<scene>.yaml`` in ``directory`` or ``directory/<scene>_calib/``, or ``None``."""
    d = Path(directory)
    for p in (d / f"camchain-imucam-{scene}.yaml", d / f"{scene}_calib" / f"camchain-imucam-{scene}.yaml"):
        if p.is_file():
            return p
    return None
