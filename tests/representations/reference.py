"""Straightforward re-implementations of the reference voxel grids (written from the spec, for tests).

``eraft_dsec_voxel`` follows E-RAFT's ``VoxelGrid.convert`` semantics (8 masked corner passes, each
accumulated with ``index_put_``), ``e2vid_mvsec_voxel`` rpg_e2vid's ``EventSequenceToVoxelGrid_Pytorch``
and ``loop_dsec_voxel`` is a per-event python loop (tiny inputs only).
"""

from __future__ import annotations

import math

import torch


def _normalize_like_eraft(grid: torch.Tensor) -> torch.Tensor:
    mask = torch.nonzero(grid, as_tuple=True)
    if mask[0].numel() > 0:
        mean = grid[mask].mean()
        std = grid[mask].std()
        if std > 0:
            grid[mask] = (grid[mask] - mean) / std
        else:
            grid[mask] = grid[mask] - mean
    return grid


def eraft_dsec_voxel(x, y, t, p, num_bins, height, width, normalize=True):
    """E-RAFT DSEC construction; degenerate time span -> t_norm = 0 (evo_toolkit's documented rule)."""
    c, h, w = num_bins, height, width
    grid = torch.zeros(c * h * w, dtype=torch.float32, device=t.device)
    if t.numel() == 0:
        return grid.view(c, h, w)
    x = x.to(torch.float32)
    y = y.to(torch.float32)
    tt = (t - t[0]).to(torch.float32)
    if float(tt[-1]) == 0.0:
        t_norm = torch.zeros_like(tt)
    else:
        tt = tt / tt[-1]
        t_norm = (c - 1) * (tt - tt[0]) / (tt[-1] - tt[0])
    x0, y0, t0 = x.int(), y.int(), t_norm.int()
    value = p.to(torch.float32)
    for xlim in (x0, x0 + 1):
        for ylim in (y0, y0 + 1):
            for tlim in (t0, t0 + 1):
                mask = (xlim < w) & (xlim >= 0) & (ylim < h) & (ylim >= 0) & (tlim >= 0) & (tlim < c)
                wx, wy, wt = 1 - (xlim - x).abs(), 1 - (ylim - y).abs(), 1 - (tlim - t_norm).abs()
                weights = value * wx * wy * wt
                index = h * w * tlim.long() + w * ylim.long() + xlim.long()
                grid.index_put_((index[mask],), weights[mask], accumulate=True)
    grid = grid.view(c, h, w)
    return _normalize_like_eraft(grid) if normalize else grid


def e2vid_mvsec_voxel(x, y, t, p, num_bins, height, width, normalize=True):
    """rpg_e2vid / E-RAFT MVSEC construction (float64 time, integer pixels, linear in time)."""
    c, h, w = num_bins, height, width
    grid = torch.zeros(c * h * w, dtype=torch.float32, device=t.device)
    if t.numel() == 0:
        return grid.view(c, h, w)
    ts = t.to(torch.float64)
    delta = ts[-1] - ts[0]
    if delta == 0:
        delta = 1.0
    ts = (c - 1) * (ts - ts[0]) / delta
    xs, ys = x.long(), y.long()
    pols = p.to(torch.float32)
    tis = torch.floor(ts)
    dts = ts - tis
    left, right = pols * (1.0 - dts.float()), pols * dts.float()
    ok = (tis < c) & (tis >= 0)
    grid.index_add_(0, (xs + ys * w + tis.long() * w * h)[ok], left[ok])
    ok = ((tis + 1) < c) & (tis >= 0)
    grid.index_add_(0, (xs + ys * w + (tis.long() + 1) * w * h)[ok], right[ok])
    grid = grid.view(c, h, w)
    return _normalize_like_eraft(grid) if normalize else grid


def loop_dsec_voxel(x, y, t, p, num_bins, height, width):
    """Per-event python loop, un-normalised, float64 arithmetic (for hand-sized inputs)."""
    c, h, w = num_bins, height, width
    grid = [[[0.0] * w for _ in range(h)] for _ in range(c)]
    xs, ys, ts, ps = x.tolist(), y.tolist(), t.tolist(), p.tolist()
    if not ts:
        return torch.tensor(grid)
    span = ts[-1] - ts[0]
    for xe, ye, te, pe in zip(xs, ys, ts, ps):
        tn = 0.0 if span == 0 else (c - 1) * (te - ts[0]) / span
        x0, y0, t0 = math.trunc(xe), math.trunc(ye), math.trunc(tn)
        for xl in (x0, x0 + 1):
            for yl in (y0, y0 + 1):
                for tl in (t0, t0 + 1):
                    if 0 <= xl < w and 0 <= yl < h and 0 <= tl < c:
                        grid[tl][yl][xl] += pe * (1 - abs(xl - xe)) * (1 - abs(yl - ye)) * (1 - abs(tl - tn))
    return torch.tensor(grid, dtype=torch.float64)
