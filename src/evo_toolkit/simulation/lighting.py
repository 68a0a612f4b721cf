"""Lighting presets: exposure gain, light and window brightness over time, and low-light sensor noise.

The renderer forms ``image = clip(gain * radiance + offset, 0, 1)`` with
``radiance = albedo * (ambient + diffuse * lambert * falloff) + window_radiance * in_window``
(see :mod:`evo_toolkit.simulation.render`). A :class:`Lighting` object gives the
:class:`LightingState` at any timestamp; everything is a deterministic function of
``(preset, seed, t_us)``, so rendering the same timestamp twice gives the same image and renders at
1 kHz are temporally coherent.

Presets (image means measured on 8 seeded ``room`` scenes at 64x48, looking at the window wall;
``tests/simulation/test_lighting.py`` checks these ranges):

========== ============================================================== =========================
preset     model                                                          image mean
========== ============================================================== =========================
bright     gain 1, ambient 0.40, diffuse 0.80, window 0.35                0.15 - 0.50
dim        bright x 0.25                                                  0.04 - 0.125
low_light  bright x 0.05 + temporally correlated sensor noise            0.007 - 0.025
           (std ``sqrt(0.002^2 + 4e-4 * I)``, correlation time 5 ms)
flicker    bright x (1 + 0.3 sin(2 pi f t + phi)), f in [5, 30) Hz,       as bright, times the
           and one sudden switch to x [0.35, 0.6) at a seeded time in     gain factor
           [0.3, 0.7) of the duration (or in [1, 5) s if none is given)
hdr        room x 0.12, window radiance 8 (saturates to ~1), diffuse      over 60 % of pixels
           0.9 with a 2 m falloff: p99.5 / p5 of the image above 30       below 0.12, window ~ 1
           when the window is in view
========== ============================================================== =========================

Sensor noise (``low_light``) is part of the *image* here, as a slow (5 ms correlation) per-pixel
noise field: a 1 kHz render sequence does not flicker independently every millisecond, so the number
of noise events does not depend on the render rate. Event-camera noise (shot noise in the
photoreceptor, leak events) belongs to the event simulator, not here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch

from evo_toolkit.simulation.textures import hash_uniform
from evo_toolkit.utils.seeding import make_generator

__all__ = ["LIGHTING_PRESETS", "Lighting", "LightingPreset", "LightingState", "apply_sensor_noise"]

LightingPreset = Literal["bright", "dim", "low_light", "flicker", "hdr"]
LIGHTING_PRESETS: tuple[str, ...] = ("bright", "dim", "low_light", "flicker", "hdr")


@dataclass(frozen=True)
class LightingState:
    """Lighting at one timestamp.

    Args:
        t_us: timestamp, µs.
        gain: exposure gain applied to the radiance.
        offset: added after the gain (black level), image units.
        ambient: ambient term (multiplies albedo).
        diffuse: point-light Lambert term strength (multiplies albedo).
        light_falloff_m: distance at which the point light falls to half (``1 / (1 + (d / d0)^2)``).
        window_radiance: radiance of the scene's window rectangle (0 = no emission).
        read_noise: std of the additive noise, image units (0 = no noise).
        shot_noise: signal-dependent variance coefficient (variance = read^2 + shot * I).
        noise_tau_us: correlation time of the noise field, µs.
        noise_seed: seed of the noise field.
    """

    t_us: int
    gain: float = 1.0
    offset: float = 0.0
    ambient: float = 0.40
    diffuse: float = 0.80
    light_falloff_m: float = 3.0
    window_radiance: float = 0.35
    read_noise: float = 0.0
    shot_noise: float = 0.0
    noise_tau_us: int = 5000
    noise_seed: int = 0

    @property
    def has_noise(self) -> bool:
        """Whether :func:`apply_sensor_noise` changes the image."""
        return self.read_noise > 0 or self.shot_noise > 0


class Lighting:
    """A lighting preset as a function of time.

    Args:
        preset: ``"bright"``, ``"dim"``, ``"low_light"``, ``"flicker"`` or ``"hdr"`` (module docstring).
        seed: seed of the random parameters (flicker frequency/phase/switch time, noise field).
        duration_s: sequence duration, used to place the flicker switch; ``None`` puts it in [1, 5) s.
    """

    def __init__(
        self, preset: LightingPreset = "bright", seed: int = 0, duration_s: float | None = None
    ) -> None:
        if preset not in LIGHTING_PRESETS:
            raise ValueError(f"Lighting: preset must be one of {LIGHTING_PRESETS}, got {preset!r}")
        if duration_s is not None and not duration_s > 0:
            raise ValueError(f"Lighting: duration_s must be positive, got {duration_s}")
        self.preset = preset
        self.seed = int(seed)
        self.duration_s = duration_s
        g = make_generator(self.seed * 2 + 1)
        r = torch.rand(5, generator=g, dtype=torch.float64).tolist()
        self.flicker_hz = 5.0 + 25.0 * r[0]
        self.flicker_phase = 2.0 * math.pi * r[1]
        self.flicker_amplitude = 0.3
        if duration_s is None:
            self.switch_us = int(round((1.0 + 4.0 * r[2]) * 1e6))
        else:
            self.switch_us = int(round((0.3 + 0.4 * r[2]) * duration_s * 1e6))
        self.switch_factor = 0.35 + 0.25 * r[3]
        self.noise_seed = int(r[4] * 2**30)

    def gain_factor(self, t_us: int) -> float:
        """Multiplicative gain of the preset relative to ``bright`` at ``t_us``."""
        if self.preset == "bright":
            return 1.0
        if self.preset == "dim":
            return 0.25
        if self.preset == "low_light":
            return 0.05
        if self.preset == "hdr":
            return 0.12
        t = t_us * 1e-6
        f = 1.0 + self.flicker_amplitude * math.sin(2.0 * math.pi * self.flicker_hz * t + self.flicker_phase)
        if t_us >= self.switch_us:
            f *= self.switch_factor
        return f

    def at(self, t_us: int) -> LightingState:
        """The :class:`LightingState` at ``t_us`` (integer µs)."""
        t_us = int(t_us)
        gain = self.gain_factor(t_us)
        if self.preset == "low_light":
            return LightingState(
                t_us,
                gain=gain,
                read_noise=0.002,
                shot_noise=4e-4,
                noise_tau_us=5000,
                noise_seed=self.noise_seed,
            )
        if self.preset == "hdr":
            # interior dark, the window (radiance 8 x gain 0.12 ~ 0.96) near saturation
            return LightingState(t_us, gain=gain, window_radiance=8.0, diffuse=0.9, light_falloff_m=2.0)
        return LightingState(t_us, gain=gain)

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly description (for ``meta.json``)."""
        return {
            "preset": self.preset,
            "seed": self.seed,
            "flicker_hz": self.flicker_hz,
            "flicker_amplitude": self.flicker_amplitude,
            "switch_us": self.switch_us,
            "switch_factor": self.switch_factor,
        }


def _gauss_field(pixel: torch.Tensor, k: torch.Tensor | int, seed: int) -> torch.Tensor:
    """Standard normal values, a deterministic function of (pixel index, lattice time k, seed)."""
    u1 = hash_uniform(pixel, k, seed, 1).clamp_min(1e-7)
    u2 = hash_uniform(pixel, k, seed, 2)
    return torch.sqrt(-2.0 * torch.log(u1)) * torch.cos(2.0 * math.pi * u2)


def apply_sensor_noise(image: torch.Tensor, state: LightingState) -> torch.Tensor:
    """Add the temporally correlated low-light noise of ``state`` to ``image``.

    The noise at pixel ``i`` and time ``t`` interpolates (smoothstep, variance-preserving) between
    i.i.d. normals drawn at the lattice times ``k * tau``: ``n = ((1 - w) n_k + w n_{k+1}) /
    sqrt((1 - w)^2 + w^2)``. Its std is ``sqrt(read^2 + shot * I)``. The result is clipped to [0, 1].

    Args:
        image: ``(H, W)`` clean image in [0, 1].
        state: the lighting state (``t_us``, noise parameters).

    Returns:
        ``(H, W)`` noisy image (the input if ``state`` has no noise).
    """
    if not state.has_noise:
        return image
    h, w = image.shape[-2:]
    pix = torch.arange(h * w, device=image.device, dtype=torch.int64).reshape(h, w)
    tau = max(int(state.noise_tau_us), 1)
    k = state.t_us // tau
    s = (state.t_us - k * tau) / tau
    wgt = s * s * (3.0 - 2.0 * s)
    n0 = _gauss_field(pix, k, state.noise_seed)
    n1 = _gauss_field(pix, k + 1, state.noise_seed)
    n = ((1.0 - wgt) * n0 + wgt * n1) / math.sqrt((1.0 - wgt) ** 2 + wgt**2)
    std = torch.sqrt(state.read_noise**2 + state.shot_noise * image.clamp_min(0.0))
    return (image + std * n.to(image.dtype)).clamp(0.0, 1.0)
