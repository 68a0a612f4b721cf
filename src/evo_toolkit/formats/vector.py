"""VECtor codecs, as DEVO consumes the dataset (``docs/formats.md`` §4).

Layout::

    <root>/<seq>/<seq>1.synced.left_event.hdf5        events (DSEC-style: events/{x,y,t,p} or x,y,t,p
                                                      at the root, ms_to_idx, t_offset; µs)
    <root>/<seq>/<seq>1.synced.left_camera/timestamp.txt   2 header lines, 2 columns of seconds
    <root>/<seq>/<seq>1.synced.gt.txt                 2 header lines, ``t[s] px py pz qx qy qz qw``
                                                      = ``T_world_body`` (mocap body)
    <root>/0_calib/left_event_camera_intrinsic_results.yaml      ROS camera_info (plumb_bob)
    <root>/0_calib/camera_mocap_extrinsic_results1.yaml          ``cam0.T_cam_body``
    <root>/0_calib/small_scale_joint_camera_extrinsic_results.yaml  ``cam2.T_cam0_cam2`` (cam3: right)

Clock: event ``t + t_offset`` (µs) shares the clock of the frame and GT timestamps ``x 1e6``; all are
returned as int64 µs (``rint(seconds * 1e6)``). Frame timestamps are the mean of the two columns
(DEVO; that they are exposure start/end is unconfirmed). The event camera pose is
``T_world_evL = T_world_body @ inv(T_cam0_body) @ T_cam0_cam2`` (DEVO ``pp_vector.py``); the cameras'
frames are optical frames (x right, y down, z forward). The extrinsic YAML layout is unconfirmed:
4x4 nested lists, 16 flat values or an OpenCV-style ``{rows, cols, data}`` mapping are accepted.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import torch
import yaml

from evo_toolkit.formats._io import PathLike, require_file
from evo_toolkit.formats.tartanair import quaternion_xyzw_to_matrix
from evo_toolkit.geometry.se3 import pose_inverse
from evo_toolkit.utils.errors import DataFormatError

__all__ = [
    "VECTOR_EVENT_SIZE",
    "event_camera_poses",
    "read_ros_camera_info",
    "read_vector_extrinsic",
    "read_vector_frame_timestamps",
    "read_vector_gt",
    "undistort_rectify_map",
    "vector_paths",
]

VECTOR_EVENT_SIZE = (480, 640)
"""``(height, width)`` of VECtor's event cameras."""


def vector_paths(root: str | os.PathLike, sequence: str, side: Literal["left", "right"] = "left"
                 ) -> dict[str, Path]:
    """Expected paths of one VECtor sequence (they may not exist; :mod:`evo_toolkit.data.check` reports)."""
    r = Path(root)
    d = r / sequence
    calib = r / "0_calib"
    cam = "cam2" if side == "left" else "cam3"
    return {
        "events": d / f"{sequence}1.synced.{side}_event.hdf5",
        "frames": d / f"{sequence}1.synced.{side}_camera",
        "frame_timestamps": d / f"{sequence}1.synced.{side}_camera" / "timestamp.txt",
        "gt": d / f"{sequence}1.synced.gt.txt",
        "intrinsics": calib / f"{side}_event_camera_intrinsic_results.yaml",
        "mocap_extrinsic": calib / "camera_mocap_extrinsic_results1.yaml",
        "joint_extrinsic": calib / "small_scale_joint_camera_extrinsic_results.yaml",
        "joint_camera": Path(cam),
    }


def _numeric_rows(path: PathLike, ncols: int, what: str) -> np.ndarray:
    """Whitespace/comma-separated float rows; ``#`` lines and leading non-numeric header lines skipped."""
    p = require_file(path)
    rows: list[list[float]] = []
    for lineno, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        try:
            vals = [float(v) for v in parts]
        except ValueError as e:
            if not rows:
                continue  # header line
            raise DataFormatError(f"{p}:{lineno}: expected {ncols} numbers ({what}), got {s!r}") from e
        if len(vals) != ncols:
            raise DataFormatError(f"{p}:{lineno}: expected {ncols} values ({what}), got {len(vals)}")
        rows.append(vals)
    if not rows:
        raise DataFormatError(f"{p}: no {what} rows")
    a = np.asarray(rows, np.float64)
    if not np.isfinite(a).all():
        raise DataFormatError(f"{p}: non-finite {what} values")
    return a


#: Largest accepted deviation of a ground-truth quaternion's norm from 1 (they are normalised after).
QUAT_NORM_TOL = 1e-2


def _seconds_to_us(t_s: np.ndarray, path: PathLike) -> np.ndarray:
    if t_s.size and not float(np.abs(t_s).max()) < 9.2e12:
        raise DataFormatError(f"{path}: timestamp {float(np.abs(t_s).max())} s is outside the int64 µs range")
    return np.rint(t_s * 1e6).astype(np.int64)


def read_vector_gt(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``<seq>1.synced.gt.txt``: ``t[s] px py pz qx qy qz qw`` rows (scipy xyzw quaternions).

    Returns:
        ``(timestamps_us (N,) int64, T_world_body (N, 4, 4) float64)``.

    Raises:
        DataFormatError: wrong column count, non-numeric data, unsorted timestamps.
    """
    a = _numeric_rows(path, 8, "t px py pz qx qy qz qw")
    ts = _seconds_to_us(a[:, 0], path)
    with np.errstate(over="ignore"):
        norms = np.linalg.norm(a[:, 4:8], axis=1)
    bad = ~(np.abs(norms - 1.0) <= QUAT_NORM_TOL)
    if bad.any():
        i = int(np.argmax(bad))
        raise DataFormatError(f"{path}: row {i} quaternion (qx qy qz qw) has norm {norms[i]:.6g}, expected a "
                              f"unit quaternion (|norm - 1| <= {QUAT_NORM_TOL})")
    if ts.size > 1 and (np.diff(ts) < 0).any():
        raise DataFormatError(f"{path}: timestamps are not sorted")
    T = np.tile(np.eye(4), (a.shape[0], 1, 1))
    T[:, :3, :3] = quaternion_xyzw_to_matrix(a[:, 4:8])
    T[:, :3, 3] = a[:, 1:4]
    return ts, T


def read_vector_frame_timestamps(path: PathLike) -> np.ndarray:
    """``timestamp.txt`` of a camera folder: the mean of its two second columns, as ``(N,)`` int64 µs."""
    a = _numeric_rows(path, 2, "two timestamps in seconds")
    ts = _seconds_to_us(a.mean(axis=1), path)
    if ts.size > 1 and (np.diff(ts) <= 0).any():
        raise DataFormatError(f"{path}: frame timestamps are not strictly increasing")
    return ts


def _load_yaml(path: PathLike) -> dict:
    p = require_file(path)
    text = p.read_text(errors="replace")
    if text.startswith("%YAML"):  # OpenCV FileStorage header
        text = "\n".join(text.splitlines()[1:])
    try:
        data = yaml.safe_load(text.replace("!!opencv-matrix", ""))
    except yaml.YAMLError as e:
        raise DataFormatError(f"{p}: not a valid YAML file ({e})") from e
    if not isinstance(data, dict):
        raise DataFormatError(f"{p}: expected a YAML mapping")
    return data


def _matrix(value: Any, rows: int, cols: int, where: str) -> np.ndarray:
    if isinstance(value, dict):
        value = value.get("data")
    try:
        m = np.asarray(value, np.float64).reshape(rows, cols)
    except (TypeError, ValueError) as e:
        raise DataFormatError(f"{where}: expected a {rows}x{cols} matrix, got {value!r}") from e
    if not np.isfinite(m).all():
        raise DataFormatError(f"{where}: non-finite matrix values")
    return m


def read_ros_camera_info(path: PathLike) -> dict[str, Any]:
    """A ROS camera_info YAML (``camera_matrix.data`` 9 values, ``distortion_coefficients.data``).

    Returns:
        ``{"K": (3, 3), "dist": (k,), "width", "height", "distortion_model", "intrinsics": (4,) float32}``.

    Raises:
        DataFormatError: missing ``camera_matrix`` or a malformed matrix.
    """
    data = _load_yaml(path)
    if "camera_matrix" not in data:
        raise DataFormatError(f"{path}: missing 'camera_matrix'")
    K = _matrix(data["camera_matrix"], 3, 3, f"{path}: camera_matrix")
    dist_v = data.get("distortion_coefficients", {"data": []})
    try:
        values = dist_v.get("data", []) if isinstance(dist_v, dict) else dist_v
        dist = np.asarray(values, np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise DataFormatError(f"{path}: distortion_coefficients must be numbers, got {dist_v!r}") from e
    if not np.isfinite(dist).all():
        raise DataFormatError(f"{path}: distortion_coefficients hold non-finite values")
    size = {}
    for key in ("image_width", "image_height"):
        v = data.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v <= 0):
            raise DataFormatError(f"{path}: {key} is {v!r}, expected a positive integer")
        size[key] = v
    w, h = size["image_width"], size["image_height"]
    return {"K": K, "dist": dist, "width": w, "height": h,
            "distortion_model": str(data.get("distortion_model", "plumb_bob")),
            "intrinsics": np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], np.float32)}


def read_vector_extrinsic(path: PathLike, camera: str, key: str) -> np.ndarray:
    """``<camera>.<key>`` 4x4 transform of a VECtor extrinsics YAML (e.g. ``cam0``, ``T_cam_body``)."""
    data = _load_yaml(path)
    if camera not in data or not isinstance(data[camera], dict) or key not in data[camera]:
        raise DataFormatError(f"{path}: missing '{camera}.{key}'")
    T = _matrix(data[camera][key], 4, 4, f"{path}: {camera}.{key}")
    if not np.allclose(T[3], [0, 0, 0, 1]):
        raise DataFormatError(f"{path}: {camera}.{key} is not a homogeneous transform "
                              "(last row != [0 0 0 1])")
    return T


def event_camera_poses(
    T_world_body: np.ndarray, T_cam0_body: np.ndarray, T_cam0_cam2: np.ndarray
) -> np.ndarray:
    """``T_world_ev = T_world_body @ inv(T_cam0_body) @ T_cam0_cam2`` for ``(N, 4, 4)`` body poses (DEVO)."""
    T_body_cam0 = pose_inverse(torch.from_numpy(np.asarray(T_cam0_body, np.float64))).numpy()
    return T_world_body @ (T_body_cam0 @ T_cam0_cam2)


def undistort_rectify_map(K: np.ndarray, dist: np.ndarray, size: tuple[int, int], alpha: float = 0.0
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel undistortion map for a plumb_bob (radtan) camera, as DEVO builds ``rectify_map_left.h5``.

    ``K_new = cv2.getOptimalNewCameraMatrix(K, dist, (W, H), alpha)`` (DEVO: ``alpha=0``) and every
    raw pixel is undistorted with ``cv2.undistortPointsIter`` into ``K_new`` pixels. The iteration
    criteria DEVO used are not in the spec; we use 40 iterations / 1e-6.

    Args:
        K: ``(3, 3)`` raw camera matrix.
        dist: distortion coefficients (k1, k2, p1, p2[, k3]).
        size: ``(height, width)``.
        alpha: free-scaling parameter of ``getOptimalNewCameraMatrix``.

    Returns:
        ``(map (H, W, 2) float32 with map[y, x] = (x_undist, y_undist), K_new (3, 3) float64)``.
    """
    h, w = size
    K_new, _ = cv2.getOptimalNewCameraMatrix(K, dist, (w, h), alpha)
    ys, xs = np.mgrid[0:h, 0:w]
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-6)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x name of the iterative overload
        und = cv2.undistortPointsIter(pts, K, dist, None, K_new, crit)
    else:  # OpenCV 5 folded the criteria into undistortPoints
        und = cv2.undistortPoints(pts, K, dist, R=None, P=K_new, criteria=crit)
    return und.reshape(h, w, 2).astype(np.float32), np.asarray(K_new, np.float64)
