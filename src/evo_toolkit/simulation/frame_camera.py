"""A frame camera model: exposure-time motion blur, shot and read noise, gain, quantisation, clipping.

Pipeline for one frame at timestamp ``t`` (the **middle** of the exposure):

1. motion blur: the mean of ``exposure_samples`` renders at times evenly spread over
   ``[t - exposure/2, t + exposure/2]`` (:func:`exposure_times_us`, :func:`motion_blur`);
2. photo-electrons ``e = I * full_well_e`` (``I`` in [0, 1] is the irradiance that fills the well
   at 1), shot noise ``Poisson(e)``, read noise ``N(0, read_noise_e^2)`` (:func:`add_sensor_noise`);
3. gain and clipping: ``v = clip(gain * e_noisy / full_well_e, 0, 1)``;
4. quantisation to ``bits`` bits: ``round(v * (2^bits - 1))`` (:func:`quantize`).

Noise is drawn on the CPU from a generator seeded by ``(seed, t_us)`` and moved to the image's
device, so a frame is the same on every run and device.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.seeding import make_generator

__all__ = ["FrameCamera", "add_sensor_noise", "exposure_times_us", "motion_blur", "quantize"]


def exposure_times_us(t_us: int, exposure_us: int, samples: int) -> torch.Tensor:
    """Sub-exposure render times, ``(samples,)`` int64 µs, centred on ``t_us``.

    The samples sit at the centres of ``samples`` equal slices of ``[t - e/2, t + e/2]``; one sample
    (or ``exposure_us == 0``) gives ``[t_us]``.
    """
    if samples < 1:
        raise ValueError(f"exposure_times_us: samples must be >= 1, got {samples}")
    if exposure_us < 0:
        raise ValueError(f"exposure_times_us: exposure_us must be >= 0, got {exposure_us}")
    k = torch.arange(samples, dtype=torch.float64)
    offs = ((k + 0.5) / samples - 0.5) * exposure_us
    return (int(t_us) + torch.round(offs)).to(torch.int64)


def motion_blur(images: torch.Tensor) -> torch.Tensor:
    """Box-filter exposure: the mean of ``(S, H, W)`` sub-exposure renders -> ``(H, W)``."""
    check_shape(images, "S H W", "images")
    return images.mean(0)


def add_sensor_noise(
    image: torch.Tensor,
    full_well_e: float = 4000.0,
    read_noise_e: float = 3.0,
    gain: float = 1.0,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Shot + read noise, gain and clipping.

    Args:
        image: ``(H, W)`` irradiance in [0, 1] (1 fills the well).
        full_well_e: electrons at ``I = 1``.
        read_noise_e: read-noise std in electrons.
        gain: digital gain.
        generator: CPU generator for the noise.

    Returns:
        ``(H, W)`` float in [0, 1], same dtype/device as ``image``. Its variance before clipping is
        ``gain^2 (I / full_well + (read / full_well)^2)``.
    """
    check_shape(image, "H W", "image")
    if full_well_e <= 0 or read_noise_e < 0 or gain <= 0:
        raise ValueError("add_sensor_noise: full_well_e and gain must be positive and read_noise_e >= 0")
    e = image.detach().to("cpu", torch.float64).clamp(0.0, 1.0) * full_well_e
    shot = torch.poisson(e, generator=generator)
    read = torch.randn(e.shape, generator=generator, dtype=torch.float64) * read_noise_e
    v = (gain * (shot + read) / full_well_e).clamp(0.0, 1.0)
    return v.to(device=image.device, dtype=image.dtype)


def quantize(image: torch.Tensor, bits: int = 8) -> torch.Tensor:
    """Quantise ``[0, 1]`` values to ``bits`` bits: uint8 for ``bits <= 8``, else int32 (up to 16)."""
    if not 1 <= bits <= 16:
        raise ValueError(f"quantize: bits must be in [1, 16], got {bits}")
    levels = (1 << bits) - 1
    q = torch.round(image.clamp(0.0, 1.0) * levels)
    return q.to(torch.uint8 if bits <= 8 else torch.int32)


@dataclass(frozen=True)
class FrameCamera:
    """A seeded frame camera.

    Args:
        exposure_us: exposure time, µs (0 = no blur).
        exposure_samples: renders averaged per frame (1 = no blur).
        full_well_e: electrons at irradiance 1.
        read_noise_e: read-noise std, electrons (0 with ``noise=False`` for clean frames).
        gain: digital gain.
        bits: quantisation bits (8 -> uint8 frames).
        noise: add shot/read noise.
        seed: noise seed (the frame at ``t_us`` uses the seed ``(seed, t_us)``).
    """

    exposure_us: int = 5000
    exposure_samples: int = 5
    full_well_e: float = 4000.0
    read_noise_e: float = 3.0
    gain: float = 1.0
    bits: int = 8
    noise: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        if self.exposure_us < 0 or self.exposure_samples < 1:
            raise ValueError("FrameCamera: exposure_us must be >= 0 and exposure_samples >= 1")
        if not 1 <= self.bits <= 16:
            raise ValueError(f"FrameCamera: bits must be in [1, 16], got {self.bits}")
        if self.full_well_e <= 0 or self.read_noise_e < 0 or self.gain <= 0:
            raise ValueError("FrameCamera: full_well_e and gain must be positive, read_noise_e >= 0")

    def exposure_times(self, t_us: int) -> torch.Tensor:
        """``(exposure_samples,)`` int64 render times of the frame at ``t_us``."""
        return exposure_times_us(t_us, self.exposure_us, self.exposure_samples)

    def develop(self, renders: torch.Tensor, t_us: int) -> torch.Tensor:
        """Turn ``(S, H, W)`` sub-exposure renders of the frame at ``t_us`` into the quantised frame."""
        blurred = motion_blur(renders)
        if self.noise:
            gen = make_generator((int(self.seed) * 1_000_003 + int(t_us)) % (2**63 - 1))
            v = add_sensor_noise(blurred, self.full_well_e, self.read_noise_e, self.gain, gen)
        else:
            v = (blurred * self.gain).clamp(0.0, 1.0)
        return quantize(v, self.bits)

    def capture(self, render_images: Callable[[torch.Tensor], torch.Tensor], t_us: int) -> torch.Tensor:
        """Capture the frame at ``t_us`` with ``render_images(times (S,) int64) -> (S, H, W)``."""
        return self.develop(render_images(self.exposure_times(t_us)), t_us)
