"""TartanAir-v2 codecs (and the TartanAir-v1 pose/flow files TartanVO reads); also our simulated layout.

Pure codecs: files <-> numpy arrays (``docs/formats.md`` §5 and §6). The traps handled here,
once, so that no caller has to know them:

* **16-bit PNGs** are read with OpenCV (``IMREAD_UNCHANGED``), whose channel order is BGR. TartanAir's
  own tools read and write the *OpenCV* array, so the flow channels are taken in that order
  (channel 0 of the cv2 array = u). Pillow cannot read 16-bit RGB PNGs and is not used.
* **Flow** is ``(value - 32768) / 64`` px (not DSEC's /128), range [-512, 511.984375] px, with the
  third cv2 channel a per-pixel mask. What TartanAir-v2's mask values mean is **unconfirmed** (the
  package's ``flow16to32`` returns it as uint8 without comment). *We* write ``1`` = valid and ``0`` =
  invalid, and :func:`read_flow_png` treats ``mask == valid_value`` (default 1) as valid; the raw mask
  is available from :func:`read_flow_png_raw`.
* **Depth** is a 4-channel uint8 PNG whose bytes are a little-endian float32 z-depth in metres:
  ``cv2.imread(IMREAD_UNCHANGED).view('<f4')``. The *cv2 (BGRA) array* is viewed, so the file's
  R, G, B, A samples hold bytes 2, 1, 0, 3 of the float.
* **Poses** in ``pose_<cam>.txt`` are ``x y z qx qy qz qw`` (scipy xyzw quaternion), camera-in-world,
  in **NED** for both the world and the camera body. :func:`read_poses` converts them to our camera
  convention (x right, y down, z forward) with :func:`evo_toolkit.geometry.frames.ned_to_cam`, which
  re-labels the world axes the same way (TartanVO's ``ned2cam``); :func:`write_poses` is the exact
  inverse. Nothing outside this module and the TartanVO pose head sees NED.
* **Intrinsics**: TartanAir-v2 pinhole cameras are 640x640, fx = fy = 320 (90° FoV). The principal
  point is ambiguous: the package's dataspec says cx = cy = 320, but its ``customizer.py`` and
  ``depth_to_dist`` centre at ``W/2 - 0.5 = 319.5``. :data:`TARTANAIR_V2_INTRINSICS` follows the
  dataspec (320); pass 319.5 explicitly where the pixel-centre convention matters.

File names (from the TartanAir-v2 data cacher; the flow name is unconfirmed against an extracted zip,
see the spec): ``image_<cam>/000000_<cam>.png``, ``depth_<cam>/000000_<cam>_depth.png``,
``flow_<cam>/000000_000001_flow.png`` (flow exists for ``lcam_front`` only), events per frame pair
``000000_000001_event_cam.npz`` (``event_data`` int (N, 4) ``[t µs, x, y, p 0/1]``).

Our simulated layout (written by ``evo_toolkit.simulation.writer``) adds ``timestamps_<cam>.txt`` (one
integer µs per frame), ``events_<cam>/events.h5`` (DSEC layout) and ``meta.json``
(:func:`read_meta` / :func:`write_meta`).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import torch

from evo_toolkit.events.types import Events
from evo_toolkit.formats._io import (
    PathLike,
    as_numpy,
    check_array,
    imread_unchanged,
    imwrite_png_atomic,
    load_npy,
    load_npz,
    require_file,
)
from evo_toolkit.formats.png16 import read_png16, write_png16
from evo_toolkit.geometry.frames import cam_to_ned, ned_to_cam
from evo_toolkit.geometry.se3 import matrix_to_quaternion_wxyz, quaternion_wxyz_to_matrix
from evo_toolkit.utils.errors import DataFormatError, EventFormatError
from evo_toolkit.utils.io import save_npz_atomic, write_json_atomic, write_text_atomic

__all__ = [
    "CAMERAS",
    "CAMERA_ENTRIES",
    "FLOW_SCALE",
    "FLOW_OFFSET",
    "META_FORMAT",
    "META_VERSION",
    "TARTANAIR_V1_INTRINSICS",
    "TARTANAIR_V2_INTRINSICS",
    "TARTANAIR_V2_SIZE",
    "CameraEntry",
    "camera_entry",
    "depth_dir",
    "depth_name",
    "event_npz_name",
    "events_dir",
    "flow_dir",
    "flow_name",
    "image_dir",
    "image_name",
    "matrix_to_quaternion_xyzw",
    "pose_name",
    "quaternion_xyzw_to_matrix",
    "read_depth_png",
    "read_event_npz",
    "read_flow_npy",
    "read_flow_png",
    "read_flow_png_raw",
    "read_image",
    "read_meta",
    "read_poses",
    "read_timestamps",
    "timestamps_name",
    "write_depth_png",
    "write_event_npz",
    "write_flow_png",
    "write_image",
    "write_meta",
    "write_poses",
    "write_timestamps",
]

#: Camera names of TartanAir-v2 (``lcam_``/``rcam_`` x direction/fisheye/equirect).
CAMERAS: tuple[str, ...] = tuple(
    f"{side}cam_{d}"
    for side in ("l", "r")
    for d in ("front", "left", "right", "back", "top", "bottom", "fish", "equirect")
)
#: Flow PNG encoding: ``flow_px = (value - FLOW_OFFSET) / FLOW_SCALE``.
FLOW_SCALE = 64.0
FLOW_OFFSET = 32768
_FLOW_MIN = -FLOW_OFFSET / FLOW_SCALE  # -512
_FLOW_MAX = (65535 - FLOW_OFFSET) / FLOW_SCALE  # 511.984375
#: ``[fx, fy, cx, cy]`` of the TartanAir-v2 pinhole cameras (dataspec; see the cx/cy note above).
TARTANAIR_V2_INTRINSICS: tuple[float, float, float, float] = (320.0, 320.0, 320.0, 320.0)
#: ``(height, width)`` of the TartanAir-v2 pinhole cameras.
TARTANAIR_V2_SIZE: tuple[int, int] = (640, 640)
#: ``[fx, fy, cx, cy]`` of TartanAir v1 (640x480), as TartanVO's ``dataset_intrinsics``.
TARTANAIR_V1_INTRINSICS: tuple[float, float, float, float] = (320.0, 320.0, 320.0, 240.0)
#: ``meta.json`` "format" and "version" of our simulated layout.
META_FORMAT = "evo_toolkit-sim"
META_VERSION = 1


# ----------------------------------------------------------------------------------------------- names
def _check_index(i: int, name: str = "index") -> int:
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or i < 0:
        raise ValueError(f"{name} must be a non-negative int, got {i!r}")
    return int(i)


def _check_cam(cam: str) -> str:
    if not isinstance(cam, str) or not cam or "/" in cam or "\\" in cam:
        raise ValueError(f"camera must be a non-empty name without path separators, got {cam!r}")
    return cam


def image_name(i: int, cam: str = "lcam_front") -> str:
    """File name of image ``i``: ``"000000_lcam_front.png"``."""
    return f"{_check_index(i):06d}_{_check_cam(cam)}.png"


def depth_name(i: int, cam: str = "lcam_front") -> str:
    """File name of depth map ``i``: ``"000000_lcam_front_depth.png"``."""
    return f"{_check_index(i):06d}_{_check_cam(cam)}_depth.png"


def flow_name(i: int, j: int) -> str:
    """File name of the flow from frame ``i`` to ``j``: ``"000000_000001_flow.png"``."""
    return f"{_check_index(i, 'i'):06d}_{_check_index(j, 'j'):06d}_flow.png"


def event_npz_name(i: int, j: int) -> str:
    """File name of the events between frames ``i`` and ``j`` (per-pair npz convention)."""
    return f"{_check_index(i, 'i'):06d}_{_check_index(j, 'j'):06d}_event_cam.npz"


#: The kinds of :data:`CAMERA_ENTRIES` (the names of the per-camera functions).
CameraEntry = Literal["image_dir", "depth_dir", "flow_dir", "events_dir", "pose_name", "timestamps_name"]

#: A camera's folders and files in a trajectory folder: kind -> (name, what it holds), ``{cam}`` standing
#: for the camera. The timestamp file is our addition; the others are TartanAir-v2's. Each kind is also a
#: function of the camera of the same name (``image_dir(cam)``, ...).
CAMERA_ENTRIES: dict[CameraEntry, tuple[str, str]] = {
    "image_dir": ("image_{cam}", "Folder of a camera's images"),
    "depth_dir": ("depth_{cam}", "Folder of a camera's depth maps"),
    "flow_dir": ("flow_{cam}", "Folder of a camera's flow PNGs"),
    "events_dir": ("events_{cam}", "Folder of a camera's events"),
    "pose_name": ("pose_{cam}.txt", "Pose file of a camera"),
    "timestamps_name": ("timestamps_{cam}.txt", "Timestamp file of a camera (our addition, µs per frame)"),
}


def camera_entry(kind: CameraEntry, cam: str = "lcam_front") -> str:
    """Name of one of a camera's folders or files (:data:`CAMERA_ENTRIES`).

    Args:
        kind: which entry, e.g. ``"image_dir"`` or ``"pose_name"``.
        cam: the camera, e.g. ``"lcam_front"`` (no path separators).

    Returns:
        The folder or file name, relative to the trajectory folder.

    Raises:
        ValueError: for an unknown ``kind`` or a camera name that is empty or holds a path separator.

    Example:
        >>> camera_entry("pose_name", "rcam_left")
        'pose_rcam_left.txt'
    """
    if kind not in CAMERA_ENTRIES:
        raise ValueError(f"camera entry must be one of {sorted(CAMERA_ENTRIES)}, got {kind!r}")
    return CAMERA_ENTRIES[kind][0].format(cam=_check_cam(cam))


def _camera_entry_function(kind: CameraEntry) -> functools.partial[str]:
    """``camera_entry`` with ``kind`` bound, documented from :data:`CAMERA_ENTRIES` (``help`` shows it)."""
    f = functools.partial(camera_entry, kind)
    pattern, what = CAMERA_ENTRIES[kind]
    f.__doc__ = f'{what}: ``"{pattern.format(cam="lcam_front")}"`` for the default camera ``"lcam_front"``.'
    return f


image_dir = _camera_entry_function("image_dir")
depth_dir = _camera_entry_function("depth_dir")
flow_dir = _camera_entry_function("flow_dir")
events_dir = _camera_entry_function("events_dir")
pose_name = _camera_entry_function("pose_name")
timestamps_name = _camera_entry_function("timestamps_name")


# ------------------------------------------------------------------------------------------------ flow
def read_flow_png_raw(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a TartanAir-v2 flow PNG without interpreting its mask.

    Args:
        path: ``flow_<cam>/XXXXXX_YYYYYY_flow.png`` (uint16, 3 channels).

    Returns:
        ``(flow, mask)``: flow ``(2, H, W)`` float32 in px (channel 0 = x) and the third (cv2-order)
        channel ``(H, W)`` uint16, as stored.

    Raises:
        FileNotFoundError: if the file is missing.
        DataFormatError: if it is not a 16-bit 3-channel PNG.
    """
    a = read_png16(path, channel_order="bgr")  # TartanAir encodes the cv2 array
    flow = (a[..., :2].astype(np.float32) - np.float32(FLOW_OFFSET)) / np.float32(FLOW_SCALE)
    return np.ascontiguousarray(flow.transpose(2, 0, 1)), a[..., 2].copy()


def read_flow_png(path: PathLike, valid_value: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Read a TartanAir-v2 flow PNG: ``flow = (cv2_array[..., :2] - 32768) / 64``.

    The mask semantics of real TartanAir-v2 files are unconfirmed (module docstring): a pixel is
    valid where the mask channel equals ``valid_value`` (1, which is what our writer stores).
    Invalid pixels keep their decoded flow values (0 for files written by :func:`write_flow_png`).

    Args:
        path: the flow PNG.
        valid_value: mask value meaning "valid".

    Returns:
        ``(flow, valid)``: ``(2, H, W)`` float32 px forward flow (channel 0 = x) and ``(H, W)`` bool.

    Raises:
        FileNotFoundError: if the file is missing.
        DataFormatError: if it is not a 16-bit 3-channel PNG.

    Example:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "000000_000001_flow.png")
        >>> f = np.zeros((2, 2, 3), np.float32); f[0] = 1.5; f[1] = -0.25
        >>> _ = write_flow_png(p, f, np.ones((2, 3), bool))
        >>> flow, valid = read_flow_png(p)
        >>> flow[:, 0, 0].tolist(), bool(valid.all())
        ([1.5, -0.25], True)
    """
    flow, mask = read_flow_png_raw(path)
    return flow, mask == int(valid_value)


def write_flow_png(
    path: PathLike,
    flow: Any,
    valid: Any = None,
    out_of_range: Literal["error", "invalid"] = "error",
) -> Path:
    """Write forward flow as a TartanAir-v2 flow PNG (uint16 x 3, ``round(flow * 64) + 32768``).

    Mask channel: 1 = valid, 0 = invalid (our convention; see the module docstring). Invalid pixels
    are written as flow 0 (32768), so NaN/inf there is allowed.

    Args:
        path: destination ``.png`` (written atomically; parent folders are created).
        flow: ``(2, H, W)`` float flow in px (channel 0 = x), numpy or torch.
        valid: ``(H, W)`` bool; ``None`` means valid wherever the flow is finite.
        out_of_range: what to do with valid pixels outside [-512, 511.984375] px: ``"error"`` raises,
            ``"invalid"`` marks them invalid.

    Returns:
        The path written.

    Raises:
        DataFormatError: wrong shapes, non-finite flow at valid pixels, or out-of-range flow with
            ``out_of_range="error"``.
    """
    if out_of_range not in ("error", "invalid"):
        raise ValueError(f"out_of_range must be 'error' or 'invalid', got {out_of_range!r}")
    f = as_numpy(flow, "flow").astype(np.float64)
    if f.ndim != 3 or f.shape[0] != 2:
        raise DataFormatError(f"{path}: flow has shape {f.shape}, expected (2, H, W)")
    h, w = f.shape[1:]
    finite = np.isfinite(f).all(axis=0)
    if valid is None:
        v = finite.copy()
    else:
        v = as_numpy(valid, "valid")
        if v.shape != (h, w):
            raise DataFormatError(f"{path}: valid has shape {v.shape}, expected {(h, w)} to match flow")
        v = v.astype(bool)
        bad = v & ~finite
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise DataFormatError(f"{path}: flow is not finite at valid pixel (row {r}, col {c})")
    outside = v & ((f < _FLOW_MIN) | (f > _FLOW_MAX)).any(axis=0)
    if outside.any():
        if out_of_range == "error":
            r, c = np.argwhere(outside)[0]
            raise DataFormatError(
                f"{path}: flow {f[:, r, c].tolist()} px at (row {r}, col {c}) is outside the PNG range "
                f"[{_FLOW_MIN}, {_FLOW_MAX}] (pass out_of_range='invalid' to mark such pixels invalid)"
            )
        v = v & ~outside
    enc = np.full((h, w, 3), FLOW_OFFSET, dtype=np.uint16)
    q = np.rint(np.where(v[None], f, 0.0) * FLOW_SCALE) + FLOW_OFFSET
    enc[..., 0] = np.clip(q[0], 0, 65535).astype(np.uint16)
    enc[..., 1] = np.clip(q[1], 0, 65535).astype(np.uint16)
    enc[..., 2] = v.astype(np.uint16)
    return write_png16(path, enc, channel_order="bgr")


def read_flow_npy(path: PathLike, mask_path: PathLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read TartanAir v1 / TartanVO flow ``XXXXXX_YYYYYY_flow.npy`` (float32 ``(H, W, 2)``).

    Args:
        path: the flow ``.npy``.
        mask_path: optional ``..._mask.npy`` (uint8). Its value semantics are unconfirmed; pixels with
            mask 0 are taken as valid (the v1 convention as TartanVO uses it). Without a mask, pixels
            with finite flow are valid.

    Returns:
        ``(flow, valid)``: ``(2, H, W)`` float32 px and ``(H, W)`` bool.

    Raises:
        FileNotFoundError: a file is missing.
        DataFormatError: wrong shape or dtype.
    """
    p = require_file(path)
    a = load_npy(p)
    if a.dtype.kind not in "iuf":
        raise DataFormatError(f"{p}: flow has dtype {a.dtype}, expected float32")
    check_array(a, ndim=3, last=2, where=str(p))
    flow = np.ascontiguousarray(a.astype(np.float32).transpose(2, 0, 1))
    valid = np.isfinite(flow).all(axis=0)
    if mask_path is not None:
        mp = require_file(mask_path)
        m = load_npy(mp)
        if m.shape != a.shape[:2]:
            raise DataFormatError(f"{mp}: mask has shape {m.shape}, expected {a.shape[:2]}")
        valid &= m == 0
    return flow, valid


# ----------------------------------------------------------------------------------------------- depth
def read_depth_png(path: PathLike) -> np.ndarray:
    """Read a TartanAir-v2 depth PNG: the cv2 BGRA uint8 array viewed as little-endian float32.

    Args:
        path: ``depth_<cam>/XXXXXX_<cam>_depth.png``.

    Returns:
        ``(H, W)`` float32 z-depth in metres.

    Raises:
        FileNotFoundError: if the file is missing.
        DataFormatError: if it is not a 4-channel 8-bit PNG.
    """
    a = imread_unchanged(path)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 4:
        raise DataFormatError(
            f"{path}: depth PNG has dtype {a.dtype} and shape {a.shape}, expected (H, W, 4) uint8 "
            "(float32 bytes in BGRA order)"
        )
    return np.ascontiguousarray(a).view("<f4")[..., 0].astype(np.float32)


def write_depth_png(path: PathLike, depth: Any) -> Path:
    """Write ``(H, W)`` z-depth (m) as a TartanAir-v2 depth PNG (float32 bytes as BGRA uint8), atomically.

    Every float32 value (inf and NaN included) round-trips bit-exactly.

    Raises:
        DataFormatError: if ``depth`` is not 2-D.
    """
    d = as_numpy(depth, "depth")
    if d.ndim != 2:
        raise DataFormatError(f"{path}: depth has shape {d.shape}, expected (H, W)")
    raw = np.ascontiguousarray(d.astype("<f4")).view(np.uint8).reshape(d.shape[0], d.shape[1], 4)
    return imwrite_png_atomic(path, raw)


# ---------------------------------------------------------------------------------------------- images
def read_image(path: PathLike, gray: bool = True) -> np.ndarray:
    """Read an 8-bit image.

    Args:
        path: the image file (PNG or anything OpenCV decodes).
        gray: return ``(H, W)`` grayscale (colour files are converted with OpenCV's BT.601 weights);
            else ``(H, W, 3)`` in **RGB** order (OpenCV's BGR is flipped here).

    Returns:
        uint8 array.

    Raises:
        FileNotFoundError: if the file is missing.
        DataFormatError: if it is not an 8-bit 1-, 3- or 4-channel image.
    """
    a = imread_unchanged(path)
    if a.dtype != np.uint8:
        raise DataFormatError(f"{path}: image has dtype {a.dtype}, expected 8-bit (uint8)")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim == 2:
        return a if gray else cv2.cvtColor(a, cv2.COLOR_GRAY2RGB)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise DataFormatError(f"{path}: image has shape {a.shape}, expected (H, W), (H, W, 3) or (H, W, 4)")
    if a.shape[2] == 4:
        return cv2.cvtColor(a, cv2.COLOR_BGRA2GRAY if gray else cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(a, cv2.COLOR_BGR2GRAY if gray else cv2.COLOR_BGR2RGB)


def write_image(path: PathLike, img: Any) -> Path:
    """Write an 8-bit ``(H, W)`` grayscale or ``(H, W, 3)`` RGB image as PNG, atomically.

    Raises:
        DataFormatError: if ``img`` is not uint8 of one of those shapes (convert floats explicitly,
            e.g. ``np.round(255 * x).astype(np.uint8)``, so the rounding rule is the caller's).
    """
    a = as_numpy(img, "img")
    if a.dtype != np.uint8:
        raise DataFormatError(f"{path}: image has dtype {a.dtype}, expected uint8")
    if a.ndim == 2:
        return imwrite_png_atomic(path, a)
    if a.ndim == 3 and a.shape[2] == 3:
        return imwrite_png_atomic(path, cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_RGB2BGR))
    raise DataFormatError(f"{path}: image has shape {a.shape}, expected (H, W) or (H, W, 3)")


# ----------------------------------------------------------------------------------------------- poses
def quaternion_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` float64 from quaternions ``(..., 4)`` in **xyzw** order.

    This is the file order of TartanAir (scipy's ``as_quat``); the code base otherwise uses wxyz, so
    this only rolls the components and calls :func:`evo_toolkit.geometry.se3.quaternion_wxyz_to_matrix`
    (quaternions are normalised first).
    """
    q = torch.as_tensor(np.asarray(q, dtype=np.float64))
    return quaternion_wxyz_to_matrix(q[..., [3, 0, 1, 2]]).numpy()


def matrix_to_quaternion_xyzw(r: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)``, **xyzw** order, ``w >= 0``, of rotation matrices ``(..., 3, 3)``."""
    q = matrix_to_quaternion_wxyz(torch.as_tensor(np.asarray(r, dtype=np.float64)))
    return q[..., [1, 2, 3, 0]].numpy()


def _load_table(path: PathLike, ncols: int, what: str, dtype: type = np.float64) -> np.ndarray:
    p = require_file(path)
    rows: list[list[str]] = []
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise DataFormatError(f"{p}: not a UTF-8 text file ({e}); expected {what} rows") from e
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != ncols:
            raise DataFormatError(f"{p}:{lineno}: expected {ncols} values ({what}), got {len(parts)}: {s!r}")
        rows.append(parts)
    if not rows:
        raise DataFormatError(f"{p}: no {what} rows found (empty file)")
    try:
        if dtype is np.int64:
            return np.array([[int(v) for v in r] for r in rows], dtype=np.int64)
        arr = np.array(rows, dtype=np.float64)
    except (ValueError, OverflowError) as e:
        raise DataFormatError(f"{p}: cannot parse {what} ({e})") from e
    if not np.isfinite(arr).all():
        i = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise DataFormatError(f"{p}: row {i} of {what} is not finite: {arr[i].tolist()}")
    return arr


def read_poses(path: PathLike) -> np.ndarray:
    r"""Read ``pose_<cam>.txt`` (TartanAir v1/v2: ``x y z qx qy qz qw`` per line, NED camera-in-world).

    Args:
        path: the pose file (blank lines and ``#`` comments are skipped).

    Returns:
        ``(N, 4, 4)`` float64 ``T_world_cam`` in **our** camera convention (x right, y down, z forward;
        the world axes re-labelled the same way): ``ned_to_cam(T_ned)``.

    Raises:
        FileNotFoundError: if the file is missing.
        DataFormatError: wrong column count, unparsable or non-finite values, or a zero quaternion.

    Example:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "pose_lcam_front.txt")
        >>> _ = open(p, "w").write("0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n")  # 1 m north = forward
        >>> read_poses(p)[1, :3, 3].tolist()
        [0.0, 0.0, 1.0]
    """
    arr = _load_table(path, 7, "pose 'x y z qx qy qz qw'")
    with np.errstate(over="ignore"):
        norms = np.linalg.norm(arr[:, 3:], axis=1)
    if not np.isfinite(norms).all():
        i = int(np.argmax(~np.isfinite(norms)))
        raise DataFormatError(f"{path}: pose row {i} has a quaternion too large to normalise: {arr[i, 3:]}")
    if (norms < 1e-6).any():
        i = int(np.argmax(norms < 1e-6))
        raise DataFormatError(f"{path}: pose row {i} has a zero quaternion {arr[i, 3:].tolist()}")
    T = np.tile(np.eye(4), (arr.shape[0], 1, 1))
    T[:, :3, :3] = quaternion_xyzw_to_matrix(arr[:, 3:])
    T[:, :3, 3] = arr[:, :3]
    return ned_to_cam(torch.from_numpy(T)).numpy()


def write_poses(path: PathLike, T_world_cam: Any) -> Path:
    """Write ``T_world_cam`` (our camera convention) as a TartanAir pose file (NED, xyzw), atomically.

    The exact inverse of :func:`read_poses` (values written with 17 significant digits).

    Args:
        path: destination ``pose_<cam>.txt``.
        T_world_cam: ``(N, 4, 4)`` camera-to-world poses (numpy or torch), rotation orthonormal.

    Returns:
        The path written.

    Raises:
        DataFormatError: wrong shape, non-finite values, a bottom row other than ``[0, 0, 0, 1]`` or a
            rotation block that is not a proper rotation (tolerance 1e-6).
    """
    T = as_numpy(T_world_cam, "T_world_cam").astype(np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise DataFormatError(f"{path}: T_world_cam has shape {T.shape}, expected (N, 4, 4)")
    if not np.isfinite(T).all():
        raise DataFormatError(f"{path}: T_world_cam has non-finite values")
    if not np.allclose(T[:, 3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise DataFormatError(f"{path}: T_world_cam bottom rows must be [0, 0, 0, 1]")
    r = T[:, :3, :3]
    ortho = np.abs(r @ np.swapaxes(r, 1, 2) - np.eye(3)).max(axis=(1, 2)) if len(T) else np.zeros(0)
    det = np.linalg.det(r) if len(T) else np.zeros(0)
    bad = (ortho > 1e-6) | (np.abs(det - 1.0) > 1e-6)
    if bad.any():
        i = int(np.argmax(bad))
        raise DataFormatError(f"{path}: T_world_cam[{i}] rotation is not orthonormal with det +1")
    ned = cam_to_ned(torch.from_numpy(T)).numpy() if len(T) else T
    q = matrix_to_quaternion_xyzw(ned[:, :3, :3]) if len(T) else np.zeros((0, 4))
    rows = np.concatenate([ned[:, :3, 3], q], axis=1)
    text = "".join(" ".join(f"{v:.17g}" for v in row) + "\n" for row in rows)
    return write_text_atomic(path, text)


# ------------------------------------------------------------------------------------------ timestamps
def read_timestamps(path: PathLike) -> np.ndarray:
    """Read ``timestamps_<cam>.txt``: one integer µs per line, strictly increasing.

    Returns:
        ``(N,)`` int64 µs.

    Raises:
        FileNotFoundError: if the file is missing.
        DataFormatError: a non-integer value (seconds must be converted by whoever writes the file),
            an empty file, or timestamps that do not strictly increase.
    """
    p = require_file(path)
    try:
        ts = _load_table(p, 1, "integer µs timestamp", dtype=np.int64)[:, 0]
    except DataFormatError as e:
        raise DataFormatError(f"{e} (timestamps must be integer microseconds)") from e
    if ts.size > 1 and (np.diff(ts) <= 0).any():
        i = int(np.argmax(np.diff(ts) <= 0)) + 1
        raise DataFormatError(f"{p}: timestamp {i} ({ts[i]}) is not after timestamp {i - 1} ({ts[i - 1]})")
    return ts


def write_timestamps(path: PathLike, ts: Any) -> Path:
    """Write ``(N,)`` integer µs timestamps (strictly increasing), one per line, atomically.

    Raises:
        DataFormatError: non-integer dtype, wrong shape, or not strictly increasing.
    """
    a = as_numpy(ts, "timestamps_us")
    if a.ndim != 1:
        raise DataFormatError(f"{path}: timestamps have shape {a.shape}, expected (N,)")
    if not np.issubdtype(a.dtype, np.integer):
        raise DataFormatError(f"{path}: timestamps have dtype {a.dtype}, expected integer µs")
    a = a.astype(np.int64)
    if a.size > 1 and (np.diff(a) <= 0).any():
        raise DataFormatError(f"{path}: timestamps must strictly increase")
    return write_text_atomic(path, "".join(f"{int(v)}\n" for v in a))


# ---------------------------------------------------------------------------------------------- events
def read_event_npz(path: PathLike, height: int, width: int) -> Events:
    """Read per-pair TartanAir-v2 events (``XXXXXX_YYYYYY_event_cam.npz``, key ``event_data``).

    ``event_data`` is int ``(N, 4)`` with columns ``[t (µs), x, y, p (0/1)]``
    (``tartanair/event_utils.py``; that this is the released ``events_<cam>.zip`` format is
    unconfirmed). Polarity is converted to ±1 here. Events are stably sorted by time if needed.

    Args:
        path: the ``.npz`` file.
        height: sensor height in pixels (640 for TartanAir-v2).
        width: sensor width in pixels (640 for TartanAir-v2).

    Returns:
        :class:`~evo_toolkit.events.Events` with int32 coordinates.

    Raises:
        FileNotFoundError: if the file is missing.
        DataFormatError: missing key, wrong shape, floating timestamps, bad polarity or coordinates.
    """
    p = require_file(path)
    a = load_npz(p, ["event_data"])["event_data"]
    if a.ndim != 2 or a.shape[1] != 4:
        raise DataFormatError(f"{p}: event_data has shape {a.shape}, expected (N, 4) [t, x, y, p]")
    if not np.issubdtype(a.dtype, np.integer):
        raise DataFormatError(f"{p}: event_data has dtype {a.dtype}, expected integers (t in µs)")
    if a.dtype == np.uint64 and a.size and int(a.max()) >= 2**63:
        raise DataFormatError(f"{p}: event_data holds values beyond the int64 range")
    a = a.astype(np.int64)
    for col, name, size in ((1, "x", width), (2, "y", height)):  # before the int32 cast (no wrap-around)
        out = (a[:, col] < 0) | (a[:, col] >= int(size))
        if out.any():
            i = int(np.argmax(out))
            raise DataFormatError(
                f"{p}: invalid events: event_data[{i}] {name} = {int(a[i, col])}, "
                f"expected 0 <= {name} < {size}"
            )
    if a.shape[0] > 1 and (np.diff(a[:, 0]) < 0).any():
        a = a[np.argsort(a[:, 0], kind="stable")]
    try:
        return Events.from_numpy(
            x=a[:, 1].astype(np.int32), y=a[:, 2].astype(np.int32), t=a[:, 0], p=a[:, 3],
            height=int(height), width=int(width), polarity="01",
        )
    except EventFormatError as e:
        raise DataFormatError(f"{p}: invalid events: {e}") from e


def write_event_npz(path: PathLike, events: Events) -> Path:
    """Write events in the per-pair npz convention (``event_data`` int64 ``[t, x, y, p01]``), atomically.

    Raises:
        DataFormatError: if the events have float (rectified) coordinates.
    """
    if events.is_rectified:
        raise DataFormatError(f"{path}: the npz convention stores integer pixels; got rectified events")
    d = events.to_numpy()
    data = np.stack(
        [d["t"].astype(np.int64), d["x"].astype(np.int64), d["y"].astype(np.int64),
         (d["p"] > 0).astype(np.int64)], axis=1,
    )
    return save_npz_atomic(path, {"event_data": data})


# -------------------------------------------------------------------------------------------- meta.json
def _check_meta(meta: Any, where: str) -> dict[str, Any]:
    if not isinstance(meta, dict):
        raise DataFormatError(f"{where}: expected a JSON object, got {type(meta).__name__}")
    if meta.get("format") != META_FORMAT:
        raise DataFormatError(f"{where}: field 'format' is {meta.get('format')!r}, expected {META_FORMAT!r}")
    if meta.get("version") != META_VERSION:
        raise DataFormatError(f"{where}: field 'version' is {meta.get('version')!r}, expected {META_VERSION}")
    for k in ("height", "width"):
        v = meta.get(k)
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise DataFormatError(f"{where}: field {k!r} is {v!r}, expected a positive int")
    k = meta.get("intrinsics")
    if not (
        isinstance(k, list)
        and len(k) == 4
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in k)
    ):
        raise DataFormatError(
            f"{where}: field 'intrinsics' is {k!r}, expected [fx, fy, cx, cy] (4 finite numbers)"
        )
    return meta


def read_meta(path: PathLike) -> dict[str, Any]:
    """Read and check the ``meta.json`` of a simulated sequence.

    Required: ``format == "evo_toolkit-sim"``, ``version == 1``, ``intrinsics`` (4 numbers
    ``[fx, fy, cx, cy]``), integer ``height`` and ``width``. Other keys (``spec``, ``simulator``,
    ``num_frames``, ``num_events``, ``complete``) are passed through.

    Raises:
        FileNotFoundError: if the file is missing.
        DataFormatError: invalid JSON, or a missing/invalid required field (named in the message).
    """
    p = require_file(path)
    try:
        meta = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
        raise DataFormatError(f"{p}: invalid JSON ({e})") from e
    return _check_meta(meta, str(p))


def write_meta(path: PathLike, meta: Mapping[str, Any]) -> Path:
    """Write ``meta.json`` atomically (``format`` and ``version`` are filled in when absent).

    Raises:
        DataFormatError: if ``meta`` would not pass :func:`read_meta`'s checks (nothing is written).
    """
    m = {"format": META_FORMAT, "version": META_VERSION, **dict(meta)}
    if "intrinsics" in m:
        m["intrinsics"] = [float(v) for v in as_numpy(m["intrinsics"], "intrinsics").reshape(-1)]
    _check_meta(m, str(path))
    return write_json_atomic(path, m)
