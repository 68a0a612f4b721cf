"""Random test trajectories (numpy, float64) shared by the trajectory and metric tests."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from evo_toolkit.trajectory import Trajectory


def random_rotation(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    return Rotation.random(n, random_state=rng).as_matrix()


def random_poses(rng: np.random.Generator, n: int, step_m: float = 0.1, rot_deg: float = 3.0) -> np.ndarray:
    """A smooth-ish random walk: random small rotations and forward steps, (n, 4, 4) float64."""
    poses = np.zeros((n, 4, 4))
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    for k in range(n):
        poses[k] = T
        step = np.eye(4)
        step[:3, :3] = Rotation.from_rotvec(np.deg2rad(rot_deg) * rng.normal(size=3)).as_matrix()
        step[:3, 3] = step_m * (np.array([0.0, 0.0, 1.0]) + 0.5 * rng.normal(size=3))
        T = T @ step
    return poses


def noisy_copy(rng: np.random.Generator, poses: np.ndarray, sigma_t: float = 0.05, sigma_r_deg: float = 1.0):
    out = poses.copy()
    n = len(poses)
    out[:, :3, 3] += sigma_t * rng.normal(size=(n, 3))
    dR = Rotation.from_rotvec(np.deg2rad(sigma_r_deg) * rng.normal(size=(n, 3))).as_matrix()
    out[:, :3, :3] = out[:, :3, :3] @ dR
    return out


def sim3_copy(rng: np.random.Generator, poses: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Poses moved by a random rigid transform with positions scaled by ``scale``; returns (poses, T)."""
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = rng.normal(size=3) * 5
    out = poses.copy()
    out[:, :3, 3] *= scale
    return T @ out, T


def make_traj(poses: np.ndarray, t0_us: int = 1_000_000, dt_us: int = 50_000) -> Trajectory:
    return Trajectory(t0_us + dt_us * np.arange(len(poses), dtype=np.int64), poses)
