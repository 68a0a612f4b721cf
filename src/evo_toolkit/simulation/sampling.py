"""Adaptive render sampling: render only as often as the image actually changes.

The fixed path renders every ``1 / render_rate_hz`` (1 ms at the thesis' 1 kHz). vid2e instead
upsamples a video adaptively, so that no pixel moves more than about one pixel between two samples,
and lets the event simulator interpolate log intensity linearly in between. We have the exact
geometry, so the schedule is computed rather than estimated:

* The candidates are the fixed grid ``renderer.render_timestamps_us`` (a schedule is always a subset
  of the fixed-rate samples, so the two paths can be compared sample for sample).
* For each ground-truth interval ``[t_i, t_{i+1}]`` the pixels of GT frame ``i`` (every
  ``pixel_stride``-th pixel, back-projected with frame ``i``'s exact depth) and of GT frame ``i + 1``
  are re-projected into the camera at every candidate time (poses from the analytic trajectory).
* From a chosen sample ``s`` the next one is the last candidate ``e`` for which every point in view
  stayed within ``max_displacement_px`` of its position at ``s`` at every candidate in ``(s, e]``, and
  the linear interpolation of the global lighting gain (log units) between ``s`` and ``e`` is off by
  at most ``max_log_gain_error`` (flicker, the lighting switch). At least one candidate is always
  advanced, so a motion faster than the bound per candidate step falls back to the fixed grid there.
* Every ground-truth timestamp is a sample, and for presets with temporally correlated sensor noise
  (``low_light``) consecutive samples are at most the noise correlation time apart.

Key frames: with ``keyframe_displacement_px`` (:class:`SimulatorSettings` of the writer) only a
coarser adaptive schedule is rendered and the samples in between are re-projected from the two
bracketing key frames with their exact depth (:class:`KeyframeReprojector`), which is what makes a
CPU write many more sequences per hour (rendering is the cost).

Cost: the schedule needs the depth of the GT frames (rendered for the ground truth anyway) and
``O(candidates x points)`` re-projections, negligible against rendering.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from evo_toolkit.geometry.pinhole import backproject_depth, project_points
from evo_toolkit.geometry.se3 import pose_inverse
from evo_toolkit.utils.errors import SimulatorInputError

if TYPE_CHECKING:  # pragma: no cover
    from evo_toolkit.simulation.sequence import SequenceRenderer

__all__ = ["KeyframeReprojector", "adaptive_render_timestamps", "schedule_displacements"]

_MAX_POINTS = 1_200


def _pixel_stride(height: int, width: int) -> int:
    """Stride that keeps about :data:`_MAX_POINTS` points per frame (4 at 120x160)."""
    return max(1, int(math.floor(math.sqrt(height * width / _MAX_POINTS))))


def _frame_points(depth: torch.Tensor, intrinsics: torch.Tensor, stride: int) -> torch.Tensor:
    """``(N, 3)`` float64 camera-frame points of the valid (finite, positive) depth pixels."""
    pts = backproject_depth(depth.to(torch.float64), intrinsics.to(torch.float64))[::stride, ::stride]
    z = pts[..., 2]
    keep = torch.isfinite(z) & (z > 1e-3)
    return pts[keep]


def _track(
    points_cam: torch.Tensor,
    T_world_ref: torch.Tensor,  # noqa: N803
    poses: torch.Tensor,
    intrinsics: torch.Tensor,
    height: int,
    width: int,
) -> torch.Tensor:
    """Pixel positions ``(C, N, 2)`` of points given in the reference camera, seen from ``poses`` (C, 4, 4).

    A point that is behind the camera or outside the image (``u`` in ``[0, W-1]``, ``v`` in
    ``[0, H-1]``) at a candidate gets NaN there (see :func:`_max_displacement`).
    """
    T_c_ref = pose_inverse(poses) @ T_world_ref  # (C, 4, 4)
    p = torch.einsum("cij,nj->cni", T_c_ref[:, :3, :3], points_cam) + T_c_ref[:, None, :3, 3]  # (C, N, 3)
    uv = project_points(p, intrinsics.to(p.dtype))
    u, v = uv.unbind(-1)
    inside = (p[..., 2] > 1e-3) & (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
    return torch.where(inside[..., None], uv, torch.full_like(uv, float("nan")))


def _max_displacement(tracks: list[torch.Tensor], s: int, stop: int) -> torch.Tensor:
    """``(stop - s - 1,)``: for each candidate ``j`` in ``(s, stop)``, the largest move since ``s``.

    Over the tracked points that are in view both at ``s`` and at ``j``. A point that leaves the
    view is bounded by its moves while it is still in view (at the candidates before it leaves), and
    the many points that stay in view bound the step as well.
    """
    out = torch.zeros(stop - s - 1, dtype=torch.float64)
    for tr in tracks:
        a = tr[s][None]  # (1, N, 2)
        b = tr[s + 1 : stop]  # (k, N, 2)
        both = torch.isfinite(a[..., 0]) & torch.isfinite(b[..., 0])
        d = torch.where(both, (b - a).norm(dim=-1), torch.zeros_like(b[..., 0]))
        if d.numel():
            out = torch.maximum(out, d.amax(dim=-1))
    return out


def _interpolation_error(values: torch.Tensor, times: torch.Tensor, s: int, stop: int) -> torch.Tensor:
    """Linear-interpolation error ``(stop - s - 1,)`` of ``values`` for each end ``e`` in ``(s, stop)``.

    The largest deviation of ``values`` from the straight line between ``s`` and ``e`` at the samples
    in between: the error of the event simulator's linear interpolation.
    """
    v = values[s:stop]
    t = (times[s:stop] - times[s]).to(torch.float64)
    k = len(v) - 1
    if k < 1:
        return torch.zeros(0, dtype=torch.float64)
    e_t = t[1:, None]  # (k, 1) end times
    frac = (t[None, :] / e_t).clamp(max=1.0)  # (k, k+1)
    line = v[0] + (v[1:, None] - v[0]) * frac
    err = (v[None, :] - line).abs()
    inside = torch.arange(k + 1)[None, :] <= torch.arange(1, k + 1)[:, None]
    return torch.where(inside, err, torch.zeros_like(err)).amax(dim=-1)


def adaptive_render_timestamps(
    renderer: SequenceRenderer,
    max_displacement_px: float = 1.0,
    max_log_gain_error: float = 0.01,
) -> torch.Tensor:
    """Render times (µs) of a sequence such that no pixel moves more than ``max_displacement_px``.

    See the module docstring for the construction (vid2e's adaptive upsampling criterion, computed
    from the exact depth and poses).

    Args:
        renderer: the sequence; its fixed grid ``render_timestamps_us`` holds the candidates and its
            ground-truth timestamps are always kept.
        max_displacement_px: largest image-plane displacement of any tracked point between two
            consecutive samples, pixels (vid2e: about 1).
        max_log_gain_error: largest error of the linear interpolation of the global lighting gain
            (log-intensity units) between two samples (flicker, the lighting switch); default 1/15 of
            the thesis' smallest contrast threshold 0.15.

    Returns:
        ``(M,)`` int64 sorted render timestamps (µs), a subset of ``renderer.render_timestamps_us``
        containing every ground-truth timestamp.

    Raises:
        SimulatorInputError: for a non-positive bound, or ground-truth timestamps that are not on the
            render grid.
    """
    if not (max_displacement_px > 0 and math.isfinite(max_displacement_px)):
        raise SimulatorInputError(
            f"adaptive sampling: max_displacement_px must be a positive number, got {max_displacement_px}"
        )
    if not (max_log_gain_error > 0 and math.isfinite(max_log_gain_error)):
        raise SimulatorInputError(
            f"adaptive sampling: max_log_gain_error must be a positive number, got {max_log_gain_error}"
        )
    grid = torch.as_tensor(renderer.render_timestamps_us, dtype=torch.int64)
    gt = torch.as_tensor(renderer.gt_timestamps_us, dtype=torch.int64)
    gt_idx = torch.searchsorted(grid, gt)
    if bool((gt_idx >= len(grid)).any()) or not torch.equal(grid[gt_idx.clamp(max=len(grid) - 1)], gt):
        raise SimulatorInputError(
            "adaptive sampling: the ground-truth timestamps must lie on the render grid "
            "(render_rate_hz must be a multiple of gt_rate_hz)"
        )
    spec = renderer.spec
    intr = renderer.camera.as_vector().to(torch.float64)
    stride = _pixel_stride(spec.height, spec.width)
    max_step_us = _noise_correlation_us(renderer)
    log_gain = torch.tensor(
        [math.log(max(renderer.lighting.gain_factor(int(t)), 1e-12)) for t in grid.tolist()],
        dtype=torch.float64,
    )
    chosen = [int(grid[0])]
    for i in range(len(gt) - 1):
        a, b = int(gt_idx[i]), int(gt_idx[i + 1])
        cand = grid[a : b + 1]
        poses = renderer.trajectory.pose(cand).to(torch.float64)
        tracks = []
        for end, k in ((0, i), (-1, i + 1)):
            depth = renderer.depth(int(gt[k])).cpu()
            pts = _frame_points(depth, intr, stride)
            if len(pts):
                tracks.append(_track(pts, poses[end], poses, intr, spec.height, spec.width))
        lg = log_gain[a : b + 1]
        s = 0
        while s < len(cand) - 1:
            # grow the look-ahead window until the bound is broken or the interval ends
            window = 8
            while True:
                stop = min(s + 1 + window, len(cand))
                disp = _max_displacement(tracks, s, stop)
                gain_err = _interpolation_error(lg, cand, s, stop)
                dt = cand[s + 1 : stop] - cand[s]
                ok = (disp <= max_displacement_px) & (gain_err <= max_log_gain_error)
                if max_step_us is not None:
                    ok &= dt <= max_step_us
                bad = torch.nonzero(~ok).flatten()
                if len(bad) or stop == len(cand):
                    break
                window *= 2
            first_bad = int(bad[0]) if len(bad) else stop - s - 1
            s = s + max(first_bad, 1)  # first_bad candidates after s are within the bound
            chosen.append(int(cand[s]))
    return torch.tensor(sorted(set(chosen)), dtype=torch.int64)


def _noise_correlation_us(renderer: SequenceRenderer) -> int | None:
    """Correlation time of the preset's sensor noise (µs), or ``None`` for noiseless presets."""
    state = renderer.lighting.at(int(renderer.gt_timestamps_us[0]))
    if not state.has_noise:
        return None
    return max(int(state.noise_tau_us), 1)


def schedule_displacements(renderer: SequenceRenderer, timestamps_us: torch.Tensor) -> torch.Tensor:
    """Largest displacement (px) of any pixel between consecutive samples of a schedule.

    Each pair of consecutive samples is measured with the exact depth rendered at the earlier
    sample (every pixel, not the strided subset of the schedule's construction), so it is an
    independent check of :func:`adaptive_render_timestamps`' bound.

    Args:
        renderer: the sequence.
        timestamps_us: ``(M,)`` sorted render timestamps (µs).

    Returns:
        ``(M - 1,)`` float64 pixels.
    """
    ts = torch.as_tensor(timestamps_us, dtype=torch.int64)
    intr = renderer.camera.as_vector().to(torch.float64)
    out = torch.zeros(max(len(ts) - 1, 0), dtype=torch.float64)
    poses = renderer.trajectory.pose(ts).to(torch.float64)
    for k in range(len(ts) - 1):
        pts = _frame_points(renderer.depth(int(ts[k])).cpu(), intr, 1)
        if not len(pts):
            continue
        tr = _track(pts, poses[k], poses[k : k + 2], intr, renderer.spec.height, renderer.spec.width)
        d = torch.nan_to_num((tr[1] - tr[0]).norm(dim=-1), nan=0.0)
        out[k] = d.max()
    return out


class KeyframeReprojector:
    """Intensity images at any time from the two bracketing rendered key frames (depth + pose).

    For a sample at ``t`` between key frames ``k0 < t < k1``, each key frame is backward-warped into
    the exact camera of ``t`` (the analytic trajectory) and the two are blended with weights
    ``(k1 - t) / (k1 - k0)`` and ``(t - k0) / (k1 - k0)``, so the sequence passes exactly through
    the key frames. The target pixel's depth is found by a short fixed-point iteration: start from
    the key frame's depth at the same pixel, project into the key frame, read the depth there,
    re-express that surface point in the target camera, once. The warped image is
    scaled by the ratio of the lighting gains (flicker, switch) and clipped to [0, 1].

    Limits (it is a cheap substitute for rendering, used between key frames a few pixels apart):
    disocclusions take whichever key frame sees the point, weighted by time; pixels that leave a
    key frame fall back to that key frame's value at the same pixel; textures are resampled
    bilinearly; the renderer's per-sample sensor noise is the key frames' noise, moved.

    Args:
        renderer: the sequence (its cache holds the two key frames while they are used).
        keyframes_us: ``(K,)`` sorted key-frame timestamps (µs) that are rendered.
    """

    def __init__(self, renderer: SequenceRenderer, keyframes_us: torch.Tensor) -> None:
        self.renderer = renderer
        self.keyframes_us = torch.as_tensor(keyframes_us, dtype=torch.int64)
        self._keys = set(self.keyframes_us.tolist())
        h, w = renderer.spec.height, renderer.spec.width
        self.h, self.w = h, w
        fx, fy, cx, cy = (float(v) for v in renderer.camera.as_vector())
        self.k = (fx, fy, cx, cy)
        v, u = torch.meshgrid(
            torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij"
        )
        self.rays = torch.stack([(u - cx) / fx, (v - cy) / fy, torch.ones_like(u)], 0)  # (3, H, W)

    def image(self, t_us: int) -> torch.Tensor:
        """``(H, W)`` float32 intensity in [0, 1] at ``t_us`` (rendered if ``t_us`` is a key frame)."""
        t_us = int(t_us)
        if t_us in self._keys:
            return self.renderer.render_image(t_us).float().cpu()
        i = int(torch.searchsorted(self.keyframes_us, torch.tensor(t_us)))
        if i == 0 or i >= len(self.keyframes_us):
            raise SimulatorInputError(
                f"reprojection: t = {t_us} us is outside the key frames "
                f"[{int(self.keyframes_us[0])}, {int(self.keyframes_us[-1])}] us"
            )
        k0, k1 = int(self.keyframes_us[i - 1]), int(self.keyframes_us[i])
        s = (t_us - k0) / (k1 - k0)
        T_w_t = self.renderer.pose(t_us).to(torch.float64)
        out = torch.zeros(self.h, self.w, dtype=torch.float32)
        gain_t = self.renderer.lighting.gain_factor(t_us)
        for k, weight in ((k0, 1.0 - s), (k1, s)):
            img = self.renderer.render_image(k).float().cpu()
            depth = self.renderer.depth(k).float().cpu()
            T_k_t = (pose_inverse(self.renderer.pose(k).to(torch.float64)) @ T_w_t).to(torch.float32)
            warped = self._warp(img, depth, T_k_t)
            gain_k = self.renderer.lighting.gain_factor(k)
            out += weight * warped * (gain_t / max(gain_k, 1e-12))
        return out.clamp(0.0, 1.0)

    def render_images(self, timestamps_us: torch.Tensor | list[int]) -> torch.Tensor:
        """``(T, H, W)`` float32 images at ``timestamps_us``.

        The interface of :meth:`SequenceRenderer.render_images`, which the event writer reads.
        """
        ts = torch.as_tensor(timestamps_us, dtype=torch.int64).reshape(-1).tolist()
        if not ts:
            return torch.zeros(0, self.h, self.w)
        return torch.stack([self.image(t) for t in ts])

    def _project(self, T: torch.Tensor, pts: torch.Tensor) -> tuple[torch.Tensor, ...]:  # noqa: N803
        """Transform ``(3, N)`` points by ``T`` ``(4, 4)`` and project: ``u, v, z`` each ``(N,)``."""
        fx, fy, cx, cy = self.k
        x = T[:3, :3] @ pts + T[:3, 3:4]
        zs = x[2].clamp_min(1e-6)
        return fx * x[0] / zs + cx, fy * x[1] / zs + cy, x[2]

    def _sample(self, image: torch.Tensor, u: torch.Tensor, v: torch.Tensor, mode: str) -> torch.Tensor:
        """``(N,)`` values of the ``(H, W)`` ``image`` at pixels ``(u, v)`` (``mode`` sampling, border)."""
        gx = 2.0 * u / max(self.w - 1, 1) - 1.0
        gy = 2.0 * v / max(self.h - 1, 1) - 1.0
        grid = torch.stack([gx, gy], -1).reshape(1, self.h, self.w, 2)
        return F.grid_sample(
            image.reshape(1, 1, self.h, self.w), grid, mode=mode, padding_mode="border", align_corners=True
        ).reshape(-1)

    def _warp(self, img: torch.Tensor, depth: torch.Tensor, T_k_t: torch.Tensor) -> torch.Tensor:  # noqa: N803
        """Sample key-frame ``img`` at the projections of the target pixels (fixed-point depth)."""
        fx, fy, cx, cy = self.k
        rays = self.rays.reshape(3, -1)
        finite = torch.isfinite(depth) & (depth > 0)
        dsafe = torch.where(finite, depth, torch.ones_like(depth)).reshape(-1)
        T_t_k = pose_inverse(T_k_t)
        z_t = dsafe  # target depth guess: the key frame's depth at the same pixel
        # one fixed-point step: the key-frame surface point the guess lands on, seen from the target
        u, v, _ = self._project(T_k_t, rays * z_t)
        d_k = self._sample(dsafe, u, v, "nearest")
        pk = torch.stack([(u - cx) / fx, (v - cy) / fy, torch.ones_like(u)], 0) * d_k
        z_new = (T_t_k[2:3, :3] @ pk + T_t_k[2:3, 3:4])[0]
        z_t = torch.where(z_new > 1e-3, z_new, z_t)
        u, v, z = self._project(T_k_t, rays * z_t)
        inside = (z > 1e-6) & (u >= 0) & (u <= self.w - 1) & (v >= 0) & (v <= self.h - 1)
        sampled = self._sample(img, u, v, "bilinear")
        return torch.where(inside, sampled, img.reshape(-1)).reshape(self.h, self.w)
