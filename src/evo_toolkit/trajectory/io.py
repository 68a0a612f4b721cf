"""TUM and KITTI trajectory files (read and atomic write), so results can be cross-checked with evo's CLI.

- **TUM** (``timestamp tx ty tz qx qy qz qw`` per line, timestamp in seconds, ``#`` comment lines):
  this module is the only place where the ``x y z w`` quaternion order appears; inside the code
  quaternions are ``(w, x, y, z)`` (kornia, evo). Timestamps become int64 µs, rounded half-even
  from the exact decimal text (no float rounding of large epoch times).
- **KITTI** (12 numbers per line: the first three rows of ``T_world_cam``, row-major): no timestamps,
  so :func:`read_kitti_poses` returns poses and :func:`read_kitti` asks for the timestamps.
"""

from __future__ import annotations

import os
from decimal import ROUND_HALF_EVEN, Decimal, InvalidOperation
from pathlib import Path
from typing import Any

import numpy as np
import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix, rotation_matrix_to_quaternion

from evo_toolkit.trajectory._se3 import SE3_ATOL, as_float64, check_se3
from evo_toolkit.trajectory.trajectory import Trajectory
from evo_toolkit.utils.errors import DataFormatError
from evo_toolkit.utils.io import write_text_atomic

__all__ = ["read_kitti", "read_kitti_poses", "read_tum", "write_kitti", "write_tum"]

PathLike = str | os.PathLike

#: Largest accepted deviation of a TUM quaternion's norm from 1 (files store ~6-9 digits).
QUAT_NORM_TOL = 1e-3


def _data_lines(path: PathLike) -> list[tuple[int, list[str]]]:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"trajectory file not found: {p}")
    rows = []
    with open(p, encoding="utf-8") as f:
        for lineno, line in enumerate(f, start=1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            rows.append((lineno, s.replace(",", " ").split()))
    return rows


def _seconds_to_us(text: str, path: PathLike, lineno: int) -> int:
    try:
        d = Decimal(text)
    except InvalidOperation as e:
        raise DataFormatError(f"{path}:{lineno}: timestamp {text!r} is not a number") from e
    if not d.is_finite():
        raise DataFormatError(f"{path}:{lineno}: timestamp {text!r} is not finite")
    return int((d * 1_000_000).to_integral_value(rounding=ROUND_HALF_EVEN))


def _floats(fields: list[str], path: PathLike, lineno: int, what: str) -> list[float]:
    try:
        vals = [float(v) for v in fields]
    except ValueError as e:
        raise DataFormatError(f"{path}:{lineno}: {what} has a non-numeric field ({e})") from e
    if not all(np.isfinite(vals)):
        raise DataFormatError(f"{path}:{lineno}: {what} has a NaN or inf field")
    return vals


def _check_increasing(ts: list[int], linenos: list[int], path: PathLike) -> None:
    for k in range(1, len(ts)):
        if ts[k] <= ts[k - 1]:
            raise DataFormatError(
                f"{path}:{linenos[k]}: timestamp {ts[k]} us is not after the previous one "
                f"({ts[k - 1]} us, line {linenos[k - 1]}); timestamps must be strictly increasing"
            )


def read_tum(path: PathLike) -> Trajectory:
    """Read a TUM RGB-D trajectory file.

    Each data line is ``timestamp tx ty tz qx qy qz qw`` (seconds, metres, unit quaternion with the
    real part last); blank lines and lines starting with ``#`` are skipped; commas also separate
    fields. Quaternions are normalised after checking that their norm is within
    :data:`QUAT_NORM_TOL` of 1.

    Args:
        path: the file.

    Returns:
        A :class:`Trajectory` (CPU, float64 poses ``T_world_cam``, int64 µs timestamps).

    Raises:
        FileNotFoundError: if the file does not exist.
        DataFormatError: naming the file and line for: a field count other than 8, a non-numeric or
            non-finite value, a quaternion that is not unit length, non-increasing timestamps, or
            no data lines at all.
    """
    rows = _data_lines(path)
    if not rows:
        raise DataFormatError(f"{path}: no data lines (expected 'timestamp tx ty tz qx qy qz qw')")
    ts, vals, linenos = [], [], []
    for lineno, fields in rows:
        if len(fields) != 8:
            raise DataFormatError(
                f"{path}:{lineno}: expected 8 fields 'timestamp tx ty tz qx qy qz qw', got {len(fields)}"
            )
        ts.append(_seconds_to_us(fields[0], path, lineno))
        vals.append(_floats(fields[1:], path, lineno, "pose"))
        linenos.append(lineno)
    _check_increasing(ts, linenos, path)
    arr = torch.tensor(vals, dtype=torch.float64)
    q_xyzw = arr[:, 3:7]
    norm = torch.linalg.vector_norm(q_xyzw, dim=1)
    bad = (norm - 1.0).abs() > QUAT_NORM_TOL
    if bool(bad.any()):
        k = int(bad.nonzero()[0, 0])
        raise DataFormatError(
            f"{path}:{linenos[k]}: quaternion (qx qy qz qw) has norm {float(norm[k]):.6g}, expected 1"
        )
    q_wxyz = torch.cat((q_xyzw[:, 3:4], q_xyzw[:, :3]), dim=1) / norm[:, None]
    poses = torch.eye(4, dtype=torch.float64).repeat(len(ts), 1, 1)
    poses[:, :3, :3] = quaternion_to_rotation_matrix(q_wxyz)
    poses[:, :3, 3] = arr[:, :3]
    return Trajectory(torch.tensor(ts, dtype=torch.int64), poses)


def _format_seconds(t_us: int) -> str:
    sign = "-" if t_us < 0 else ""
    a = abs(int(t_us))
    return f"{sign}{a // 1_000_000}.{a % 1_000_000:06d}"


def write_tum(path: PathLike, traj: Trajectory, header: str | None = None) -> Path:
    """Write a trajectory as a TUM file (atomic: temp file + rename).

    Timestamps are written exactly as seconds with 6 decimals; values with 17 significant digits
    (lossless float64); quaternions ``qx qy qz qw`` with ``qw >= 0``.

    Args:
        path: destination file (parent folders are created).
        traj: the trajectory.
        header: optional comment text, written as ``#`` lines at the top.

    Returns:
        The path written.
    """
    poses = traj.poses.cpu()
    q = rotation_matrix_to_quaternion(poses[:, :3, :3].contiguous()) if len(traj) else torch.zeros(0, 4)
    q = torch.where(q[:, :1] < 0, -q, q)
    t = poses[:, :3, 3]
    lines = []
    if header:
        lines += [f"# {h}" for h in header.splitlines()]
    else:
        lines.append("# timestamp tx ty tz qx qy qz qw")
    for k, t_us in enumerate(traj.timestamps_us.cpu().tolist()):
        x, y, z = t[k].tolist()
        w, qx, qy, qz = q[k].tolist()
        lines.append(
            f"{_format_seconds(t_us)} {x:.17g} {y:.17g} {z:.17g} {qx:.17g} {qy:.17g} {qz:.17g} {w:.17g}"
        )
    return write_text_atomic(path, "\n".join(lines) + "\n")


def read_kitti_poses(path: PathLike) -> torch.Tensor:
    """Read a KITTI odometry pose file: 12 numbers per line, the top 3x4 of ``T_world_cam``, row-major.

    Args:
        path: the file (``#`` lines and blank lines are skipped).

    Returns:
        ``(N, 4, 4)`` float64 poses (CPU).

    Raises:
        FileNotFoundError: if the file does not exist.
        DataFormatError: naming the file and line for a field count other than 12, a non-numeric value,
            a rotation that is not orthonormal within the SE(3) tolerance, or an empty file.
    """
    rows = _data_lines(path)
    if not rows:
        raise DataFormatError(f"{path}: no data lines (expected 12 numbers per line)")
    vals = []
    for lineno, fields in rows:
        if len(fields) != 12:
            raise DataFormatError(
                f"{path}:{lineno}: expected 12 numbers (3x4 row-major pose), got {len(fields)}"
            )
        vals.append(_floats(fields, path, lineno, "pose"))
    poses = torch.eye(4, dtype=torch.float64).repeat(len(vals), 1, 1)
    poses[:, :3, :] = torch.tensor(vals, dtype=torch.float64).reshape(-1, 3, 4)
    try:
        check_se3(poses, "pose", SE3_ATOL)
    except ValueError as e:
        k = int(str(e).split("[", 1)[1].split("]", 1)[0])
        raise DataFormatError(f"{path}:{rows[k][0]}: {e}") from e
    return poses


def read_kitti(path: PathLike, timestamps_us: torch.Tensor | Any) -> Trajectory:
    """Read a KITTI pose file into a :class:`Trajectory` with the given ``(N,)`` int64 µs timestamps.

    KITTI files carry no time; pass the dataset's own timestamps (never invented ones).

    Raises:
        DataFormatError: as :func:`read_kitti_poses`, or when the number of timestamps differs from
            the number of poses.
    """
    poses = read_kitti_poses(path)
    ts = torch.as_tensor(timestamps_us)
    if ts.ndim != 1 or ts.shape[0] != poses.shape[0]:
        raise DataFormatError(f"{path}: {poses.shape[0]} poses but timestamps_us has shape {tuple(ts.shape)}")
    return Trajectory(ts, poses)


def write_kitti(path: PathLike, poses: Trajectory | torch.Tensor | Any) -> Path:
    """Write poses as a KITTI file (12 numbers per line, 17 significant digits; atomic write).

    Args:
        path: destination file (parent folders are created).
        poses: a :class:`Trajectory` or ``(N, 4, 4)`` poses (timestamps are not stored).

    Returns:
        The path written.
    """
    P = poses.poses if isinstance(poses, Trajectory) else as_float64(poses, "poses")
    check_se3(P, "poses")
    P = P.cpu()
    lines = [" ".join(f"{v:.17g}" for v in P[k, :3, :].reshape(-1).tolist()) for k in range(P.shape[0])]
    return write_text_atomic(path, "\n".join(lines) + ("\n" if lines else ""))
