"""Random smooth 6-DoF camera trajectories in continuous time (sums of sinusoids).

Position and orientation are sums of ``K`` sinusoids per axis with seeded amplitudes, frequencies
and phases, in the spirit of TartanAir-v2's random motion patterns (translation and rotation on all
axes, smooth, no stops):

* ``p(t) = center + sum_k a_k * sin(2 pi f_k t + phi_k)`` per world axis. Since ``|p - center| <=
  sum_k |a_k|`` and the amplitudes of an axis sum to at most the half extent of the free-space box,
  the camera **never leaves the box** (the scene keeps the box ``clearance_m`` away from every wall
  and object).
* ``R(t) = R_base @ exp(phi(t))`` with ``phi(t)`` the same kind of sum in the body frame: yaw (about
  the camera y axis, which points down) up to +-100 deg, pitch (x) up to +-30 deg, roll (z) up to
  +-20 deg around a level, randomly headed ``R_base``.
* Frequencies are scaled so that the RMS linear speed (analytically) and the RMS angular speed
  ``|omega| = |J_r(phi) d phi/dt|`` (measured on 4096 seeded random times) equal the speed preset.

Speed presets (RMS over time): ``slow`` 0.5 m/s and 30 deg/s, ``fast`` 1.5 m/s and 90 deg/s,
``aggressive`` 3.0 m/s and 200 deg/s. Times are integer µs; the maths is float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from kornia.geometry.liegroup import So3

from evo_toolkit.geometry.se3 import pose_from_rotation_translation, so3_exp
from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.seeding import make_generator

__all__ = ["SPEED_PRESETS", "SinusoidTrajectory", "SpeedPreset", "random_trajectory"]

SpeedPreset = Literal["slow", "fast", "aggressive"]
#: preset -> (RMS linear speed m/s, RMS angular speed deg/s)
SPEED_PRESETS: dict[str, tuple[float, float]] = {
    "slow": (0.5, 30.0),
    "fast": (1.5, 90.0),
    "aggressive": (3.0, 200.0),
}
_ROT_LIMITS_DEG = (30.0, 100.0, 20.0)  # pitch (x), yaw (y, down), roll (z)
_Part = Literal["translation", "rotation"]


def _as_seconds(t_us: torch.Tensor | int | float | list[int]) -> tuple[torch.Tensor, bool]:
    t = torch.as_tensor(t_us)
    scalar = t.dim() == 0
    return t.reshape(-1).to(torch.float64) * 1e-6, scalar


@dataclass(frozen=True)
class SinusoidTrajectory:
    """A continuous-time 6-DoF trajectory (see the module docstring).

    Args:
        center: ``(3,)`` world position around which the camera moves, metres.
        amp: ``(3, K)`` translation amplitudes, metres.
        freq: ``(3, K)`` translation frequencies, Hz.
        phase: ``(3, K)`` translation phases, radians.
        rot_base: ``(3, 3)`` base orientation (world from camera).
        rot_amp: ``(3, K)`` rotation-vector amplitudes (body axes x, y, z), radians.
        rot_freq: ``(3, K)`` Hz.
        rot_phase: ``(3, K)`` radians.
    """

    center: torch.Tensor
    amp: torch.Tensor
    freq: torch.Tensor
    phase: torch.Tensor
    rot_base: torch.Tensor
    rot_amp: torch.Tensor
    rot_freq: torch.Tensor
    rot_phase: torch.Tensor

    def _series(self, t: torch.Tensor, part: _Part, order: int) -> torch.Tensor:
        """``order``-th time derivative of the ``part`` sinusoid sum at ``t`` ``(T,)`` seconds: ``(T, 3)``.

        ``"translation"`` is ``p(t) - center`` (world axes); ``"rotation"`` is the body rotation vector
        ``phi(t)``.
        """
        if part == "translation":
            a, f, ph = self.amp, self.freq, self.phase
        else:
            a, f, ph = self.rot_amp, self.rot_freq, self.rot_phase
        w = 2.0 * math.pi * f  # (3, K)
        arg = w[None] * t[:, None, None] + ph[None]  # (T, 3, K)
        if order == 0:
            val = torch.sin(arg)
        elif order == 1:
            val = w[None] * torch.cos(arg)
        else:
            val = -(w[None] ** 2) * torch.sin(arg)
        return (a[None] * val).sum(-1)  # (T, 3)

    def _series_at(self, t_us: torch.Tensor | int, part: _Part, order: int) -> torch.Tensor:
        """:meth:`_series` at times in µs: ``(3,)`` for a scalar time, else ``(T, 3)``."""
        t, scalar = _as_seconds(t_us)
        s = self._series(t, part, order)
        return s[0] if scalar else s

    def position(self, t_us: torch.Tensor | int) -> torch.Tensor:
        """Camera centre in the world, ``(3,)`` for a scalar time or ``(T, 3)``, metres."""
        return self.center + self._series_at(t_us, "translation", 0)

    def velocity(self, t_us: torch.Tensor | int) -> torch.Tensor:
        """Linear velocity of the camera centre in the world frame, m/s (``(3,)`` or ``(T, 3)``)."""
        return self._series_at(t_us, "translation", 1)

    def acceleration(self, t_us: torch.Tensor | int) -> torch.Tensor:
        """Linear acceleration in the world frame, m/s^2."""
        return self._series_at(t_us, "translation", 2)

    def rotvec(self, t_us: torch.Tensor | int) -> torch.Tensor:
        """Body-frame rotation vector ``phi(t)`` (radians), with ``R = R_base exp(phi)``."""
        return self._series_at(t_us, "rotation", 0)

    def rotation(self, t_us: torch.Tensor | int) -> torch.Tensor:
        """World-from-camera rotation, ``(3, 3)`` or ``(T, 3, 3)``."""
        t, scalar = _as_seconds(t_us)
        phi = self._series(t, "rotation", 0)
        R = self.rot_base[None] @ so3_exp(phi)
        return R[0] if scalar else R

    def angular_velocity(self, t_us: torch.Tensor | int) -> torch.Tensor:
        """Body-frame angular velocity ``omega`` with ``R^T dR/dt = [omega]_x``, rad/s.

        ``omega = J_r(phi) d phi / dt`` with kornia's SO(3) right Jacobian.
        """
        t, scalar = _as_seconds(t_us)
        phi = self._series(t, "rotation", 0)
        dphi = self._series(t, "rotation", 1)
        jr = So3.right_jacobian(phi).detach()
        w = (jr @ dphi[..., None])[..., 0]
        return w[0] if scalar else w

    def pose(self, t_us: torch.Tensor | int) -> torch.Tensor:
        """``T_world_cam`` float64, ``(4, 4)`` for a scalar time or ``(T, 4, 4)`` for ``(T,)`` times (µs)."""
        t, scalar = _as_seconds(t_us)
        p = self.center[None] + self._series(t, "translation", 0)
        phi = self._series(t, "rotation", 0)
        T = pose_from_rotation_translation(self.rot_base[None] @ so3_exp(phi), p)
        return T[0] if scalar else T

    def max_acceleration(self) -> float:
        """Upper bound of ``|acceleration|`` (m/s^2): ``|sum_k a_k w_k^2|`` per axis, combined."""
        per_axis = (self.amp.abs() * (2.0 * math.pi * self.freq) ** 2).sum(-1)
        return float(per_axis.norm())

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly parameters."""
        return {k: getattr(self, k).tolist() for k in self.__dataclass_fields__}


def random_trajectory(
    seed: int,
    free_min: torch.Tensor,
    free_max: torch.Tensor,
    speed: SpeedPreset = "slow",
    num_components: int = 4,
) -> SinusoidTrajectory:
    """Draw a random smooth trajectory inside the box ``[free_min, free_max]``.

    Args:
        seed: seed (same seed -> same trajectory).
        free_min: ``(3,)`` lower corner of the allowed region (world, metres).
        free_max: ``(3,)`` upper corner.
        speed: ``"slow"``, ``"fast"`` or ``"aggressive"`` (see :data:`SPEED_PRESETS`).
        num_components: sinusoids per axis.

    Returns:
        The trajectory.

    Raises:
        ValueError: on an unknown speed preset or an empty box.
    """
    if speed not in SPEED_PRESETS:
        raise ValueError(f"random_trajectory: speed must be one of {tuple(SPEED_PRESETS)}, got {speed!r}")
    if num_components < 1:
        raise ValueError(f"random_trajectory: num_components must be >= 1, got {num_components}")
    check_shape(free_min, "3", "free_min")
    check_shape(free_max, "3", "free_max")
    lo = free_min.to(torch.float64)
    hi = free_max.to(torch.float64)
    if not (hi > lo).all():
        raise ValueError(f"random_trajectory: free_max {hi.tolist()} must exceed free_min {lo.tolist()}")
    v_target, w_target_deg = SPEED_PRESETS[speed]
    g = make_generator(seed)
    k = num_components
    center = (lo + hi) / 2
    half = (hi - lo) / 2

    def weights() -> torch.Tensor:
        w = torch.rand(3, k, generator=g, dtype=torch.float64) + 0.2
        return w / w.sum(-1, keepdim=True)

    def frequencies() -> torch.Tensor:
        # geometrically spread (ratio ~1.45 +- 10 %) so that no two components beat slowly
        ratios = 1.45 ** torch.arange(k, dtype=torch.float64)
        jitter = 0.9 + 0.2 * torch.rand(3, k, generator=g, dtype=torch.float64)
        return 0.3 * ratios[None] * jitter

    amp = weights() * half[:, None] * 0.98
    freq = frequencies()
    phase = torch.rand(3, k, generator=g, dtype=torch.float64) * 2 * math.pi
    v_rms = math.sqrt(float(((2 * math.pi * freq * amp) ** 2).sum() / 2))
    freq = freq * (v_target / v_rms)

    limits = torch.tensor(_ROT_LIMITS_DEG, dtype=torch.float64).deg2rad()
    rot_amp = weights() * limits[:, None]
    rot_freq = frequencies()
    rot_phase = torch.rand(3, k, generator=g, dtype=torch.float64) * 2 * math.pi
    heading = float(torch.rand((), generator=g, dtype=torch.float64)) * 2 * math.pi
    rot_base = so3_exp(torch.tensor([0.0, heading, 0.0], dtype=torch.float64))
    # the RMS of |omega| = |J_r(phi) dphi/dt| scales exactly with a common frequency factor; measure it
    # on 4096 seeded random times over 2000 periods (a quasi-periodic time average) and rescale
    probe = SinusoidTrajectory(center, amp, freq, phase, rot_base, rot_amp, rot_freq, rot_phase)
    t_probe = (torch.rand(4096, generator=g, dtype=torch.float64) * 2000.0 * 1e6).round().to(torch.int64)
    w_rms = float(probe.angular_velocity(t_probe).norm(dim=-1).pow(2).mean().sqrt())
    rot_freq = rot_freq * (math.radians(w_target_deg) / w_rms)
    return SinusoidTrajectory(center, amp, freq, phase, rot_base, rot_amp, rot_freq, rot_phase)
