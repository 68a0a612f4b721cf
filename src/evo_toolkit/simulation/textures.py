"""Seeded procedural textures, evaluated in torch at arbitrary surface coordinates.

A texture maps surface coordinates ``uv`` ``(N, 2)`` in **metres** (measured on the surface) to an
albedo ``(N,)`` in ``[0, 1]``. Because it is a function, the ray caster can evaluate it at any
resolution and any sub-pixel position. Every texture is a frozen dataclass of plain numbers, so it
is deterministic for a seed, device-agnostic (the lattice hash is integer arithmetic that gives the
same bits on CPU and CUDA) and JSON-describable (``to_dict``).

Anti-aliasing (optional): pass ``footprint`` ``(N,)``, the approximate size in metres of the pixel's
footprint on the surface. Noise octaves whose wavelength is below ``2 * footprint`` are faded to
their mean (frequency clamping), stripes and checkers are box-filtered analytically over the
footprint. Without it the textures are point-sampled.

Kinds: :class:`GradientNoise` (multi-octave Perlin-style gradient noise, fBm), :class:`Blobs`
(thresholded noise: soft-edged natural-looking patches), :class:`Stripes`, :class:`Checkers` and
:class:`Modulated` (a pattern whose albedo is modulated by noise, like worn paint).
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import Literal, Protocol, runtime_checkable

import torch

from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.seeding import make_generator

__all__ = [
    "Blobs",
    "Checkers",
    "GradientNoise",
    "Modulated",
    "Stripes",
    "Texture",
    "TextureKind",
    "gradient_noise",
    "hash_uniform",
    "random_texture",
]

TextureKind = Literal["noise", "blobs", "stripes", "checkers", "modulated"]

_MASK31 = 0x7FFFFFFF


def hash_uniform(*keys: torch.Tensor | int) -> torch.Tensor:
    """Deterministic hash of integer keys to uniform floats in ``[0, 1)``.

    Integer arithmetic kept below 2**62 (31-bit state times 31-bit constants), so no int64 overflow:
    the same keys give the same bits on every device.

    Args:
        keys: int64 tensors (broadcastable) or Python ints.

    Returns:
        float32 tensor of the broadcast shape, values in ``[0, 1)``.
    """
    tensors = [k for k in keys if isinstance(k, torch.Tensor)]
    device = tensors[0].device if tensors else None
    h = torch.zeros((), dtype=torch.int64, device=device)
    for i, k in enumerate(keys):
        kt = torch.as_tensor(k, dtype=torch.int64, device=device) & _MASK31
        h = ((h * 1103515245 + kt + (i + 1) * 12345) & _MASK31) ^ 0x5BD1E995
        h = (h ^ (h >> 15)) & _MASK31
        h = (h * 668265263) & _MASK31
        h = h ^ (h >> 13)
    h = (h * 374761393) & _MASK31
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF).to(torch.float32) / float(1 << 24)


def _fade(t: torch.Tensor) -> torch.Tensor:
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


_TABLE = 256  # gradient lattice period (lattice units); octaves are rotated and offset, so it does not show


@functools.lru_cache(maxsize=256)
def _gradient_table(seed: int, device: str, dtype: torch.dtype) -> torch.Tensor:
    """``(TABLE * TABLE, 2)`` unit gradients drawn on the CPU from ``seed``, then moved to ``device``."""
    g = make_generator(seed)
    ang = torch.rand(_TABLE * _TABLE, generator=g, dtype=torch.float64) * (2.0 * math.pi)
    return torch.stack((torch.cos(ang), torch.sin(ang)), dim=-1).to(device=device, dtype=dtype)


def gradient_noise(p: torch.Tensor, seed: int) -> torch.Tensor:
    """One octave of 2-D gradient (Perlin-style) noise with unit lattice spacing.

    The gradients come from a seeded ``256 x 256`` periodic lattice (classic Perlin uses a 256-entry
    permutation), built on the CPU so that a seed gives the same field on every device.

    Args:
        p: ``(N, 2)`` float coordinates in lattice units.
        seed: integer seed of the gradient field.

    Returns:
        ``(N,)`` noise, zero at lattice points, roughly in ``[-0.7, 0.7]`` (std about 0.2).
    """
    table = _gradient_table(int(seed), str(p.device), p.dtype)
    pf = torch.floor(p)
    f = p - pf
    i = pf.to(torch.int64) & (_TABLE - 1)
    ix0 = i[:, 0]
    iy0 = i[:, 1] * _TABLE
    ix1 = (ix0 + 1) & (_TABLE - 1)
    iy1 = ((i[:, 1] + 1) & (_TABLE - 1)) * _TABLE
    fx, fy = f[:, 0], f[:, 1]
    fx1, fy1 = fx - 1.0, fy - 1.0

    def corner(idx: torch.Tensor, dx: torch.Tensor, dy: torch.Tensor) -> torch.Tensor:
        gr = table[idx]
        return gr[:, 0] * dx + gr[:, 1] * dy

    n00 = corner(iy0 + ix0, fx, fy)
    n10 = corner(iy0 + ix1, fx1, fy)
    n01 = corner(iy1 + ix0, fx, fy1)
    n11 = corner(iy1 + ix1, fx1, fy1)
    u, v = _fade(fx), _fade(fy)
    nx0 = torch.lerp(n00, n10, u)
    nx1 = torch.lerp(n01, n11, u)
    return torch.lerp(nx0, nx1, v)


def _check_uv(uv: torch.Tensor, footprint: torch.Tensor | None) -> None:
    check_shape(uv, "N 2", "uv")
    if footprint is not None:
        check_shape(footprint, "N", "footprint")
        if footprint.shape[0] != uv.shape[0]:
            raise ValueError(f"texture: footprint has {footprint.shape[0]} entries, uv has {uv.shape[0]}")


def _fbm(
    uv: torch.Tensor,
    footprint: torch.Tensor | None,
    seed: int,
    scale_m: float,
    octaves: int,
    persistence: float,
    lacunarity: float,
) -> torch.Tensor:
    """Fractal sum of gradient-noise octaves, normalised to std ~ 1; AA by fading small octaves."""
    total = torch.zeros(uv.shape[0], dtype=uv.dtype, device=uv.device)
    norm = 0.0
    amp = 1.0
    wavelength = scale_m
    for k in range(octaves):
        c, sn = math.cos(0.7 * k), math.sin(0.7 * k)
        q = uv / wavelength
        q = torch.stack(
            (c * q[:, 0] - sn * q[:, 1] + 17.3 * k, sn * q[:, 0] + c * q[:, 1] + 31.7 * k), dim=-1
        )
        n = gradient_noise(q, seed)
        if footprint is not None:
            # full weight for wavelength >= 4 footprints, zero below 2 footprints
            w = ((wavelength / footprint.clamp_min(1e-9) - 2.0) / 2.0).clamp(0.0, 1.0)
            n = n * w
        total = total + amp * n
        norm += amp * amp
        amp *= persistence
        wavelength /= lacunarity
    return total / (0.2 * math.sqrt(norm))


@runtime_checkable
class Texture(Protocol):
    """Albedo as a function of surface coordinates."""

    def __call__(self, uv: torch.Tensor, footprint: torch.Tensor | None = None) -> torch.Tensor:
        """``uv`` ``(N, 2)`` metres (optional ``footprint`` ``(N,)`` metres) -> albedo ``(N,)`` in [0, 1]."""
        ...

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly description."""
        ...


@dataclass(frozen=True)
class GradientNoise:
    """Multi-octave gradient noise (fBm), mapped to ``[low, high]``.

    Args:
        seed: noise seed.
        scale_m: wavelength of the coarsest octave, metres.
        octaves: number of octaves.
        persistence: amplitude ratio between successive octaves.
        lacunarity: frequency ratio between successive octaves.
        low: albedo at -2.5 std.
        high: albedo at +2.5 std.
    """

    seed: int
    scale_m: float = 0.5
    octaves: int = 5
    persistence: float = 0.55
    lacunarity: float = 2.0
    low: float = 0.1
    high: float = 0.9

    def __call__(self, uv: torch.Tensor, footprint: torch.Tensor | None = None) -> torch.Tensor:
        """Evaluate the albedo at ``uv`` ``(N, 2)`` metres -> ``(N,)``."""
        _check_uv(uv, footprint)
        n = _fbm(uv, footprint, self.seed, self.scale_m, self.octaves, self.persistence, self.lacunarity)
        a = 0.5 + n / 5.0
        return (self.low + (self.high - self.low) * a).clamp(0.0, 1.0)

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly description."""
        return {"kind": "noise", **asdict(self)}


@dataclass(frozen=True)
class Blobs:
    """Soft-edged patches: thresholded fBm noise, plus fine detail noise.

    Args:
        seed: noise seed.
        scale_m: coarse patch size, metres.
        threshold: noise level (in std) of the patch boundary; 0 gives about half coverage.
        softness: width of the boundary ramp, in noise std.
        low: albedo outside the patches.
        high: albedo inside the patches.
        detail: amplitude of fine noise added on top (albedo units).
    """

    seed: int
    scale_m: float = 0.6
    threshold: float = 0.0
    softness: float = 0.35
    low: float = 0.15
    high: float = 0.85
    detail: float = 0.06

    def __call__(self, uv: torch.Tensor, footprint: torch.Tensor | None = None) -> torch.Tensor:
        """Evaluate the albedo at ``uv`` ``(N, 2)`` metres -> ``(N,)``."""
        _check_uv(uv, footprint)
        n = _fbm(uv, footprint, self.seed, self.scale_m, 4, 0.5, 2.0)
        s = ((n - self.threshold) / self.softness * 0.5 + 0.5).clamp(0.0, 1.0)
        s = s * s * (3.0 - 2.0 * s)
        fine = _fbm(uv, footprint, self.seed + 1, self.scale_m / 8.0, 2, 0.5, 2.0)
        return (self.low + (self.high - self.low) * s + self.detail * fine / 2.5).clamp(0.0, 1.0)

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly description."""
        return {"kind": "blobs", **asdict(self)}


def _box_square_wave(x: torch.Tensor, width: torch.Tensor | None) -> torch.Tensor:
    """Square wave of period 1 (1 on ``[0, 0.5)``), box-filtered over ``width`` (in periods)."""
    if width is None:
        return (x - torch.floor(x) < 0.5).to(x.dtype)

    def integral(z: torch.Tensor) -> torch.Tensor:
        fz = torch.floor(z)
        return 0.5 * fz + (z - fz).clamp(max=0.5)

    w = width.clamp_min(1e-6)
    return (integral(x + 0.5 * w) - integral(x - 0.5 * w)) / w


@dataclass(frozen=True)
class Stripes:
    """Parallel stripes of period ``period_m`` at angle ``angle_rad`` in the ``uv`` plane.

    Args:
        period_m: stripe period (one dark + one bright band), metres.
        angle_rad: direction of the stripe normal in the uv plane.
        low: albedo of the dark bands.
        high: albedo of the bright bands.
    """

    period_m: float = 0.3
    angle_rad: float = 0.0
    low: float = 0.15
    high: float = 0.85

    def __call__(self, uv: torch.Tensor, footprint: torch.Tensor | None = None) -> torch.Tensor:
        """Evaluate the albedo at ``uv`` ``(N, 2)`` metres -> ``(N,)``."""
        _check_uv(uv, footprint)
        x = (uv[:, 0] * math.cos(self.angle_rad) + uv[:, 1] * math.sin(self.angle_rad)) / self.period_m
        w = None if footprint is None else footprint / self.period_m
        return self.low + (self.high - self.low) * _box_square_wave(x, w)

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly description."""
        return {"kind": "stripes", **asdict(self)}


@dataclass(frozen=True)
class Checkers:
    """A checkerboard of square size ``period_m / 2``.

    Args:
        period_m: period of the pattern (two squares), metres.
        low: albedo of the dark squares.
        high: albedo of the bright squares.
    """

    period_m: float = 0.4
    low: float = 0.1
    high: float = 0.9

    def __call__(self, uv: torch.Tensor, footprint: torch.Tensor | None = None) -> torch.Tensor:
        """Evaluate the albedo at ``uv`` ``(N, 2)`` metres -> ``(N,)``."""
        _check_uv(uv, footprint)
        w = None if footprint is None else footprint / self.period_m
        a = _box_square_wave(uv[:, 0] / self.period_m, w)
        b = _box_square_wave(uv[:, 1] / self.period_m, w)
        xor = a * (1.0 - b) + b * (1.0 - a)  # exact for a separable box filter
        return self.low + (self.high - self.low) * xor

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly description."""
        return {"kind": "checkers", **asdict(self)}


@dataclass(frozen=True)
class Modulated:
    """A stripes/checkers pattern multiplied by noise: ``albedo = base * (1 - amount + amount * noise)``.

    Args:
        base: the pattern (``Stripes`` or ``Checkers``).
        noise: the modulating noise (its albedo in [0, 1] is the modulation factor).
        amount: modulation depth in ``[0, 1]``.
    """

    base: Stripes | Checkers
    noise: GradientNoise
    amount: float = 0.5

    def __call__(self, uv: torch.Tensor, footprint: torch.Tensor | None = None) -> torch.Tensor:
        """Evaluate the albedo at ``uv`` ``(N, 2)`` metres -> ``(N,)``."""
        b = self.base(uv, footprint)
        n = self.noise(uv, footprint)
        return (b * (1.0 - self.amount + self.amount * n)).clamp(0.0, 1.0)

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly description."""
        return {
            "kind": "modulated",
            "base": self.base.to_dict(),
            "noise": self.noise.to_dict(),
            "amount": self.amount,
        }


def random_texture(seed: int, kind: TextureKind | None = None) -> Texture:
    """Draw a texture with seeded random parameters.

    Args:
        seed: the seed (same seed -> same texture).
        kind: one of ``"noise"``, ``"blobs"``, ``"stripes"``, ``"checkers"``, ``"modulated"``; ``None``
            draws it (noise 35 %, blobs 30 %, modulated 15 %, stripes 10 %, checkers 10 %).

    Returns:
        The texture.
    """
    g = make_generator(seed)

    def u(lo: float, hi: float) -> float:
        return lo + (hi - lo) * float(torch.rand((), generator=g))

    kinds: tuple[TextureKind, ...] = ("noise", "blobs", "modulated", "stripes", "checkers")
    if kind is None:
        r = u(0.0, 1.0)
        cum = 0.0
        kind = "checkers"
        for k, pk in zip(kinds, (0.35, 0.30, 0.15, 0.10, 0.10)):
            cum += pk
            if r < cum:
                kind = k
                break
    if kind not in kinds:
        raise ValueError(f"random_texture: kind must be one of {kinds}, got {kind!r}")
    lo = u(0.05, 0.3)
    hi = u(0.6, 0.95)
    sub = int(torch.randint(0, 2**30, (), generator=g))
    if kind == "noise":
        return GradientNoise(sub, scale_m=u(0.2, 1.5), octaves=5, persistence=u(0.45, 0.65), low=lo, high=hi)
    if kind == "blobs":
        return Blobs(sub, scale_m=u(0.3, 1.2), threshold=u(-0.5, 0.5), softness=u(0.15, 0.6), low=lo, high=hi)
    if kind == "stripes":
        return Stripes(period_m=u(0.1, 0.6), angle_rad=u(0.0, math.pi), low=lo, high=hi)
    if kind == "checkers":
        return Checkers(period_m=u(0.15, 0.8), low=lo, high=hi)
    base: Stripes | Checkers
    if u(0.0, 1.0) < 0.5:
        base = Stripes(period_m=u(0.1, 0.6), angle_rad=u(0.0, math.pi), low=lo, high=hi)
    else:
        base = Checkers(period_m=u(0.15, 0.8), low=lo, high=hi)
    return Modulated(base, GradientNoise(sub, scale_m=u(0.3, 1.5), low=0.0, high=1.0), amount=u(0.3, 0.7))
