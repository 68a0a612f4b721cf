"""Paired augmentation of sample dicts: crops and flips that keep voxels, flow, masks, K and poses aligned.

Each transform is a small callable ``sample -> new sample``. It never modifies the caller's dict or
tensors: it returns a new dict whose transformed entries are new tensors and whose other entries are
the same objects.

Keys changed (where present; every other key passes through unchanged):

* spatial (the last two dims are ``(H, W)``): :data:`SPATIAL_KEYS` (``voxel_t0``, ``voxel_t1``, ``flow``,
  ``flow_valid``, ``event_mask``, plus ``histogram``/``image``/``image_t0``/``image_t1``/``depth`` if a
  dataset adds them). All must share one ``(H, W)``. Histograms (per-polarity counts) and frames are
  cropped and mirrored like the voxel grids; their values do not change (no channel is negated);
* ``flow``: a horizontal flip negates channel 0 (x), a vertical flip channel 1 (y);
* ``intrinsics`` ``[fx, fy, cx, cy]``: crops shift ``cx, cy`` by the crop offset; a horizontal flip maps
  ``cx -> W - 1 - cx`` and a vertical flip ``cy -> H - 1 - cy``. With pixel centres at integer
  coordinates (the convention of our projection, ``u = fx X / Z + cx``), the mirrored pixel
  ``W - 1 - u`` is exactly the projection of the mirrored point ``(-X, Y, Z)`` with ``cx' = W - 1 - cx``;
* ``T_prev_curr`` and ``T_world_cam`` (``(..., 4, 4)``): a flip mirrors the camera frame (and the world
  the same way): ``T' = M T M`` with ``M = diag(-1, 1, 1, 1)`` (horizontal) or ``diag(1, -1, 1, 1)``
  (vertical). ``M T M`` is again a proper rigid motion (its rotation has det +1), and the map respects
  composition, so ``T_prev_curr' = inv(T_world_cam'(t0)) @ T_world_cam'(t1)`` still holds. Crops leave
  poses unchanged.

Randomness: each random transform takes an optional CPU ``torch.Generator``. ``None`` (the default)
draws from torch's global RNG, which DataLoader seeds differently in every worker; a shared
generator object would be copied into each worker and repeat the same draws there.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch

from evo_toolkit.utils.errors import ShapeError

__all__ = [
    "SPATIAL_KEYS",
    "CenterCrop",
    "Compose",
    "RandomCrop",
    "RandomHorizontalFlip",
    "RandomVerticalFlip",
    "crop_sample",
    "hflip_sample",
    "vflip_sample",
]

Sample = dict[str, Any]

#: Sample keys whose last two dimensions are ``(H, W)``.
SPATIAL_KEYS: tuple[str, ...] = (
    "voxel_t0", "voxel_t1", "flow", "flow_valid", "event_mask", "histogram", "image", "image_t0", "image_t1",
    "depth",
)
_POSE_KEYS = ("T_prev_curr", "T_world_cam")


def _spatial_size(sample: Sample) -> tuple[int, int]:
    """``(H, W)`` shared by the spatial entries; raises ``ShapeError`` if they disagree or none exist."""
    sizes = {}
    for k in SPATIAL_KEYS:
        v = sample.get(k)
        if isinstance(v, torch.Tensor):
            if v.dim() < 2:
                raise ShapeError(f"sample[{k!r}]: expected (..., H, W), got {tuple(v.shape)}")
            sizes[k] = (int(v.shape[-2]), int(v.shape[-1]))
    if not sizes:
        raise ShapeError(f"sample has none of the spatial keys {SPATIAL_KEYS}")
    if len(set(sizes.values())) > 1:
        raise ShapeError(f"sample: spatial entries disagree in (H, W): {sizes}")
    return next(iter(sizes.values()))


def _check_size(size: Sequence[int], name: str) -> tuple[int, int]:
    if isinstance(size, int):
        raise ValueError(f"{name}: size must be (height, width), got {size!r}")
    s = tuple(int(v) for v in size)
    if len(s) != 2 or min(s) < 1:
        raise ValueError(f"{name}: size must be (height, width) with positive entries, got {size!r}")
    return s  # type: ignore[return-value]


def _check_p(p: float, name: str) -> float:
    if not 0.0 <= float(p) <= 1.0:
        raise ValueError(f"{name}: p must be in [0, 1], got {p!r}")
    return float(p)


def crop_sample(sample: Sample, top: int, left: int, height: int, width: int) -> Sample:
    """Crop the window ``[top, top + height) x [left, left + width)`` out of every spatial entry.

    ``intrinsics`` get ``cx -= left``, ``cy -= top``; poses are unchanged.

    Raises:
        ShapeError: spatial entries disagree in size, or the window does not fit.
    """
    h, w = _spatial_size(sample)
    if top < 0 or left < 0 or top + height > h or left + width > w or height < 1 or width < 1:
        raise ShapeError(
            f"crop window (top={top}, left={left}, {height}x{width}) does not fit the sample's {h}x{w}"
        )
    out = dict(sample)
    for k in SPATIAL_KEYS:
        v = sample.get(k)
        if isinstance(v, torch.Tensor):
            out[k] = v[..., top : top + height, left : left + width].clone()
    k = sample.get("intrinsics")
    if isinstance(k, torch.Tensor):
        offset = torch.tensor([0.0, 0.0, float(left), float(top)], dtype=k.dtype, device=k.device)
        out["intrinsics"] = k - offset
    return out


def _mirror(T: torch.Tensor, axis: int) -> torch.Tensor:
    m = torch.ones(4, dtype=T.dtype, device=T.device)
    m[axis] = -1.0
    # diag(m) @ T @ diag(m) == T * m[:, None] * m[None, :]
    return T * m[:, None] * m[None, :]


def _flip_sample(sample: Sample, axis: int) -> Sample:
    h, w = _spatial_size(sample)
    dim = -1 if axis == 0 else -2
    out = dict(sample)
    for k in SPATIAL_KEYS:
        v = sample.get(k)
        if isinstance(v, torch.Tensor):
            out[k] = torch.flip(v, dims=(dim,))
    f = out.get("flow")
    if isinstance(f, torch.Tensor):
        if f.dim() < 3 or f.shape[-3] != 2:
            raise ShapeError(f"sample['flow']: expected (..., 2, H, W), got {tuple(f.shape)}")
        sign = torch.ones(2, 1, 1, dtype=f.dtype, device=f.device)
        sign[axis] = -1.0
        out["flow"] = f * sign
    k = sample.get("intrinsics")
    if isinstance(k, torch.Tensor):
        idx = 2 + axis  # cx or cy
        size = w if axis == 0 else h
        new = k.clone()
        new[..., idx] = (size - 1) - k[..., idx]
        out["intrinsics"] = new
    for key in _POSE_KEYS:
        T = sample.get(key)
        if isinstance(T, torch.Tensor):
            out[key] = _mirror(T, axis)
    return out


def hflip_sample(sample: Sample) -> Sample:
    """Mirror left-right: flip W, negate flow x, ``cx -> W - 1 - cx``, ``T -> M T M`` (M = diag(-1,1,1,1))."""
    return _flip_sample(sample, axis=0)


def vflip_sample(sample: Sample) -> Sample:
    """Mirror top-bottom: flip H, negate flow y, ``cy -> H - 1 - cy``, ``T -> M T M`` (M = diag(1,-1,1,1))."""
    return _flip_sample(sample, axis=1)


def _randint(high: int, generator: torch.Generator | None) -> int:
    """Uniform integer in ``[0, high]``."""
    return int(torch.randint(0, high + 1, (1,), generator=generator).item())


class RandomCrop:
    """Crop a random ``size = (height, width)`` window (uniform offsets) out of every spatial entry.

    Args:
        size: ``(height, width)`` of the crop in px.
        generator: CPU generator for the offsets (``None``: torch's global RNG; see the module docstring).

    Raises:
        ValueError: bad ``size``.
        ShapeError: (on call) the sample is smaller than ``size``.

    Example:
        >>> s = {"flow": torch.zeros(2, 8, 8), "intrinsics": torch.tensor([4.0, 4.0, 3.5, 3.5])}
        >>> RandomCrop((4, 6), generator=torch.Generator().manual_seed(0))(s)["flow"].shape
        torch.Size([2, 4, 6])
    """

    def __init__(self, size: Sequence[int], generator: torch.Generator | None = None) -> None:
        self.size = _check_size(size, "RandomCrop")
        self.generator = generator

    def __call__(self, sample: Sample) -> Sample:
        """Return the transformed sample (a new dict; the input is not modified)."""
        h, w = _spatial_size(sample)
        ch, cw = self.size
        if ch > h or cw > w:
            raise ShapeError(f"RandomCrop: crop {ch}x{cw} is larger than the sample's {h}x{w}")
        top = _randint(h - ch, self.generator)
        left = _randint(w - cw, self.generator)
        return crop_sample(sample, top, left, ch, cw)

    def __repr__(self) -> str:
        return f"RandomCrop(size={self.size})"


class CenterCrop:
    """Crop the centred ``size = (height, width)`` window (offset ``(H - h) // 2``, ``(W - w) // 2``).

    Raises:
        ValueError: bad ``size``.
        ShapeError: (on call) the sample is smaller than ``size``.
    """

    def __init__(self, size: Sequence[int]) -> None:
        self.size = _check_size(size, "CenterCrop")

    def __call__(self, sample: Sample) -> Sample:
        """Return the transformed sample (a new dict; the input is not modified)."""
        h, w = _spatial_size(sample)
        ch, cw = self.size
        if ch > h or cw > w:
            raise ShapeError(f"CenterCrop: crop {ch}x{cw} is larger than the sample's {h}x{w}")
        return crop_sample(sample, (h - ch) // 2, (w - cw) // 2, ch, cw)

    def __repr__(self) -> str:
        return f"CenterCrop(size={self.size})"


class _RandomFlip:
    """With probability ``p``, apply the subclass's flip (``_flip``) to a sample."""

    _flip: Callable[[Sample], Sample]

    def __init__(self, p: float = 0.5, generator: torch.Generator | None = None) -> None:
        self.p = _check_p(p, type(self).__name__)
        self.generator = generator

    def __call__(self, sample: Sample) -> Sample:
        """Return the transformed sample (a new dict; the input is not modified)."""
        if float(torch.rand(1, generator=self.generator)) < self.p:
            return self._flip(sample)
        return dict(sample)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(p={self.p})"


class RandomHorizontalFlip(_RandomFlip):
    """With probability ``p``, apply :func:`hflip_sample` (flow x, ``cx`` and poses follow).

    Args:
        p: flip probability in [0, 1].
        generator: CPU generator (``None``: torch's global RNG).
    """

    _flip = staticmethod(hflip_sample)


class RandomVerticalFlip(_RandomFlip):
    """With probability ``p``, apply :func:`vflip_sample` (flow y, ``cy`` and poses follow).

    Args:
        p: flip probability in [0, 1].
        generator: CPU generator (``None``: torch's global RNG).
    """

    _flip = staticmethod(vflip_sample)


class Compose:
    """Apply ``transforms`` in order.

    Raises:
        TypeError: if an entry is not callable.
    """

    def __init__(self, transforms: Sequence[Callable[[Sample], Sample]]) -> None:
        self.transforms = list(transforms)
        for i, t in enumerate(self.transforms):
            if not callable(t):
                raise TypeError(f"Compose: transform {i} ({t!r}) is not callable")

    def __call__(self, sample: Sample) -> Sample:
        """Return the transformed sample (a new dict; the input is not modified)."""
        for t in self.transforms:
            sample = t(sample)
        return sample

    def __repr__(self) -> str:
        return f"Compose({self.transforms!r})"
