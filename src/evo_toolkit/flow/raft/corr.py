"""All-pairs correlation pyramid and windowed lookup (RAFT, Teed & Deng, ECCV 2020).

The correlation of every 1/8-resolution feature vector of the first map with every vector of the second
map is stored as a 4D volume and average-pooled over the second map's dimensions into ``num_levels``
levels. At each refinement step a ``(2r+1) x (2r+1)`` window around the current correspondence is
bilinearly sampled from every level.

Three lookup implementations give the same values (to float rounding):

* ``"auto"`` (E-RAFT's default): on CPU, for float32 inputs that need no gradient (inference), a numba
  kernel (:mod:`._corr_numba`) that samples each window from one integer patch, separably, and writes
  the output layout directly: ~4-6x faster than ``grid_sample`` on a 2-core CPU (60x80 queries, r=4:
  6.6 against 26 ms), outputs within ~2e-5 of it. Elsewhere (CUDA, autograd, other dtypes, no numba or
  ``EVO_TOOLKIT_NUMBA=0``) it is ``"grid_sample"``.
* ``"grid_sample"`` (:func:`corr_lookup`'s default): the reference formulation,
  ``F.grid_sample(align_corners=True)`` with zero padding on each level, one sample (four reads) per
  window cell.
* ``"gather"``: all window cells of one query share the same sub-pixel fraction, so this path gathers the
  integer ``(2r+2) x (2r+2)`` patch once and interpolates it separably (zero outside the map, as zero
  padding). Fewer reads, but more small kernels: on CPU (torch 2.13, 1 thread) it measured ~1.2-1.5x
  *slower* than ``grid_sample`` (``benchmarks/bench_flow.py``), so it is not the default.

Window ordering follows the reference: output channel ``level * (2r+1)**2 + i * (2r+1) + j`` holds the
sample at ``(x + i - r, y + j - r)``, i.e. the *first* window index offsets x (the reference builds the
offsets with ij-indexed ``meshgrid(dy, dx)`` and adds them to (x, y)). The first motion-encoder
convolution's weights depend on this order.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F

from evo_toolkit.utils import numba_pool
from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.errors import ShapeError

LookupImpl = Literal["auto", "gather", "grid_sample"]
LOOKUP_IMPLS = ("auto", "gather", "grid_sample")


def coords_grid(
    batch: int,
    height: int,
    width: int,
    device: torch.device | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Pixel coordinate grid.

    Args:
        batch: batch size B.
        height: H.
        width: W.
        device: device of the grid.
        dtype: floating dtype of the grid.

    Returns:
        (B, 2, H, W) tensor; channel 0 is x (column index), channel 1 is y (row index), in pixels.
    """
    ys = torch.arange(height, device=device, dtype=dtype)
    xs = torch.arange(width, device=device, dtype=dtype)
    grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([grid_x, grid_y], dim=0).unsqueeze(0).expand(batch, 2, height, width).clone()


def bilinear_sampler(img: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    """Sample ``img`` at pixel coordinates with ``grid_sample(align_corners=True)`` and zero padding.

    Args:
        img: (N, C, H, W) with H, W >= 2 (a 1-pixel dimension would divide by zero).
        coords: (N, h, w, 2) pixel coordinates (x, y).

    Returns:
        (N, C, h, w) samples.
    """
    height, width = img.shape[-2:]
    if height < 2 or width < 2:
        raise ShapeError(f"bilinear_sampler: img must be at least 2x2 pixels, got {height}x{width}")
    x, y = coords.unbind(-1)
    grid = torch.stack([2.0 * x / (width - 1) - 1.0, 2.0 * y / (height - 1) - 1.0], dim=-1)
    return F.grid_sample(img, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def all_pairs_correlation(fmap1: torch.Tensor, fmap2: torch.Tensor) -> torch.Tensor:
    """Dot product of every feature vector pair, divided by sqrt(D).

    Args:
        fmap1: (B, D, H, W).
        fmap2: (B, D, H, W).

    Returns:
        (B * H * W, 1, H, W): row ``b*H*W + y1*W + x1`` is the correlation of pixel (x1, y1) of ``fmap1``
        with all of ``fmap2``.
    """
    check_shape(fmap1, "B D H W", "fmap1")
    if fmap1.shape != fmap2.shape:
        raise ShapeError(f"fmap2 must have the shape of fmap1 {tuple(fmap1.shape)}, got {tuple(fmap2.shape)}")
    b, d, h, w = fmap1.shape
    root = math.sqrt(d)
    left = fmap1.reshape(b, d, h * w).transpose(1, 2)
    if root.is_integer() and math.log2(root).is_integer():
        # a power-of-two divisor (D = 256: 16) is exact on either side of the product: scaling the
        # (B, HW, D) features gives the same bits as scaling the (B, HW, HW) volume, at a fraction of the
        # memory traffic
        return torch.matmul(left / root, fmap2.reshape(b, d, h * w)).reshape(b * h * w, 1, h, w)
    corr = torch.matmul(left, fmap2.reshape(b, d, h * w))
    return corr.div_(root).reshape(b * h * w, 1, h, w)


def build_corr_pyramid(fmap1: torch.Tensor, fmap2: torch.Tensor, num_levels: int = 4) -> list[torch.Tensor]:
    """Correlation volume and its 2x2 average-pooled levels (pooled over the second map only).

    Args:
        fmap1: (B, D, H, W) features of the first (older) input.
        fmap2: (B, D, H, W) features of the second (newer) input.
        num_levels: number of pyramid levels (4 in E-RAFT).

    Returns:
        ``num_levels`` tensors of shape (B*H*W, 1, H / 2**l, W / 2**l) (floor division per level).

    Raises:
        ShapeError: if the coarsest level would be smaller than 2 pixels in either dimension (bilinear
            sampling of a 1-pixel map divides by zero and produces NaN).
    """
    if num_levels < 1:
        raise ValueError(f"num_levels must be >= 1, got {num_levels}")
    h, w = fmap1.shape[-2:]
    min_needed = 2 ** num_levels
    if h < min_needed or w < min_needed:
        raise ShapeError(
            f"feature maps of {h}x{w} are too small for a {num_levels}-level correlation pyramid: "
            f"need at least {min_needed}x{min_needed} (coarsest level >= 2x2)"
        )
    corr = all_pairs_correlation(fmap1, fmap2)
    pyramid = [corr]
    for _ in range(num_levels - 1):
        corr = _average_2x2(corr)
        pyramid.append(corr)
    return pyramid


def _average_2x2(x: torch.Tensor) -> torch.Tensor:
    """``F.avg_pool2d(x, 2, stride=2)`` of a (N, 1, H, W) level; without autograd, as two strided adds.

    torch's pooling kernel walks the N one-channel maps one at a time; the same average as the sum of
    the two rows of each 2x2 block, then of its two columns, times 1/4, took 0.96 ms instead of 4.9 ms
    for E-RAFT's second level at 480x640 (4800 maps of 30x40, 2 cores). Values differ from the pooling
    kernel's only by float rounding (within 2.4e-7 measured). Odd sizes drop the last row / column, as
    the pooling does.
    """
    n, c, h, w = x.shape
    if (torch.is_grad_enabled() and x.requires_grad) or c != 1 or h < 2 or w < 2:
        return F.avg_pool2d(x, 2, stride=2)
    blocks = x[:, 0, : h - h % 2, : w - w % 2].reshape(n, h // 2, 2, w // 2, 2)
    rows = blocks[:, :, 0] + blocks[:, :, 1]  # (N, H/2, W/2, 2)
    return torch.add(rows[..., 0], rows[..., 1]).mul_(0.25).unsqueeze(1)


def _window_offsets(radius: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """(2r+1, 2r+1, 2) offsets; [i, j] = (i - r, j - r) added to (x, y) (the reference ordering)."""
    d = torch.arange(-radius, radius + 1, device=device, dtype=dtype)
    first, second = torch.meshgrid(d, d, indexing="ij")
    return torch.stack([first, second], dim=-1)


def _lookup_level_grid_sample(corr: torch.Tensor, centers: torch.Tensor, radius: int) -> torch.Tensor:
    """(N, 1, Hl, Wl), (N, 2) -> (N, (2r+1)**2) with grid_sample."""
    k = 2 * radius + 1
    offsets = _window_offsets(radius, centers.device, centers.dtype).view(1, k, k, 2)
    coords = centers.view(-1, 1, 1, 2) + offsets
    return bilinear_sampler(corr, coords).view(corr.shape[0], k * k)


def _lookup_level_gather(corr: torch.Tensor, centers: torch.Tensor, radius: int) -> torch.Tensor:
    """(N, 1, Hl, Wl), (N, 2) -> (N, (2r+1)**2) by one integer-patch gather and separable interpolation."""
    n, _, hl, wl = corr.shape
    k = 2 * radius + 1
    x, y = centers[:, 0], centers[:, 1]
    x0 = torch.floor(x)
    y0 = torch.floor(y)
    fx = (x - x0).unsqueeze(1).unsqueeze(1)  # (N, 1, 1)
    fy = (y - y0).unsqueeze(1).unsqueeze(1)
    steps = torch.arange(-radius, radius + 2, device=corr.device)
    cols = x0.long().unsqueeze(1) + steps  # (N, k+1)
    rows = y0.long().unsqueeze(1) + steps
    col_ok = (cols >= 0) & (cols < wl)
    row_ok = (rows >= 0) & (rows < hl)
    idx = rows.clamp(0, hl - 1).unsqueeze(2) * wl + cols.clamp(0, wl - 1).unsqueeze(1)  # (N, k+1, k+1)
    ok = row_ok.unsqueeze(2) & col_ok.unsqueeze(1)
    patch = torch.gather(corr.reshape(n, hl * wl), 1, idx.reshape(n, -1)).view(n, k + 1, k + 1)
    patch = patch * ok.to(patch.dtype)  # zero padding outside the map
    # patch[n, row, col]; interpolate along x (cols), then y (rows).
    along_x = patch[:, :, :-1] * (1 - fx) + patch[:, :, 1:] * fx  # (N, k+1 rows, k cols)
    window = along_x[:, :-1, :] * (1 - fy) + along_x[:, 1:, :] * fy  # (N, k rows (y), k cols (x))
    # Reference order: first index offsets x, second offsets y.
    return window.transpose(1, 2).reshape(n, k * k)


def _lookup_kernel() -> ModuleType | None:
    """The numba lookup module (imported on first use); ``None`` without numba or with EVO_TOOLKIT_NUMBA=0."""
    return numba_pool.kernel_module("evo_toolkit.flow.raft._corr_numba") if numba_pool.enabled() else None


def _applicable_kernel(pyramid: list[torch.Tensor], coords: torch.Tensor) -> ModuleType | None:
    """The kernel ``"auto"`` takes (CPU float32 tensors, no gradient needed, numba available), else ``None``.

    Not while ``torch.jit`` traces or ``torch.compile`` captures the forward: the kernel is no torch op.
    """
    if torch.jit.is_tracing() or torch.jit.is_scripting() or torch.compiler.is_compiling():
        return None
    tensors = [*pyramid, coords]
    if any(t.device.type != "cpu" or t.dtype != torch.float32 for t in tensors):
        return None
    if torch.is_grad_enabled() and any(t.requires_grad for t in tensors):
        return None
    return _lookup_kernel()


def _lookup_numba(
    kernel: ModuleType, pyramid: list[torch.Tensor], coords: torch.Tensor, radius: int
) -> torch.Tensor:
    """:func:`corr_lookup` by the numba ``kernel`` module: (B, L * (2r+1)^2, H, W) float32."""
    b, _, h, w = coords.shape
    n = b * h * w
    levels = tuple(p.detach().reshape(n, p.shape[-2], p.shape[-1]).contiguous().numpy() for p in pyramid)
    xy = coords.detach().to(torch.float32)
    cx, cy = (xy[:, i].reshape(n).contiguous().numpy() for i in (0, 1))
    out = np.empty(b * len(pyramid) * (2 * radius + 1) ** 2 * h * w, dtype=np.float32)
    nt = min(numba_pool.torch_threads(), max(1, n // 256))  # blocks of 256 queries per task
    with numba_pool.parallel_region(nt) as parallel:
        lookup = kernel.lookup_parallel if parallel else kernel.lookup_serial
        lookup(levels, cx, cy, int(radius), h * w, out)
    return torch.from_numpy(out).view(b, -1, h, w)


def corr_lookup(
    pyramid: list[torch.Tensor], coords: torch.Tensor, radius: int = 4, impl: LookupImpl = "grid_sample"
) -> torch.Tensor:
    """Sample a ``(2r+1)^2`` window around ``coords`` from every pyramid level.

    Args:
        pyramid: output of :func:`build_corr_pyramid` for a (B, D, H, W) feature map.
        coords: (B, 2, H, W) current correspondences in level-0 pixels (x, y).
        radius: window radius r (4 in E-RAFT).
        impl: ``"grid_sample"`` (default, the reference formulation), ``"gather"`` or ``"auto"`` (the
            numba kernel where it applies, else ``"grid_sample"``; see the module notes).

    Returns:
        (B, L * (2r+1)^2, H, W) correlation features, in the pyramid's dtype.
    """
    check_shape(coords, "B 2 H W", "coords")
    b, _, h, w = coords.shape
    if not pyramid or pyramid[0].shape[0] != b * h * w:
        rows = pyramid[0].shape[0] if pyramid else 0
        raise ShapeError(f"coords (B={b}, H={h}, W={w}) do not match a pyramid with {rows} rows (need B*H*W)")
    if radius < 0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    if impl not in LOOKUP_IMPLS:
        raise ValueError(f"impl must be one of {LOOKUP_IMPLS}, got {impl!r}")
    kernel = _applicable_kernel(pyramid, coords) if impl == "auto" else None
    if kernel is not None:
        return _lookup_numba(kernel, pyramid, coords, radius)
    sample = _lookup_level_gather if impl == "gather" else _lookup_level_grid_sample
    centers = coords.permute(0, 2, 3, 1).reshape(b * h * w, 2).to(pyramid[0].dtype)
    out = [sample(corr, centers / 2**level, radius) for level, corr in enumerate(pyramid)]
    return torch.cat(out, dim=1).view(b, h, w, -1).permute(0, 3, 1, 2).contiguous()


class CorrBlock:
    """Correlation pyramid of one input pair plus its lookup (a callable, not an ``nn.Module``: no weights).

    Args:
        fmap1: (B, D, H, W) features of the first input.
        fmap2: (B, D, H, W) features of the second input.
        num_levels: pyramid levels.
        radius: lookup radius.
        impl: lookup implementation, see :func:`corr_lookup`.
    """

    def __init__(
        self,
        fmap1: torch.Tensor,
        fmap2: torch.Tensor,
        num_levels: int = 4,
        radius: int = 4,
        impl: LookupImpl = "grid_sample",
    ) -> None:
        self.num_levels = num_levels
        self.radius = radius
        self.impl = impl
        self.pyramid = build_corr_pyramid(fmap1, fmap2, num_levels)

    def __call__(self, coords: torch.Tensor) -> torch.Tensor:
        """Look up (B, L*(2r+1)^2, H, W) correlation features at ``coords`` (B, 2, H, W)."""
        return corr_lookup(self.pyramid, coords, self.radius, self.impl)
