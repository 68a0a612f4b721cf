"""DSEC / DSEC-Flow codecs: flow PNGs, rectify maps, ``cam_to_cam.yaml``, timestamp files, submissions.

Pure file <-> array functions (no torch datasets; those live in :mod:`evo_toolkit.data.datasets.dsec`).
Formats follow ``docs/formats.md`` §2:

* Flow PNG (GT and submission): 16-bit, 3 channels, **RGB** order as imageio/FreeImage reads it;
  ``u = (R - 2**15) / 128``, ``v = (G - 2**15) / 128``, ``valid = (B == 1)``. Invalid pixels decode
  to flow 0. Submissions use the same encoding with ``B = 0`` everywhere.
* ``rectify_map.h5``: dataset ``rectify_map`` float32 ``(480, 640, 2)``, ``rectify_map[y, x] =
  (x_rect, y_rect)`` in the rectified left event camera ``camRect0``.
* ``cam_to_cam.yaml``: ``intrinsics.camRect{0..3}.camera_matrix = [fx, fy, cx, cy]`` and more.
* ``forward_timestamps.txt`` (train) and the test-set ``<seq>.csv``: comma-separated int64 µs
  ``from_timestamp_us, to_timestamp_us[, file_index]`` with a ``#`` header line.
* Disparity PNG: uint16, ``disparity = value / 256``, 0 = invalid.

The event file itself (``events.h5``) is read by :class:`evo_toolkit.events.h5.EventReader`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import hdf5plugin  # noqa: F401  (registers Blosc; DSEC's h5 files need it)
import numpy as np
import yaml

from evo_toolkit.formats._io import PathLike, as_numpy, imread_unchanged, read_h5, require_file
from evo_toolkit.formats.png16 import read_png16, write_png16
from evo_toolkit.utils.errors import DataFormatError
from evo_toolkit.utils.io import atomic_h5, write_text_atomic

__all__ = [
    "DSEC_FLOW_OFFSET",
    "DSEC_FLOW_SCALE",
    "DSEC_SIZE",
    "DSEC_TEST_SEQUENCES",
    "FlowTimestamps",
    "decode_flow",
    "encode_flow",
    "read_cam_to_cam",
    "read_disparity_png",
    "read_flow_png",
    "read_flow_timestamps",
    "read_image_timestamps",
    "read_rectify_map",
    "rectified_intrinsics",
    "submission_path",
    "write_cam_to_cam",
    "write_flow_png",
    "write_flow_timestamps",
    "write_image_timestamps",
    "write_rectify_map",
    "write_submission",
]

DSEC_FLOW_SCALE = 128.0
DSEC_FLOW_OFFSET = 2**15
DSEC_SIZE = (480, 640)
"""``(height, width)`` of the DSEC event cameras."""
DSEC_TEST_SEQUENCES = (
    "interlaken_00_b", "interlaken_01_a", "thun_01_a", "thun_01_b",
    "zurich_city_12_a", "zurich_city_14_c", "zurich_city_15_a",
)
"""The DSEC-Flow test sequences (E-RAFT ``download_dsec_test.py``)."""


# ----------------------------------------------------------------------------------------- flow PNGs
def decode_flow(image: np.ndarray, where: str = "flow") -> tuple[np.ndarray, np.ndarray]:
    """Decode a DSEC flow image ``(H, W, 3)`` uint16 (RGB order) into flow and validity.

    Args:
        image: ``(H, W, 3)`` uint16, channel 0 = R = u, 1 = G = v, 2 = B = validity.
        where: name used in error messages.

    Returns:
        ``(flow, valid)``: ``(2, H, W)`` float32 pixels (channel 0 = x) and ``(H, W)`` bool;
        flow is 0 where invalid.

    Raises:
        DataFormatError: for a wrong shape or dtype.
    """
    if image.dtype != np.uint16 or image.ndim != 3 or image.shape[2] != 3:
        raise DataFormatError(f"{where}: expected a (H, W, 3) uint16 flow image, got {image.shape} "
                              f"{image.dtype}")
    valid = image[..., 2] == 1
    flow = (image[..., :2].astype(np.float32) - np.float32(DSEC_FLOW_OFFSET)) / np.float32(DSEC_FLOW_SCALE)
    flow = np.where(valid[..., None], flow, np.float32(0.0))
    return np.ascontiguousarray(flow.transpose(2, 0, 1)), valid


def encode_flow(flow: Any, valid: Any | None = None, clip: bool = False, where: str = "flow") -> np.ndarray:
    """Encode flow as a DSEC 16-bit image: ``rint(flow * 128 + 2**15)``, validity in channel 2.

    Args:
        flow: ``(2, H, W)`` pixels (numpy or torch), channel 0 = x.
        valid: ``(H, W)`` bool, or ``None`` for the submission format (channel 2 = 0 everywhere).
            Invalid pixels get 0 in all channels (what DSEC stores there is unconfirmed).
        clip: clip values outside the representable range ``[-256, 256 - 1/128]`` px instead of raising.
        where: name used in error messages.

    Returns:
        ``(H, W, 3)`` uint16 in RGB order.

    Raises:
        DataFormatError: for a wrong shape, non-finite values, or (``clip=False``) values out of range.
    """
    f = as_numpy(flow, "flow").astype(np.float64)
    if f.ndim != 3 or f.shape[0] != 2:
        raise DataFormatError(f"{where}: flow has shape {f.shape}, expected (2, H, W)")
    if not np.isfinite(f).all():
        raise DataFormatError(f"{where}: flow holds non-finite values")
    code = np.rint(f * DSEC_FLOW_SCALE + DSEC_FLOW_OFFSET)
    if clip:
        code = np.clip(code, 0, 65535)
    elif code.size and (code.min() < 0 or code.max() > 65535):
        raise DataFormatError(
            f"{where}: flow range [{f.min():.2f}, {f.max():.2f}] px exceeds the 16-bit encoding "
            "[-256, 255.99] px (pass clip=True to clip)"
        )
    h, w = f.shape[1:]
    out = np.zeros((h, w, 3), np.uint16)
    out[..., 0] = code[0]
    out[..., 1] = code[1]
    if valid is not None:
        v = as_numpy(valid, "valid").astype(bool)
        if v.shape != (h, w):
            raise DataFormatError(f"{where}: valid has shape {v.shape}, expected {(h, w)}")
        out[~v] = 0
        out[..., 2] = v
    return out


def read_flow_png(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a DSEC-Flow ground-truth PNG.

    Args:
        path: ``flow/forward/XXXXXX.png``.

    Returns:
        ``(flow, valid)``: ``(2, H, W)`` float32 px (forward, channel 0 = x; 0 where invalid) and
        ``(H, W)`` bool.

    Raises:
        FileNotFoundError: missing file.
        DataFormatError: not a 16-bit 3-channel PNG.

    Example:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "000000.png")
        >>> _ = write_flow_png(p, np.full((2, 2, 3), 1.5, np.float32), np.ones((2, 3), bool))
        >>> f, v = read_flow_png(p); float(f[0, 0, 0]), bool(v.all())
        (1.5, True)
    """
    return decode_flow(read_png16(path, "rgb"), where=str(path))


def write_flow_png(path: PathLike, flow: Any, valid: Any | None = None, clip: bool = False) -> Path:
    """Write a DSEC flow PNG (GT format with ``valid``, submission format with ``valid=None``), atomically.

    Args:
        path: destination ``.png``.
        flow: ``(2, H, W)`` px.
        valid: ``(H, W)`` bool or ``None`` (submission: 3rd channel 0).
        clip: clip out-of-range flow instead of raising.

    Returns:
        The path written.
    """
    return write_png16(path, encode_flow(flow, valid, clip=clip, where=str(path)), "rgb")


def read_disparity_png(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a DSEC disparity PNG: uint16 ``value / 256`` px, 0 = invalid.

    Returns:
        ``(disparity (H, W) float32 px, valid (H, W) bool)``.

    Raises:
        DataFormatError: not a single-channel 16-bit PNG.
    """
    img = imread_unchanged(path)
    if img.dtype != np.uint16 or img.ndim != 2:
        raise DataFormatError(f"{path}: disparity PNG is {img.shape} {img.dtype}, expected (H, W) uint16")
    return img.astype(np.float32) / np.float32(256.0), img > 0


# ----------------------------------------------------------------------------------------- rectify map
def read_rectify_map(path: PathLike) -> np.ndarray:
    """Read ``rectify_map.h5``.

    Returns:
        ``(H, W, 2)`` float32: ``map[y, x] = (x_rect, y_rect)`` of raw pixel ``(x, y)`` in camRect0.

    Raises:
        FileNotFoundError: missing file.
        DataFormatError: unreadable HDF5, no ``rectify_map`` dataset, wrong shape or dtype.
    """
    p = require_file(path)
    with read_h5(p) as f:
        if "rectify_map" not in f:
            raise DataFormatError(f"{p}: missing dataset 'rectify_map' (have {sorted(f.keys())})")
        d = f["rectify_map"]
        if d.ndim != 3 or d.shape[2] != 2:
            raise DataFormatError(f"{p}: rectify_map has shape {d.shape}, expected (H, W, 2)")
        if not np.issubdtype(d.dtype, np.floating):
            raise DataFormatError(f"{p}: rectify_map has dtype {d.dtype}, expected float32")
        m = np.asarray(d[()], dtype=np.float32)
    if not np.isfinite(m).all():
        raise DataFormatError(f"{p}: rectify_map holds non-finite values")
    return m


def write_rectify_map(path: PathLike, rectify_map: Any) -> Path:
    """Write ``rectify_map.h5`` (dataset ``rectify_map``, float32 ``(H, W, 2)``), atomically."""
    m = as_numpy(rectify_map, "rectify_map").astype(np.float32)
    if m.ndim != 3 or m.shape[2] != 2:
        raise DataFormatError(f"{path}: rectify_map has shape {m.shape}, expected (H, W, 2)")
    with atomic_h5(path) as f:
        f.create_dataset("rectify_map", data=m)
    return Path(path)


# ----------------------------------------------------------------------------------------- calibration
def read_cam_to_cam(path: PathLike) -> dict:
    """Read ``calibration/cam_to_cam.yaml`` as a nested dict.

    ``cam0`` = left event, ``cam1`` = left frame, ``cam2`` = right frame, ``cam3`` = right event;
    ``camRectX`` = rectified camX; ``T_XY`` maps camY points into camX; ``R_rectX`` rotates camX into
    camRectX. Values are returned as parsed (lists of floats); use :func:`rectified_intrinsics` for
    the camRect intrinsics.

    Raises:
        FileNotFoundError: missing file.
        DataFormatError: not YAML, not a mapping, or without an ``intrinsics`` mapping.
    """
    p = require_file(path)
    try:
        data = yaml.safe_load(p.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise DataFormatError(f"{p}: not a valid YAML file ({e})") from e
    if not isinstance(data, dict) or not isinstance(data.get("intrinsics"), dict):
        raise DataFormatError(f"{p}: expected a mapping with an 'intrinsics' section")
    return data


def rectified_intrinsics(
    cam_to_cam: dict, camera: str = "camRect0", where: str = "cam_to_cam.yaml"
) -> np.ndarray:
    """``[fx, fy, cx, cy]`` float32 of ``intrinsics.<camera>.camera_matrix`` (default: camRect0, left events).

    Raises:
        DataFormatError: the key is missing or not 4 finite numbers.
    """
    try:
        values = cam_to_cam["intrinsics"][camera]["camera_matrix"]
        k = np.asarray(values, dtype=np.float64).reshape(-1)
    except (KeyError, TypeError, ValueError) as e:
        raise DataFormatError(f"{where}: missing or malformed intrinsics.{camera}.camera_matrix ({e})") from e
    if k.shape != (4,) or not np.isfinite(k).all():
        raise DataFormatError(f"{where}: intrinsics.{camera}.camera_matrix = {values!r}, "
                              "expected [fx, fy, cx, cy]")
    return k.astype(np.float32)


def write_cam_to_cam(path: PathLike, cam_to_cam: dict) -> Path:
    """Write a ``cam_to_cam.yaml`` (block style, as DSEC's), atomically."""
    if not isinstance(cam_to_cam, dict) or "intrinsics" not in cam_to_cam:
        raise DataFormatError(f"{path}: cam_to_cam must be a mapping with an 'intrinsics' section")
    return write_text_atomic(path, yaml.safe_dump(cam_to_cam, default_flow_style=None, sort_keys=False))


# ----------------------------------------------------------------------------------------- timestamps
@dataclass(frozen=True)
class FlowTimestamps:
    """Rows of a DSEC forward-flow timestamp file.

    Attributes:
        from_us: ``(N,)`` int64 µs, start of each flow window (common clock).
        to_us: ``(N,)`` int64 µs, end of each window.
        file_index: ``(N,)`` int64 submission file index (test-set CSVs), else ``None``.
    """

    from_us: np.ndarray
    to_us: np.ndarray
    file_index: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.from_us.shape[0])


_SPLIT = re.compile(r"\s*,\s*|\s+")


def _read_int_table(path: PathLike, what: str) -> np.ndarray:
    """Rows of integers separated by commas and/or spaces; ``#`` lines and one textual header skipped."""
    p = require_file(path)
    try:
        lines = p.read_text().splitlines()
    except UnicodeDecodeError as e:
        raise DataFormatError(f"{p}: not a text file ({e})") from e
    rows: list[list[int]] = []
    for lineno, line in enumerate(lines, 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = [q for q in _SPLIT.split(s) if q]
        try:
            rows.append([int(q) for q in parts])
        except ValueError as e:
            if not rows and lineno == 1:  # a header without '#' (third-party readers skip one line)
                continue
            raise DataFormatError(f"{p}:{lineno}: expected integer {what}, got {s!r}") from e
        if len(rows[-1]) != len(rows[0]):
            raise DataFormatError(f"{p}:{lineno}: {len(rows[-1])} columns, expected {len(rows[0])}")
    if not rows:
        return np.zeros((0, 0), np.int64)
    try:
        return np.asarray(rows, dtype=np.int64)
    except OverflowError as e:
        raise DataFormatError(f"{p}: a value is outside the int64 range (expected {what})") from e


def read_flow_timestamps(path: PathLike) -> FlowTimestamps:
    """Read ``flow/forward_timestamps.txt`` (2 columns) or a test-set ``<seq>.csv`` (3 columns).

    Both are comma-separated int64 µs ``from_timestamp_us, to_timestamp_us[, file_index]`` with a
    header line starting with ``#`` (a header without ``#`` is also skipped). NumPy >= 2 rejects the
    official checker's ``delimiter=', '``; this reader accepts any comma/space separation.

    Raises:
        FileNotFoundError: missing file.
        DataFormatError: non-integer values, ragged rows, a column count other than 2 or 3, or a row
            with ``to <= from``.
    """
    a = _read_int_table(path, "µs timestamps")
    if a.size == 0:
        return FlowTimestamps(np.zeros(0, np.int64), np.zeros(0, np.int64), None)
    if a.shape[1] not in (2, 3):
        raise DataFormatError(f"{path}: {a.shape[1]} columns, expected 2 (from, to) or 3 "
                              "(from, to, file_index)")
    bad = np.nonzero(a[:, 1] <= a[:, 0])[0]
    if bad.size:
        raise DataFormatError(f"{path}: row {int(bad[0])} has to_timestamp_us <= from_timestamp_us")
    return FlowTimestamps(a[:, 0].copy(), a[:, 1].copy(), a[:, 2].copy() if a.shape[1] == 3 else None)


def write_flow_timestamps(path: PathLike, from_us: Any, to_us: Any, file_index: Any | None = None) -> Path:
    """Write a forward-flow timestamp file (``file_index`` given: the test-set CSV layout), atomically."""
    cols = [as_numpy(from_us, "from_us").astype(np.int64), as_numpy(to_us, "to_us").astype(np.int64)]
    header = "# from_timestamp_us, to_timestamp_us"
    if file_index is not None:
        cols.append(as_numpy(file_index, "file_index").astype(np.int64))
        header += ", file_index"
    n = cols[0].shape[0]
    if any(c.shape != (n,) for c in cols):
        raise DataFormatError(f"{path}: columns have shapes {[c.shape for c in cols]}, expected ({n},) each")
    body = "".join(", ".join(str(int(v)) for v in row) + "\n" for row in zip(*cols))
    return write_text_atomic(path, header + "\n" + body)


def read_image_timestamps(path: PathLike) -> np.ndarray:
    """Read ``image_timestamps.txt``: one int64 µs per line. Returns ``(N,)`` int64.

    Raises:
        DataFormatError: a line that is not one integer, or timestamps that decrease.
    """
    a = _read_int_table(path, "µs timestamps")
    if a.size == 0:
        return np.zeros(0, np.int64)
    if a.shape[1] != 1:
        raise DataFormatError(f"{path}: {a.shape[1]} columns, expected one timestamp per line")
    t = a[:, 0].copy()
    if t.size > 1 and (np.diff(t) < 0).any():
        raise DataFormatError(f"{path}: timestamps decrease at row {int(np.argmax(np.diff(t) < 0)) + 1}")
    return t


def write_image_timestamps(path: PathLike, timestamps_us: Any) -> Path:
    """Write one int64 µs per line, atomically."""
    t = as_numpy(timestamps_us, "timestamps_us").astype(np.int64).reshape(-1)
    return write_text_atomic(path, "".join(f"{int(v)}\n" for v in t))


# ----------------------------------------------------------------------------------------- submission
def submission_path(out_dir: PathLike, sequence: str, file_index: int) -> Path:
    """``<out_dir>/<sequence>/<file_index:06d>.png``, the benchmark's layout."""
    if int(file_index) < 0:
        raise ValueError(f"file_index must be >= 0, got {file_index}")
    return Path(out_dir) / sequence / f"{int(file_index):06d}.png"


def write_submission(
    out_dir: PathLike,
    sequence: str,
    file_index: int,
    flow: Any,
    expected_size: tuple[int, int] | None = DSEC_SIZE,
    clip: bool = True,
) -> Path:
    """Write one DSEC-Flow benchmark file: ``<out_dir>/<sequence>/<file_index:06d>.png``.

    Same u/v encoding as the GT, 3rd channel 0, RGB order (``check_optical_flow_submission.py``).

    Args:
        out_dir: the submission root (one sub-folder per test sequence).
        sequence: test sequence name, e.g. ``"thun_01_a"``.
        file_index: the ``file_index`` column of the sequence's CSV.
        flow: ``(2, H, W)`` forward flow in px over the CSV row's window.
        expected_size: ``(H, W)`` the benchmark expects (480, 640); ``None`` skips the check.
        clip: clip flow beyond ±256 px to the encodable range (default; the server needs a file).

    Returns:
        The path written.

    Raises:
        DataFormatError: wrong shape or non-finite flow.
    """
    path = submission_path(out_dir, sequence, file_index)
    f = as_numpy(flow, "flow")
    if expected_size is not None and tuple(f.shape) != (2, *expected_size):
        raise DataFormatError(f"{path}: flow has shape {tuple(f.shape)}, expected (2, {expected_size[0]}, "
                              f"{expected_size[1]})")
    return write_flow_png(path, f, None, clip=clip)
