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

Fast path (used by :mod:`~evo_toolkit.simulation.render` when ``bake_textures=True``):
:func:`texture_parts` splits every built-in texture into a noise part and an analytic
stripes/checkers part; :class:`TextureAtlas` bakes the noise parts' fBm sums once into a mip-mapped
atlas (levels on the octave lattice, so that blending two levels reproduces the per-point octave
fading), and :func:`texture_albedo` turns the sampled channels back into albedo per ray.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import ClassVar, Literal, Protocol, runtime_checkable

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
    footprint: torch.Tensor | float | None,
    seed: int,
    scale_m: float,
    octaves: int,
    persistence: float,
    lacunarity: float,
) -> torch.Tensor:
    """Fractal sum of gradient-noise octaves, normalised to std ~ 1; AA by fading small octaves.

    ``footprint`` is per point ``(N,)``, or one float for all points (texture baking): then octaves
    whose weight is zero are skipped (``total + 0`` is exact, so nothing changes but the time).
    """
    total = torch.zeros(uv.shape[0], dtype=uv.dtype, device=uv.device)
    norm = 0.0
    amp = 1.0
    wavelength = scale_m
    for k in range(octaves):
        # full weight for wavelength >= 4 footprints, zero below 2 footprints
        w_scalar = 1.0
        if isinstance(footprint, float):
            w_scalar = min(max((wavelength / max(footprint, 1e-9) - 2.0) / 2.0, 0.0), 1.0)
        if w_scalar > 0.0:
            c, sn = math.cos(0.7 * k), math.sin(0.7 * k)
            q = uv / wavelength
            q = torch.stack(
                (c * q[:, 0] - sn * q[:, 1] + 17.3 * k, sn * q[:, 0] + c * q[:, 1] + 31.7 * k), dim=-1
            )
            n = gradient_noise(q, seed)
            if isinstance(footprint, torch.Tensor):
                w = ((wavelength / footprint.clamp_min(1e-9) - 2.0) / 2.0).clamp(0.0, 1.0)
                n = n * w
            elif w_scalar < 1.0:
                n = n * w_scalar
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


class _BuiltinTexture:
    """What the built-in single textures share: the input checks of ``__call__``, and ``to_dict``.

    A subclass is a frozen dataclass that names its ``kind`` in its class statement
    (``class Stripes(_BuiltinTexture, kind="stripes")``: the :data:`TextureKind` that
    :func:`random_texture` takes and ``to_dict`` writes) and computes its albedo in ``_albedo``.
    """

    kind: ClassVar[TextureKind]

    def __init_subclass__(cls, kind: TextureKind, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        cls.kind = kind

    def __call__(self, uv: torch.Tensor, footprint: torch.Tensor | None = None) -> torch.Tensor:
        """Evaluate the albedo at ``uv`` ``(N, 2)`` metres -> ``(N,)``."""
        _check_uv(uv, footprint)
        return self._albedo(uv, footprint)

    def _albedo(self, uv: torch.Tensor, footprint: torch.Tensor | None) -> torch.Tensor:
        raise NotImplementedError

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly description: ``kind``, then the dataclass fields in their order."""
        return {"kind": self.kind, **asdict(self)}  # type: ignore[call-overload]


@dataclass(frozen=True)
class GradientNoise(_BuiltinTexture, kind="noise"):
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

    def _albedo(self, uv: torch.Tensor, footprint: torch.Tensor | float | None) -> torch.Tensor:
        n = _fbm(uv, footprint, self.seed, self.scale_m, self.octaves, self.persistence, self.lacunarity)
        a = 0.5 + n / 5.0
        return (self.low + (self.high - self.low) * a).clamp(0.0, 1.0)

    def _channels(self, uv: torch.Tensor, footprint: float) -> torch.Tensor:
        """``(N, 2)`` the linear parts that :class:`TextureAtlas` bakes: (fBm, 0)."""
        n = _fbm(uv, footprint, self.seed, self.scale_m, self.octaves, self.persistence, self.lacunarity)
        return torch.stack((n, torch.zeros_like(n)), -1)

    def wavelength_range(self) -> tuple[float, float]:
        """``(finest, coarsest)`` octave wavelength, metres."""
        return self.scale_m / self.lacunarity ** (self.octaves - 1), self.scale_m


@dataclass(frozen=True)
class Blobs(_BuiltinTexture, kind="blobs"):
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

    def _channels(self, uv: torch.Tensor, footprint: float) -> torch.Tensor:
        """``(N, 2)`` the linear parts that :class:`TextureAtlas` bakes: (coarse fBm, detail fBm)."""
        n = _fbm(uv, footprint, self.seed, self.scale_m, 4, 0.5, 2.0)
        fine = _fbm(uv, footprint, self.seed + 1, self.scale_m / 8.0, 2, 0.5, 2.0)
        return torch.stack((n, fine), -1)

    def _albedo(self, uv: torch.Tensor, footprint: torch.Tensor | float | None) -> torch.Tensor:
        n = _fbm(uv, footprint, self.seed, self.scale_m, 4, 0.5, 2.0)
        s = ((n - self.threshold) / self.softness * 0.5 + 0.5).clamp(0.0, 1.0)
        s = s * s * (3.0 - 2.0 * s)
        fine = _fbm(uv, footprint, self.seed + 1, self.scale_m / 8.0, 2, 0.5, 2.0)
        return (self.low + (self.high - self.low) * s + self.detail * fine / 2.5).clamp(0.0, 1.0)

    def wavelength_range(self) -> tuple[float, float]:
        """``(finest, coarsest)`` octave wavelength, metres (the detail noise goes to ``scale_m / 16``)."""
        return self.scale_m / 16.0, self.scale_m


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
class Stripes(_BuiltinTexture, kind="stripes"):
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

    def _albedo(self, uv: torch.Tensor, footprint: torch.Tensor | None) -> torch.Tensor:
        x = (uv[:, 0] * math.cos(self.angle_rad) + uv[:, 1] * math.sin(self.angle_rad)) / self.period_m
        w = None if footprint is None else footprint / self.period_m
        return self.low + (self.high - self.low) * _box_square_wave(x, w)


@dataclass(frozen=True)
class Checkers(_BuiltinTexture, kind="checkers"):
    """A checkerboard of square size ``period_m / 2``.

    Args:
        period_m: period of the pattern (two squares), metres.
        low: albedo of the dark squares.
        high: albedo of the bright squares.
    """

    period_m: float = 0.4
    low: float = 0.1
    high: float = 0.9

    def _albedo(self, uv: torch.Tensor, footprint: torch.Tensor | None) -> torch.Tensor:
        w = None if footprint is None else footprint / self.period_m
        a = _box_square_wave(uv[:, 0] / self.period_m, w)
        b = _box_square_wave(uv[:, 1] / self.period_m, w)
        xor = a * (1.0 - b) + b * (1.0 - a)  # exact for a separable box filter
        return self.low + (self.high - self.low) * xor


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


# ---------------------------------------------------------------------------------------------------
# Fast path: textures as (pattern, baked noise) pairs
# ---------------------------------------------------------------------------------------------------
BakedNoise = GradientNoise | Blobs

#: pattern kinds of :func:`texture_parts`
PATTERN_NONE, PATTERN_STRIPES, PATTERN_CHECKERS = 0, 1, 2


def _noise_row(tex: BakedNoise) -> tuple[float, ...]:
    if isinstance(tex, GradientNoise):
        return (0.0, tex.low, tex.high, 0.0, 1.0, 0.0)
    return (1.0, tex.low, tex.high, tex.threshold, tex.softness, tex.detail)


def texture_parts(tex: Texture) -> tuple[BakedNoise | None, tuple[float, ...]] | None:
    """Split a texture into its noise part (baked into an atlas) and its analytic pattern part.

    Every built-in texture is ``albedo = clamp(P * (1 - m + m * N), 0, 1)`` with ``N`` a noise albedo
    (:class:`GradientNoise` or :class:`Blobs`, expensive: its fBm sums are baked, the cheap
    non-linear mapping to albedo is applied per ray) and ``P`` a stripes/checkers pattern (cheap:
    evaluated per ray). Noise textures are ``P = 1, m = 1``, patterns ``m = 0``, and
    :class:`Modulated` is ``P = base, N = noise, m = amount``; each gives its own albedo exactly.

    Args:
        tex: the texture.

    Returns:
        ``(noise or None, row)`` with the 13 floats of ``row`` = pattern ``(kind, cos, sin, period_m,
        low, high, amount)`` (``kind``: ``PATTERN_NONE | PATTERN_STRIPES | PATTERN_CHECKERS``) and
        noise ``(noise_kind (0 = GradientNoise, 1 = Blobs), low, high, threshold, softness, detail)``;
        or ``None`` for a texture type this module does not know (the renderer then evaluates it per
        ray).
    """
    flat = (0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    if isinstance(tex, (GradientNoise, Blobs)):
        return tex, (float(PATTERN_NONE), 1.0, 0.0, 1.0, 1.0, 1.0, 1.0, *_noise_row(tex))
    if isinstance(tex, Stripes):
        c, s = math.cos(tex.angle_rad), math.sin(tex.angle_rad)
        return None, (float(PATTERN_STRIPES), c, s, tex.period_m, tex.low, tex.high, 0.0, *flat)
    if isinstance(tex, Checkers):
        return None, (float(PATTERN_CHECKERS), 1.0, 0.0, tex.period_m, tex.low, tex.high, 0.0, *flat)
    if isinstance(tex, Modulated) and isinstance(tex.noise, (GradientNoise, Blobs)):
        base = texture_parts(tex.base)
        if base is None or base[0] is not None:
            return None
        return tex.noise, (*base[1][:6], float(tex.amount), *_noise_row(tex.noise))
    return None


def texture_albedo(
    params: torch.Tensor, uv: torch.Tensor, footprint: torch.Tensor | None, channels: torch.Tensor
) -> torch.Tensor:
    """Vectorised albedo of rays on different primitives, from baked noise channels.

    ``N`` = the noise albedo from its fBm channels (GradientNoise: ``clamp(low + (high - low) (0.5 +
    n / 5))``; Blobs: smoothstep of the coarse fBm plus detail), then ``clamp(P * (1 - m + m * N))``
    with the stripes/checkers pattern ``P`` (see :func:`texture_parts`).

    Args:
        params: ``(N, 13)`` per-ray rows of :func:`texture_parts`.
        uv: ``(N, 2)`` surface coordinates, metres.
        footprint: ``(N,)`` pixel footprint, metres (``None`` = point sampling).
        channels: ``(N, 2)`` baked fBm channels (:meth:`TextureAtlas.sample`).

    Returns:
        ``(N,)`` albedo in [0, 1]; with exact channels equal to the textures' own ``__call__`` up to
        float rounding.
    """
    return _texture_albedo_planar(params.T, uv[:, 0], uv[:, 1], footprint, channels.T)


def _texture_albedo_planar(
    params: torch.Tensor,
    u: torch.Tensor,
    v: torch.Tensor,
    footprint: torch.Tensor | None,
    channels: torch.Tensor,
) -> torch.Tensor:
    """:func:`texture_albedo` on component-major inputs: params ``(13, N)``, channels ``(2, N)``."""
    kind, c, s, period, low, high, amount, nkind, nlow, nhigh, thr, soft, detail = params.unbind(0)
    n, fine = channels[0], channels[1]
    # noise albedo
    sm = ((n - thr) / soft * 0.5 + 0.5).clamp(0.0, 1.0)
    sm = sm * sm * (3.0 - 2.0 * sm)
    blobs = nlow + (nhigh - nlow) * sm + detail * fine / 2.5
    grad = nlow + (nhigh - nlow) * (0.5 + n / 5.0)
    noise = torch.where(nkind > 0.5, blobs, grad).clamp(0.0, 1.0)
    # pattern
    x1 = torch.where(kind == PATTERN_STRIPES, u * c + v * s, u) / period
    w = None if footprint is None else footprint / period
    a = _box_square_wave(x1, w)
    b = _box_square_wave(v / period, w)
    xor = a * (1.0 - b) + b * (1.0 - a)
    val = torch.where(kind == PATTERN_CHECKERS, xor, a)
    pattern = low + (high - low) * val
    return (pattern * (1.0 - amount + amount * noise)).clamp(0.0, 1.0)


_MARGIN = 2  # texels around each chart level: the 4 x 4 bicubic footprint stays inside it


class TextureAtlas:
    """Noise textures baked once into one mip-mapped atlas image, sampled with one ``grid_sample``.

    Each *chart* is a rectangle ``[u0, u1] x [v0, v1]`` of a texture's surface coordinates (a room
    plane, a box face, a sphere's (azimuth, elevation) rectangle). Chart ``c`` has levels
    ``l = 0 .. L_c - 1`` of texel size ``s_l = phi_l / oversample`` with ``phi_l = phi_0 * 2**l``; level
    ``l`` holds the texture's own anti-aliased albedo for footprint ``phi_l`` (octaves faded exactly as
    per ray) at its texel centres, plus a one-texel margin. A lookup with footprint ``f`` reads level
    ``log2(f / phi_0)`` (clamped; bilinear within a level, linear between the two nearest levels:
    trilinear mip-mapping, with the texture's own octave fading as the pre-filter instead of a box
    filter).

    ``phi_0 = max(min_footprint, finest_wavelength / 4)``: below a quarter of the finest octave every
    octave has full weight, so level 0 is then the unfiltered texture; ``min_footprint`` is the
    smallest footprint the caller expects on the chart (the renderer derives it from the camera and
    the scene's free space). The last level is the first with ``phi >= coarsest_wavelength / 2``,
    where all octaves have faded and the texture is constant.

    Differences from per-ray evaluation (measured in ``tests/simulation/test_render.py``): bilinear
    interpolation between texels (4 texels per finest wavelength at ``oversample=1``), linear
    interpolation of the octave weights between levels, and footprints below ``phi_0`` read level 0.

    Args:
        noises: one noise texture per chart (``None``: a constant-zero chart, for pattern-only textures).
        rects: ``(C, 4)`` ``[u0, v0, u1, v1]`` per chart, metres.
        min_footprint: ``(C,)`` smallest expected footprint per chart, metres (0 = full detail).
        device: where the atlas lives.
        oversample: texels per footprint (1 = texel size equals the level's footprint).
        max_texels: budget; if the atlas would be larger, every ``phi_0`` doubles (coarser textures)
            until it fits (``growth`` records the factor).
        chunk: texels evaluated per batch while baking (memory bound).

    Raises:
        ValueError: if the arguments disagree in length or a budget/oversample is not positive.
    """

    def __init__(
        self,
        noises: list[BakedNoise | None],
        rects: torch.Tensor,
        min_footprint: torch.Tensor,
        device: torch.device | str | None = None,
        oversample: float = 1.0,
        max_texels: int = 1 << 24,
        chunk: int = 1 << 20,
    ) -> None:
        check_shape(rects, "C 4", "rects")
        check_shape(min_footprint, "C", "min_footprint")
        if not (len(noises) == rects.shape[0] == min_footprint.shape[0]):
            raise ValueError(
                f"TextureAtlas: {len(noises)} noises, {rects.shape[0]} rects, "
                f"{min_footprint.shape[0]} footprints"
            )
        if not oversample > 0 or max_texels < 16:
            raise ValueError("TextureAtlas: oversample must be positive and max_texels at least 16")
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.oversample = float(oversample)
        rect_list = rects.to(torch.float64).tolist()
        fp_list = min_footprint.to(torch.float64).clamp_min(0.0).tolist()
        growth = 1.0
        while True:
            layout = self._layout(noises, rect_list, fp_list, growth, self.oversample)
            total = sum(nu * nv for chart in layout for (_, nu, nv) in chart[1])
            if total <= max_texels:
                break
            growth *= 2.0  # stays on the octave lattice; about 4x fewer texels per step
        self.growth = growth
        self.num_texels = total
        self._pack_and_bake(noises, rect_list, layout, chunk)

    @staticmethod
    def estimate_texels(
        noises: list[BakedNoise | None],
        rects: torch.Tensor,
        min_footprint: torch.Tensor,
        oversample: float = 1.0,
    ) -> int:
        """Texels an atlas with these arguments would hold (before any budget), without baking it."""
        layout = TextureAtlas._layout(
            noises,
            rects.to(torch.float64).tolist(),
            min_footprint.to(torch.float64).clamp_min(0.0).tolist(),
            1.0,
            float(oversample),
        )
        return sum(nu * nv for chart in layout for (_, nu, nv) in chart[1])

    @staticmethod
    def _layout(
        noises: list[BakedNoise | None],
        rects: list[list[float]],
        fps: list[float],
        growth: float,
        oversample: float,
    ) -> list[tuple[float, list[tuple[float, int, int]]]]:
        """Per chart: ``(phi_0, [(phi_l, nu, nv) per level])``."""
        out = []
        for tex, (u0, v0, u1, v1), fp in zip(noises, rects, fps):
            if tex is None:
                out.append((1.0, [(1.0, 2 * _MARGIN + 1, 2 * _MARGIN + 1)]))
                continue
            lam_min, lam_max = tex.wavelength_range()
            # levels on the octave lattice (phi_0 = lam_min / 4 * 2**m): between two levels exactly one
            # octave fades, so blending them with the right weight reproduces the per-ray filter
            quarter = lam_min / 4.0
            phi0 = quarter * 2.0 ** round(math.log2(max(fp, quarter) / quarter)) * growth
            levels = []
            phi = phi0
            for _ in range(24):
                s = phi / oversample
                nu = int(math.ceil((u1 - u0) / s)) + 2 * _MARGIN + 1
                nv = int(math.ceil((v1 - v0) / s)) + 2 * _MARGIN + 1
                levels.append((phi, nu, nv))
                if phi >= lam_max / 2.0 or max(nu, nv) <= 2 * _MARGIN + 1:
                    break
                phi *= 2.0
            out.append((phi0, levels))
        return out

    def _pack_and_bake(
        self,
        noises: list[BakedNoise | None],
        rects: list[list[float]],
        layout: list[tuple[float, list[tuple[float, int, int]]]],
        chunk: int,
    ) -> None:
        # shelf packing: rectangles sorted by height, rows of at most `width` texels
        items = [(c, lv, nu, nv) for c, (_, lvs) in enumerate(layout) for lv, (_, nu, nv) in enumerate(lvs)]
        width = max(max(nu for (_, _, nu, _) in items), int(math.ceil(math.sqrt(self.num_texels * 1.15))))
        order = sorted(range(len(items)), key=lambda i: (-items[i][3], -items[i][2]))
        pos: dict[int, tuple[int, int]] = {}
        x = y = shelf = 0
        for i in order:
            _, _, nu, nv = items[i]
            if x + nu > width:
                x, y, shelf = 0, y + shelf, 0
            pos[i] = (x, y)
            x += nu
            shelf = max(shelf, nv)
        height = max(y + shelf, 2)
        width = max(width, 2)
        atlas = torch.zeros(2, height, width, dtype=torch.float32)
        # per (chart, level) row: [x0 + M, y0 + M, u0, v0, 1 / s, x lo, y lo, x hi, y hi] (M = margin)
        meta = torch.zeros(len(items), 9, dtype=torch.float64)
        base = torch.zeros(len(layout), dtype=torch.int64)
        top = torch.zeros(len(layout), dtype=torch.int64)
        lphi0 = torch.zeros(len(layout), dtype=torch.float64)
        row = 0
        for c, (phi0, lvs) in enumerate(layout):
            base[c], top[c], lphi0[c] = row, len(lvs) - 1, math.log2(phi0)
            row += len(lvs)
        for i, (c, lv, nu, nv) in enumerate(items):
            x0, y0 = pos[i]
            u0, v0 = rects[c][0], rects[c][1]
            phi = layout[c][1][lv][0]
            s = phi / self.oversample
            meta[int(base[c]) + lv] = torch.tensor(
                [x0 + _MARGIN, y0 + _MARGIN, u0, v0, 1.0 / s, x0 + 1, y0 + 1, x0 + nu - 2, y0 + nv - 2],
                dtype=torch.float64,
            )
            tex = noises[c]
            if tex is None:
                continue
            us = u0 + (torch.arange(nu, dtype=torch.float64) - _MARGIN) * s
            vs = v0 + (torch.arange(nv, dtype=torch.float64) - _MARGIN) * s
            gv, gu = torch.meshgrid(vs, us, indexing="ij")
            uv = torch.stack((gu.reshape(-1), gv.reshape(-1)), -1).to(device=self.device, dtype=torch.float32)
            vals = torch.cat([tex._channels(uv[k : k + chunk], float(phi)) for k in range(0, len(uv), chunk)])
            atlas[:, y0 : y0 + nv, x0 : x0 + nu] = vals.T.reshape(2, nv, nu).cpu()
        self.image = atlas.to(self.device)[None]
        self._meta_t = meta.T.contiguous().to(device=self.device, dtype=torch.float32)
        self._chart_table = torch.stack((base.double(), top.double(), lphi0)).to(
            device=self.device, dtype=torch.float32
        )
        self._sx, self._sy = 2.0 / (width - 1), 2.0 / (height - 1)

    def nbytes(self) -> int:
        """Memory of the atlas image, bytes."""
        return int(self.image.numel() * self.image.element_size())

    def sample(self, chart: torch.Tensor, uv: torch.Tensor, footprint: torch.Tensor | None) -> torch.Tensor:
        """Trilinear lookup.

        Args:
            chart: ``(N,)`` int64 chart ids.
            uv: ``(N, 2)`` float32 surface coordinates of each chart, metres.
            footprint: ``(N,)`` footprints, metres; ``None`` reads level 0.

        Returns:
            ``(N, 2)`` float32 fBm channels (see :func:`texture_albedo`).
        """
        check_shape(uv, "N 2", "uv")
        return self._sample_planar(chart, uv[:, 0], uv[:, 1], footprint).T

    def _sample_planar(
        self, chart: torch.Tensor, u: torch.Tensor, v: torch.Tensor, footprint: torch.Tensor | None
    ) -> torch.Tensor:
        """:meth:`sample` with separate ``u``, ``v`` ``(N,)``; returns ``(2, N)``."""
        n = chart.shape[0]
        ct = self._chart_table.index_select(1, chart)  # (3, N): base row, top level, log2 phi_0
        top = ct[1]
        if footprint is None:
            lvl = torch.zeros(n, device=u.device, dtype=torch.float32)
        else:
            lvl = torch.minimum((torch.log2(footprint) - ct[2]).clamp_min(0.0), top)
        l0 = lvl.floor()
        # weight of level l0 + 1: the fading octave's per-ray weight is 2 phi_l0 / f - 1 (see _fbm)
        frac = (2.0 - 2.0 * torch.exp2(l0 - lvl)).clamp(0.0, 1.0)
        row0 = ct[0] + l0
        rows = torch.cat((row0, torch.minimum(row0 + 1.0, ct[0] + top))).to(torch.int64)
        m = self._meta_t.index_select(1, rows)  # (9, 2N)
        u2, v2 = torch.cat((u, u)), torch.cat((v, v))
        x = torch.minimum(torch.maximum(m[0] + (u2 - m[2]) * m[4], m[5]), m[7])
        y = torch.minimum(torch.maximum(m[1] + (v2 - m[3]) * m[4], m[6]), m[8])
        grid = torch.stack((x * self._sx - 1.0, y * self._sy - 1.0), -1)
        vals = torch.nn.functional.grid_sample(
            self.image, grid.view(1, 2 * n, 1, 2), mode="bicubic", padding_mode="border", align_corners=True
        ).view(2, 2 * n)
        return torch.lerp(vals[:, :n], vals[:, n:], frac)
