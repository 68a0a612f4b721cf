"""The :class:`Trajectory` container: integer-microsecond timestamps and camera-to-world poses."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from evo_toolkit.geometry.se3 import SE3_ATOL, as_float64, check_se3
from evo_toolkit.utils.checks import check_shape, checks_enabled
from evo_toolkit.utils.errors import ShapeError

__all__ = ["Trajectory"]


def _as_timestamps(x: Any) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        t = x.detach()
    else:
        arr = np.asarray(x)
        if arr.dtype == object:
            raise TypeError("timestamps_us: expected an integer array, got objects")
        t = torch.from_numpy(arr.copy()) if arr.size else torch.zeros(arr.shape, dtype=torch.int64)
    if t.is_floating_point() or t.is_complex() or t.dtype == torch.bool:
        raise TypeError(
            f"timestamps_us: expected integer microseconds, got dtype {t.dtype} "
            "(convert seconds with round(t_s * 1e6) first)"
        )
    return t.to(torch.int64)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A camera trajectory: ``N`` timestamped poses ``T_world_cam``.

    An immutable struct of two tensors. Every method returns a new object; nothing is modified in
    place (unlike evo's ``PosePath3D.align/transform/scale``). Poses are camera-to-world in our camera
    convention (x right, y down, z forward) and are stored in float64, the timestamps as int64 µs on the
    same device.

    Args:
        timestamps_us: ``(N,)`` integer timestamps in microseconds, strictly increasing.
        poses: ``(N, 4, 4)`` rigid transforms ``T_world_cam`` (float64 after construction); tensors,
            numpy arrays or nested sequences are accepted.

    Raises:
        ShapeError: if the shapes are not ``(N,)`` and ``(N, 4, 4)`` with one ``N``.
        TypeError: if the timestamps are not integers.
        ValueError: if the timestamps are not strictly increasing or a pose is not SE(3) within
            :data:`SE3_ATOL` (the message names the first offending index).

    Example:
        >>> traj = Trajectory(torch.arange(3) * 50_000, torch.eye(4).repeat(3, 1, 1))
        >>> len(traj), traj.poses.dtype
        (3, torch.float64)
    """

    timestamps_us: torch.Tensor
    poses: torch.Tensor

    def __post_init__(self) -> None:
        poses = as_float64(self.poses, "poses")
        ts = _as_timestamps(self.timestamps_us).to(poses.device)
        check_shape(ts, "N", "timestamps_us")
        check_shape(poses, "N 4 4", "poses")
        if ts.shape[0] != poses.shape[0]:
            raise ShapeError(
                f"timestamps_us has {ts.shape[0]} entries but poses has {poses.shape[0]} "
                "(one pose per timestamp)"
            )
        if checks_enabled() and ts.numel() > 1:
            d = ts[1:] - ts[:-1]
            if bool((d <= 0).any()):
                i = int((d <= 0).nonzero()[0, 0])
                raise ValueError(
                    f"timestamps_us must be strictly increasing: timestamps_us[{i}]={int(ts[i])} "
                    f"then timestamps_us[{i + 1}]={int(ts[i + 1])}"
                )
        check_se3(poses, "poses", SE3_ATOL)
        object.__setattr__(self, "timestamps_us", ts)
        object.__setattr__(self, "poses", poses)

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return int(self.timestamps_us.shape[0])

    def __getitem__(self, index: int | slice | torch.Tensor | np.ndarray | list[int]) -> Trajectory:
        """Select poses; always returns a :class:`Trajectory` (an int gives one of length 1).

        Index arrays must keep the timestamps increasing (sorted, no repeats); boolean masks work.
        """
        if isinstance(index, int):
            n = len(self)
            if not -n <= index < n:
                raise IndexError(f"trajectory index {index} out of range for length {n}")
            index = slice(index % n, index % n + 1)
        elif isinstance(index, (np.ndarray, list)):
            index = torch.as_tensor(np.asarray(index))
        if isinstance(index, torch.Tensor):
            index = index.to(self.timestamps_us.device)
        return Trajectory(self.timestamps_us[index], self.poses[index])

    @property
    def positions(self) -> torch.Tensor:
        """``(N, 3)`` camera centres in the world frame, metres."""
        return self.poses[:, :3, 3]

    @property
    def rotations(self) -> torch.Tensor:
        """``(N, 3, 3)`` rotations ``R_world_cam``."""
        return self.poses[:, :3, :3]

    @property
    def device(self) -> torch.device:
        """The device both tensors live on."""
        return self.poses.device

    @property
    def duration_us(self) -> int:
        """Last minus first timestamp, µs (0 for fewer than two poses)."""
        return int(self.timestamps_us[-1] - self.timestamps_us[0]) if len(self) > 1 else 0

    def path_length_m(self) -> float:
        """Total travelled distance ``sum_i |p_{i+1} - p_i|`` in metres (0 for fewer than two poses)."""
        if len(self) < 2:
            return 0.0
        p = self.positions
        return float(torch.linalg.vector_norm(p[1:] - p[:-1], dim=-1).sum())

    # ----------------------------------------------------------- transforms
    def transform(self, T: torch.Tensor | np.ndarray, right: bool = False) -> Trajectory:
        """Return a new trajectory with every pose multiplied by the rigid transform ``T``.

        Args:
            T: ``(4, 4)`` SE(3) transform. ``T @ pose`` (change of world frame) by default.
            right: multiply on the right instead, ``pose @ T`` (change of body frame).

        Raises:
            ShapeError: if ``T`` is not ``(4, 4)``.
            ValueError: if ``T`` is not SE(3).
        """
        Tm = as_float64(T, "T").to(self.device)
        check_shape(Tm, "4 4", "T")
        check_se3(Tm, "T")
        poses = self.poses @ Tm if right else Tm @ self.poses
        return Trajectory(self.timestamps_us, poses)

    def scale(self, s: float) -> Trajectory:
        """Return a new trajectory with every position multiplied by ``s`` (rotations unchanged).

        Raises:
            ValueError: if ``s`` is not a finite positive number.
        """
        s = float(s)
        if not np.isfinite(s) or s <= 0:
            raise ValueError(f"scale must be a finite positive number, got {s}")
        poses = self.poses.clone()
        poses[:, :3, 3] *= s
        return Trajectory(self.timestamps_us, poses)

    def to(self, device: torch.device | str) -> Trajectory:
        """Return a copy on ``device`` (float64 is kept)."""
        return Trajectory(self.timestamps_us.to(device), self.poses.to(device))

    def to_numpy(self) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(timestamps_us (N,) int64, poses (N, 4, 4) float64)`` numpy copies on the host."""
        return self.timestamps_us.cpu().numpy().copy(), self.poses.cpu().numpy().copy()

    def __repr__(self) -> str:
        n = len(self)
        if n == 0:
            return "Trajectory(N=0)"
        return (
            f"Trajectory(N={n}, t=[{int(self.timestamps_us[0])}, {int(self.timestamps_us[-1])}] us, "
            f"path_length={self.path_length_m():.3f} m, device={self.device})"
        )
