"""The statistics of the non-zero voxel normalisation, in one fixed summation order.

Both the torch path and the CPU kernel normalise a grid with the same ``mean`` and ``std``; this
module defines them so that the two compute them bit for bit alike, whatever the thread count:

* A grid ``(C, H, W)`` is taken time bin by time bin (its ``C`` *slabs* of ``P = H * W`` voxels).
* In a slab, voxel ``i`` goes to lane ``i % LANES``. Each lane sums its voxels, and their squares,
  in float64 in index order; the slab's sum is then the lanes' sum in lane order. A float32 value's
  square is exact in float64, so an FMA or a separate multiply give the same terms.
* The grid's sums are the slabs' sums in bin order, its count the number of non-zero voxels.
* ``mean = S / n`` and ``var = (Q - S * (S / n)) / (n - 1)`` (unbiased) in float64, then both are
  rounded to the grid's dtype; ``std`` is ``sqrt(var)``, replaced by 1 where it is not > 0 (a single
  non-zero voxel, a constant grid, or an empty one).

The lanes keep the kernel vectorised. The one-pass variance is exact to about ``1e-14 * (1 +
mean**2 / var)`` relative: far below float32 rounding unless the non-zero values sit within
~1e-3 of their own spread of a common offset (``|mean| > 1e3 * std``), which event grids do not.
On CPU the torch path reproduces the order with ``cumsum`` (sequential along its dimension in
ATen's CPU kernel); on other devices it sums the lanes with ``Tensor.sum`` (float64, another order).
"""

from __future__ import annotations

import torch

LANES = 8
"""Interleaved float64 accumulators per slab (voxel ``i`` of a slab goes to lane ``i % LANES``)."""

_ROWS_PER_STEP = 1 << 22
"""Voxels per step of :func:`slab_sums_torch` (bounds its float64 temporaries to ~100 MB)."""


def _sequential_sum(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Sum along ``dim`` in index order on CPU (``cumsum``'s last element), ``Tensor.sum`` elsewhere."""
    if x.device.type == "cpu":
        return x.cumsum(dim).select(dim, -1)
    return x.sum(dim)


def slab_sums_torch(slabs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-slab non-zero count, float64 sum and float64 sum of squares, in the module's order.

    Args:
        slabs: ``(S, P)`` floating tensor, one slab (time bin of a grid) per row.

    Returns:
        ``(S,)`` int64 counts, ``(S,)`` float64 sums, ``(S,)`` float64 sums of squares.
    """
    s_rows, p = slabs.shape
    counts = (slabs != 0).sum(dim=1)
    sums = torch.zeros(s_rows, dtype=torch.float64, device=slabs.device)
    squares = torch.zeros_like(sums)
    pad = (-p) % LANES
    step = max(1, _ROWS_PER_STEP // max(p, 1))
    for r0 in range(0, s_rows, step):
        u = slabs[r0 : r0 + step].to(torch.float64)
        if pad:
            u = torch.nn.functional.pad(u, (0, pad))  # +0.0 terms at the end of lanes change no sum
        u = u.view(u.shape[0], -1, LANES)
        sums[r0 : r0 + step] = _sequential_sum(_sequential_sum(u, 1), 1)
        squares[r0 : r0 + step] = _sequential_sum(_sequential_sum(u * u, 1), 1)
    return counts, sums, squares


def finish(
    counts: torch.Tensor, sums: torch.Tensor, squares: torch.Tensor, num_grids: int, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor]:
    """Each grid's ``mean`` and ``std`` (``(B, 1)``, ``dtype``) from its slabs' statistics.

    Args:
        counts: ``(B * C,)`` int64 non-zero voxels per slab.
        sums: ``(B * C,)`` float64 per-slab sums.
        squares: ``(B * C,)`` float64 per-slab sums of squares.
        num_grids: ``B``.
        dtype: the grids' dtype.
    """
    n = counts.view(num_grids, -1).sum(dim=1, keepdim=True).to(torch.float64)
    s = _sequential_sum(sums.view(num_grids, -1), 1).unsqueeze(1)
    q = _sequential_sum(squares.view(num_grids, -1), 1).unsqueeze(1)
    mean = s / n  # NaN for an empty grid: no voxel is then standardised
    var = (q - s * mean) / (n - 1)
    std = var.sqrt().to(dtype)
    std = torch.where(std > 0, std, torch.ones((), dtype=dtype, device=std.device))  # NaN > 0 is False
    return mean.to(dtype), std
