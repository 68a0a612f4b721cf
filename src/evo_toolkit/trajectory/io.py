"""Trajectory files: TUM, KITTI (+ times), EuRoC ground-truth CSV; read (with checks) and atomic write.

Everything evo's readers accept loads here, and a little more (blank lines, indented comments, runs of
spaces, a header row without ``#``):

- **TUM** (``timestamp tx ty tz qx qy qz qw`` per line, timestamp in seconds, ``#`` comment lines):
  this module and the EuRoC reader are the only places where a file's quaternion order appears;
  inside the code quaternions are ``(w, x, y, z)`` (kornia, evo). Timestamps become int64 µs,
  rounded half-even from the exact decimal text (no float rounding of large epoch times).
- **KITTI** (12 numbers per line: the first three rows of ``T_world_cam``, row-major): no timestamps,
  so :func:`read_kitti_poses` returns poses, :func:`read_kitti` takes the timestamps and
  :func:`read_kitti_times` reads a KITTI ``times.txt`` (one time in seconds per line).
- **EuRoC** ground truth (``mav0/state_groundtruth_estimate0/data.csv``): comma-separated
  ``timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z`` followed by any number of extra columns
  (velocity, gyro and accelerometer biases: ignored); a ``#timestamp, p_RS_R_x [m], ...`` header.
  Nanoseconds become µs, rounded half-even.

**Repeated and non-increasing timestamps.** Real ground-truth files have them (a logger that writes
one pose twice, clocks that step back, or two ns stamps that fall into one µs). A
:class:`Trajectory` has strictly increasing timestamps, so by default the readers sort the poses by
time (a stable sort: file order is kept among equal stamps) and keep the *first* pose of every
timestamp, each with a :class:`TrajectoryFileWarning` that says how many poses were moved or
dropped and where the first one is. ``strict=True`` raises :class:`DataFormatError` instead. evo
keeps such poses: its nearest-stamp association then matches a repeated reference stamp to the
first or the last copy depending on the side it approaches from, and counts a repeated *estimate*
pose once per copy. With identical copies of a pose in the longer trajectory (the common case) both
give the same metrics; the tests check that against evo.

Every malformed input raises :class:`~evo_toolkit.utils.errors.DataFormatError` whose message starts
with ``<file>:<line>:`` and says what was expected (field count, a number, a finite value, a unit
quaternion within :data:`QUAT_NORM_TOL`, a rigid 3x4 pose, a timestamp inside the int64 µs range).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from decimal import ROUND_HALF_EVEN, Decimal, DecimalException
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix, rotation_matrix_to_quaternion

from evo_toolkit.geometry.se3 import SE3_ATOL, as_float64, check_se3
from evo_toolkit.trajectory.trajectory import Trajectory
from evo_toolkit.utils.errors import DataFormatError
from evo_toolkit.utils.io import PathLike, write_text_atomic

__all__ = [
    "QUAT_NORM_TOL",
    "TRAJECTORY_FORMATS",
    "TrajectoryFile",
    "TrajectoryFileWarning",
    "TrajectoryFormat",
    "detect_trajectory_format",
    "read_euroc",
    "read_kitti",
    "read_kitti_poses",
    "read_kitti_times",
    "read_trajectory",
    "read_tum",
    "write_kitti",
    "write_tum",
]

TrajectoryFormat = Literal["tum", "kitti", "euroc"]
#: The formats :func:`read_trajectory` reads (``"auto"`` detects one of them).
TRAJECTORY_FORMATS: tuple[str, ...] = ("tum", "kitti", "euroc")

#: Largest accepted deviation of a quaternion's norm from 1 (files store ~4-9 digits).
QUAT_NORM_TOL = 1e-3

_TUM_COLUMNS = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
_EUROC_COLUMNS = ("timestamp [ns]", "p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z")
_KITTI_COLUMNS = tuple(f"r{r}{c}" if c < 3 else f"t{r}" for r in range(3) for c in range(4))
_INT64_MAX = 2**63 - 1


class TrajectoryFileWarning(UserWarning):
    """A trajectory file was read with a repair: poses sorted by time or repeated timestamps dropped."""


@dataclass(frozen=True)
class TrajectoryFile:
    """A trajectory read from a file, with what the reader did to it.

    Attributes:
        path: the file.
        format: ``"tum"``, ``"kitti"`` or ``"euroc"``.
        trajectory: the poses (strictly increasing int64 µs timestamps, float64 ``T_world_cam``).
        timed: ``False`` for a KITTI file read without a times file: the timestamps are then the
            frame indices ``0, 1, 2, ...`` (µs units, no meaning as time; associate by index).
        num_rows: data rows in the file.
        out_of_order: rows whose timestamp is smaller than the one before (sorted by time).
        dropped_duplicates: rows dropped because their timestamp (µs) repeats an earlier one.
    """

    path: Path
    format: str
    trajectory: Trajectory
    timed: bool
    num_rows: int
    out_of_order: int = 0
    dropped_duplicates: int = 0


# ------------------------------------------------------------------------------------------ parsing
@dataclass(frozen=True)
class _Row:
    lineno: int
    fields: list[str]


def _open_lines(path: PathLike) -> tuple[Path, list[str]]:
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"trajectory file not found: {p}")
    if not p.is_file():
        raise DataFormatError(f"{p}: not a regular file (expected a text trajectory file)")
    try:
        text = p.read_bytes().decode("utf-8-sig")  # evo skips a UTF-8 byte-order mark too
    except UnicodeDecodeError as e:
        raise DataFormatError(
            f"{p}: byte {e.start} is not UTF-8 text (expected a text trajectory file)"
        ) from e
    except OSError as e:
        raise DataFormatError(f"{p}: cannot be read ({e.strerror or e})") from e
    if "\x00" in text:
        raise DataFormatError(f"{p}: contains NUL bytes (expected a text trajectory file)")
    return p, text.splitlines()


def _split(s: str) -> list[str]:
    if "," in s:
        return [f.strip() for f in s.split(",")]
    return s.split()


def _is_number(f: str) -> bool:
    try:
        float(f)
    except ValueError:
        return False
    return True


def _rows(path: PathLike) -> tuple[Path, list[_Row], str]:
    """Data rows (blank lines, ``#`` lines and a first non-numeric header row skipped) and the header text."""
    p, lines = _open_lines(path)
    rows: list[_Row] = []
    header = ""
    for lineno, line in enumerate(lines, start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            if not rows and not header:
                header = s
            continue
        fields = _split(s)
        if not rows and not any(_is_number(f) for f in fields if f):
            header = s  # a header row without '#': "timestamp,p_x,..." (only before the first data row)
            continue
        rows.append(_Row(lineno, fields))
    return p, rows, header


def _check_count(p: Path, row: _Row, columns: tuple[str, ...], exact: bool, what: str) -> None:
    n = len(row.fields)
    if (n != len(columns)) if exact else (n < len(columns)):
        need = f"{len(columns)}" if exact else f"at least {len(columns)}"
        raise DataFormatError(
            f"{p}:{row.lineno}: expected {need} fields '{' '.join(columns)}' ({what}), got {n}"
        )
    empty = [k for k, f in enumerate(row.fields) if not f]
    if empty:
        k = empty[0]
        name = columns[k] if k < len(columns) else f"column {k + 1}"
        raise DataFormatError(f"{p}:{row.lineno}: field {k + 1} ({name}) is empty (expected a number)")


def _to_us(text: str, p: Path, lineno: int, scale_pow10: int, name: str) -> int:
    """Exact decimal ``text`` times ``10**scale_pow10``, rounded half-even to an int64."""
    try:
        d = Decimal(text)
    except DecimalException as e:
        raise DataFormatError(f"{p}:{lineno}: {name} {text[:40]!r} is not a number") from e
    if not d.is_finite():
        raise DataFormatError(f"{p}:{lineno}: {name} {text[:40]!r} is not finite")
    if d.is_zero():
        return 0
    if d.adjusted() + scale_pow10 > 19:
        raise DataFormatError(
            f"{p}:{lineno}: {name} {text[:40]!r} is out of range (expected |t| < 9.2e18 µs, ~292,000 years)"
        )
    try:
        v = int(d.scaleb(scale_pow10).to_integral_value(rounding=ROUND_HALF_EVEN))
    except DecimalException as e:
        raise DataFormatError(f"{p}:{lineno}: {name} {text[:40]!r} cannot be converted to µs ({e})") from e
    if abs(v) > _INT64_MAX:
        raise DataFormatError(
            f"{p}:{lineno}: {name} {text[:40]!r} is out of range (expected |t| < 9.2e18 µs, ~292,000 years)"
        )
    return v


def _floats(p: Path, row: _Row, start: int, columns: tuple[str, ...]) -> list[float]:
    out = []
    for k in range(start, len(columns)):
        f = row.fields[k]
        try:
            v = float(f)
        except ValueError:
            raise DataFormatError(
                f"{p}:{row.lineno}: field {k + 1} ({columns[k]}) {f[:40]!r} is not a number"
            ) from None
        if not np.isfinite(v):
            raise DataFormatError(
                f"{p}:{row.lineno}: field {k + 1} ({columns[k]}) is {f[:40]!r} (expected a finite number)"
            )
        out.append(v)
    return out


def _order(p: Path, ts: np.ndarray, linenos: np.ndarray, strict: bool) -> tuple[np.ndarray, int, int]:
    """Indices that sort ``ts`` and drop repeats (first kept), the out-of-order and the dropped counts."""
    n = ts.shape[0]
    if n < 2 or bool((ts[1:] > ts[:-1]).all()):
        return np.arange(n), 0, 0
    back = np.nonzero(ts[1:] <= ts[:-1])[0] + 1
    if strict:
        k = int(back[0])
        raise DataFormatError(
            f"{p}:{linenos[k]}: timestamp {int(ts[k])} µs is not after the previous one "
            f"({int(ts[k - 1])} µs, line {linenos[k - 1]}); expected strictly increasing timestamps"
        )
    decreasing = np.nonzero(ts[1:] < ts[:-1])[0] + 1
    order = np.argsort(ts, kind="stable")
    ts_sorted = ts[order]
    dup = np.zeros(n, dtype=bool)
    dup[1:] = ts_sorted[1:] == ts_sorted[:-1]
    if decreasing.size:
        warnings.warn(
            f"{p}: {decreasing.size} pose(s) go back in time (first at line {linenos[decreasing[0]]}); "
            "the poses were sorted by timestamp",
            TrajectoryFileWarning,
            stacklevel=3,
        )
    if dup.any():
        first_dup = int(order[np.nonzero(dup)[0][0]])
        warnings.warn(
            f"{p}: dropped {int(dup.sum())} pose(s) whose timestamp repeats an earlier one at 1 µs "
            f"resolution (first at line {linenos[first_dup]}); the first pose of each timestamp is kept",
            TrajectoryFileWarning,
            stacklevel=3,
        )
    return order[~dup], int(decreasing.size), int(dup.sum())


def _quaternion_poses(
    p: Path, linenos: list[int], xyz: torch.Tensor, q_wxyz: torch.Tensor, cols: str
) -> torch.Tensor:
    norm = torch.linalg.vector_norm(q_wxyz, dim=1)
    bad = (norm - 1.0).abs() > QUAT_NORM_TOL
    if bool(bad.any()):
        k = int(bad.nonzero()[0, 0])
        raise DataFormatError(
            f"{p}:{linenos[k]}: quaternion ({cols}) has norm {float(norm[k]):.6g}, expected a unit "
            f"quaternion (|norm - 1| <= {QUAT_NORM_TOL:g})"
        )
    poses = torch.eye(4, dtype=torch.float64).repeat(xyz.shape[0], 1, 1)
    if xyz.shape[0]:
        poses[:, :3, :3] = quaternion_to_rotation_matrix(q_wxyz / norm[:, None])
        poses[:, :3, 3] = xyz
    return poses


def _read_timed(path: PathLike, fmt: Literal["tum", "euroc"], strict: bool) -> TrajectoryFile:
    p, rows, _ = _rows(path)
    columns = _TUM_COLUMNS if fmt == "tum" else _EUROC_COLUMNS
    label = "TUM" if fmt == "tum" else "EuRoC ground truth"
    if not rows:
        raise DataFormatError(f"{p}: no data rows (expected {label} rows '{' '.join(columns)}')")
    n_first = len(rows[0].fields)
    ts, vals, linenos = [], [], []
    for row in rows:
        _check_count(p, row, columns, exact=fmt == "tum", what=label)
        if fmt == "euroc" and len(row.fields) != n_first:
            raise DataFormatError(
                f"{p}:{row.lineno}: {len(row.fields)} fields, but the first data row (line "
                f"{rows[0].lineno}) has {n_first} (expected the same columns in every row: truncated?)"
            )
        scale = 6 if fmt == "tum" else -3
        ts.append(
            _to_us(row.fields[0], p, row.lineno, scale, "timestamp" if fmt == "tum" else "timestamp [ns]")
        )
        vals.append(_floats(p, row, 1, columns))
        linenos.append(row.lineno)
    arr = torch.tensor(vals, dtype=torch.float64)
    if fmt == "tum":
        q = torch.cat((arr[:, 6:7], arr[:, 3:6]), dim=1)
        poses = _quaternion_poses(p, linenos, arr[:, :3], q, "qx qy qz qw")
    else:
        poses = _quaternion_poses(p, linenos, arr[:, :3], arr[:, 3:7], "q_w q_x q_y q_z")
    ts_np = np.asarray(ts, dtype=np.int64)
    keep, back, dropped = _order(p, ts_np, np.asarray(linenos), strict)
    traj = Trajectory(torch.from_numpy(ts_np[keep].copy()), poses[torch.from_numpy(keep)])
    return TrajectoryFile(p, fmt, traj, True, len(rows), back, dropped)


# ------------------------------------------------------------------------------------------- readers
def read_tum(path: PathLike, strict: bool = False) -> Trajectory:
    r"""Read a TUM RGB-D trajectory file.

    Each data row is ``timestamp tx ty tz qx qy qz qw`` (seconds, metres, quaternion with the real part
    last), separated by spaces (any number) or commas; blank lines and ``#`` lines are skipped.
    Quaternions are normalised after checking that their norm is within :data:`QUAT_NORM_TOL` of 1.
    Repeated or decreasing timestamps: see the module docstring.

    Args:
        path: the file.
        strict: raise on timestamps that are not strictly increasing instead of sorting and dropping
            repeats (with a :class:`TrajectoryFileWarning`).

    Returns:
        A :class:`Trajectory` (CPU, float64 poses ``T_world_cam``, int64 µs timestamps).

    Raises:
        FileNotFoundError: if the file does not exist.
        DataFormatError: naming the file and line for: a field count other than 8, a non-numeric or
            non-finite value, a quaternion that is not unit length, a timestamp outside the int64 µs
            range, non-increasing timestamps (``strict``), non-UTF-8 content or no data rows at all.

    Example:
        >>> import tempfile, os
        >>> f = os.path.join(tempfile.mkdtemp(), "t.txt")
        >>> _ = open(f, "w").write("# t x y z qx qy qz qw\n1.5 1 2 3 0 0 0 1\n")
        >>> read_tum(f).timestamps_us.tolist()
        [1500000]
    """
    return _read_timed(path, "tum", strict).trajectory


def read_euroc(path: PathLike, strict: bool = False) -> Trajectory:
    """Read a EuRoC MAV ground-truth CSV (``state_groundtruth_estimate0/data.csv``).

    Rows are ``timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z, ...`` (metres, quaternion with the
    real part *first*); extra columns (velocity, biases) are ignored but every row must have as many as
    the first one (a shorter row is a truncated file). The ``#timestamp, ...`` header (or one without
    ``#``) is skipped. Timestamps: ns to µs, rounded half-even. Repeats: see the module docstring.

    Args:
        path: the file.
        strict: raise on timestamps that are not strictly increasing (see :func:`read_tum`).

    Returns:
        A :class:`Trajectory` (CPU, float64, int64 µs).

    Raises:
        FileNotFoundError: if the file does not exist.
        DataFormatError: as :func:`read_tum`, with "at least 8 fields" and a constant column count.
    """
    return _read_timed(path, "euroc", strict).trajectory


def read_kitti_poses(path: PathLike) -> torch.Tensor:
    """Read a KITTI odometry pose file: 12 numbers per line, the top 3x4 of ``T_world_cam``, row-major.

    Args:
        path: the file (``#`` lines and blank lines are skipped).

    Returns:
        ``(N, 4, 4)`` float64 poses (CPU).

    Raises:
        FileNotFoundError: if the file does not exist.
        DataFormatError: naming the file and line for a field count other than 12, a non-numeric or
            non-finite value, a rotation that is not orthonormal within the SE(3) tolerance
            (``SE3_ATOL`` = 1e-4), or an empty file.
    """
    p, rows, _ = _rows(path)
    if not rows:
        raise DataFormatError(f"{p}: no data rows (expected 12 numbers per row: a 3x4 pose, row-major)")
    vals = []
    for row in rows:
        _check_count(p, row, _KITTI_COLUMNS, exact=True, what="KITTI 3x4 pose, row-major")
        vals.append(_floats(p, row, 0, _KITTI_COLUMNS))
    poses = torch.eye(4, dtype=torch.float64).repeat(len(vals), 1, 1)
    poses[:, :3, :] = torch.tensor(vals, dtype=torch.float64).reshape(-1, 3, 4)
    try:
        check_se3(poses, "pose", SE3_ATOL)
    except ValueError as e:
        k = int(str(e).split("[", 1)[1].split("]", 1)[0])
        raise DataFormatError(f"{p}:{rows[k].lineno}: {e} (expected a rigid 3x4 pose [R | t])") from e
    return poses


def _read_times(path: PathLike) -> tuple[torch.Tensor, np.ndarray]:
    p, rows, _ = _rows(path)
    if not rows:
        raise DataFormatError(f"{p}: no data rows (expected one time in seconds per line)")
    ts = []
    for row in rows:
        if len(row.fields) != 1:
            raise DataFormatError(
                f"{p}:{row.lineno}: expected 1 field (a time in seconds), got {len(row.fields)}"
            )
        ts.append(_to_us(row.fields[0], p, row.lineno, 6, "time"))
    return torch.tensor(ts, dtype=torch.int64), np.asarray([r.lineno for r in rows])


def read_kitti_times(path: PathLike) -> torch.Tensor:
    """Read a KITTI ``times.txt``: one time in seconds per line (``0.000000e+00``), to int64 µs.

    Returns:
        ``(N,)`` int64 µs timestamps in file order (not checked for order here; see :func:`read_kitti`).

    Raises:
        FileNotFoundError: if the file does not exist.
        DataFormatError: naming the file and line for a row with more than one field, a non-numeric or
            out-of-range time, or an empty file.
    """
    return _read_times(path)[0]


def _read_kitti_file(
    path: PathLike, times: PathLike | torch.Tensor | Any | None, strict: bool
) -> TrajectoryFile:
    poses = read_kitti_poses(path)
    p = Path(path)
    n = poses.shape[0]
    if times is None:
        return TrajectoryFile(p, "kitti", Trajectory(torch.arange(n, dtype=torch.int64), poses), False, n)
    if isinstance(times, (str, os.PathLike)):
        ts, linenos = _read_times(times)
        where = Path(times)
    else:
        ts = torch.as_tensor(times)
        where = Path("timestamps_us")
        linenos = np.arange(n) + 1
    if ts.ndim != 1 or ts.shape[0] != n:
        raise DataFormatError(
            f"{p}: {n} poses but {where} has {tuple(ts.shape)} timestamps (expected ({n},))"
        )
    if ts.is_floating_point() or ts.is_complex() or ts.dtype == torch.bool:
        raise DataFormatError(f"{p}: timestamps_us must be integer microseconds, got {ts.dtype}")
    ts_np = ts.cpu().numpy().astype(np.int64)
    keep, back, dropped = _order(where, ts_np, linenos, strict)
    traj = Trajectory(torch.from_numpy(ts_np[keep].copy()), poses[torch.from_numpy(keep)])
    return TrajectoryFile(p, "kitti", traj, True, n, back, dropped)


def read_kitti(
    path: PathLike, timestamps_us: PathLike | torch.Tensor | Any, strict: bool = False
) -> Trajectory:
    """Read a KITTI pose file into a :class:`Trajectory` with the given timestamps.

    KITTI files carry no time; pass the dataset's own timestamps (never invented ones): an ``(N,)``
    int64 µs array or the path of a KITTI ``times.txt``. Times that are not strictly increasing are
    handled as in :func:`read_tum`.

    Raises:
        DataFormatError: as :func:`read_kitti_poses` / :func:`read_kitti_times`, or when the number of
            timestamps differs from the number of poses.
    """
    return _read_kitti_file(path, timestamps_us, strict).trajectory


def detect_trajectory_format(path: PathLike) -> str:
    """Guess the format of a trajectory file from its first data row (and header).

    12 fields: KITTI; 8 space-separated fields: TUM; comma-separated with a ``p_RS_R``/``q_RS``/``[ns]``
    header, 9 or more fields, or 8 fields whose first is an integer (ns): EuRoC; 8 comma-separated
    fields with a decimal first field: TUM.

    Raises:
        FileNotFoundError: if the file does not exist.
        DataFormatError: if the file has no data rows or no format fits.
    """
    p, lines = _open_lines(path)
    header, first = "", None
    for line in lines:
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            header = header or s
            continue
        if first is None and not header and not any(_is_number(f) for f in _split(s) if f):
            header = s  # header row without '#'
            continue
        first = s
        break
    if first is None:
        raise DataFormatError(f"{p}: no data rows (cannot detect the trajectory format)")
    fields = _split(first)
    n = len(fields)
    comma = "," in first
    h = header.lower()
    if n == 12:
        return "kitti"
    if comma and ("p_rs_r" in h or "q_rs" in h or "[ns]" in h or n > 8):
        return "euroc"
    if n == 8:
        if comma and fields[0].lstrip("+-").isdigit():
            return "euroc"
        return "tum"
    raise DataFormatError(
        f"{p}: cannot detect the trajectory format from the first data row ({n} fields): expected 8 "
        "(TUM 'timestamp tx ty tz qx qy qz qw'), 12 (KITTI 3x4 pose) or >= 8 comma-separated (EuRoC "
        "'timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z, ...'); pass the format explicitly"
    )


def read_trajectory(
    path: PathLike,
    fmt: str = "auto",
    times: PathLike | torch.Tensor | Any | None = None,
    strict: bool = False,
) -> TrajectoryFile:
    """Read a trajectory file of any supported format (TUM, KITTI, EuRoC; ``"auto"`` detects it).

    Args:
        path: the file.
        fmt: ``"auto"``, ``"tum"``, ``"kitti"`` or ``"euroc"``.
        times: KITTI only: a ``times.txt`` path or ``(N,)`` int64 µs; without it the KITTI poses get
            their frame indices as timestamps and ``timed=False``.
        strict: raise on timestamps that are not strictly increasing (see :func:`read_tum`).

    Returns:
        A :class:`TrajectoryFile` (the trajectory, its format and what the reader repaired).

    Raises:
        FileNotFoundError: if a file does not exist.
        DataFormatError: for malformed content (see the format readers), an unknown ``fmt``, or
            ``times`` given for a format that has its own timestamps.
    """
    if fmt == "auto":
        fmt = detect_trajectory_format(path)
    if fmt not in TRAJECTORY_FORMATS:
        raise DataFormatError(
            f"{path}: unknown trajectory format {fmt!r}, expected one of {TRAJECTORY_FORMATS}"
        )
    if fmt == "kitti":
        return _read_kitti_file(path, times, strict)
    if times is not None:
        raise DataFormatError(f"{path}: a times file is only used with KITTI poses, this is a {fmt} file")
    return _read_timed(path, fmt, strict)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------- writers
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
