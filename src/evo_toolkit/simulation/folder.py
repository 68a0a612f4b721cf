"""Events from a TartanAir-v2 trajectory folder (or our simulated layout), streamed frame by frame.

A folder holds ``image_<cam>/000000_<cam>.png ...`` and, for ``upsample="reprojection"``, also
``depth_<cam>/000000_<cam>_depth.png ...`` and ``pose_<cam>.txt`` (``docs/formats.md``
§5; codecs in :mod:`evo_toolkit.formats.tartanair`). Frame times come from ``timestamps_<cam>.txt``
(integer µs, our addition) when present, else ``i / fps_in`` seconds. TartanAir-v2's frame rate is not
stated in its package; ``fps_in = 10`` follows DEVO's TartanAir conversion (``fps.txt`` = 10).

Upsampling in time (vid2e inserts FILM-interpolated frames before running ESIM; we do not ship a
learned interpolator):

* ``"none"``: the frames are fed at their timestamps. The simulator interpolates log intensity
  linearly between samples, so this *is* linear log-intensity upsampling at any rate, in one step.
* ``"linear"``: intermediate samples at ``sample_rate_hz`` whose log intensity is the linear blend
  of the two frames. The events equal ``"none"``'s up to floating-point rounding (crossing times may
  differ by 1 µs; counts can differ only at exact ties); it is slower and kept for comparison and for
  the realism models, whose noise is drawn per sample.
* ``"reprojection"``: intermediate samples synthesised from depth and poses. For a sample at
  ``t = t_i + s (t_{i+1} - t_i)``, the camera pose is interpolated (translation linearly, rotation
  along the geodesic), and each of the two frames is **backward-warped** into that view assuming the
  target pixel has the depth that the *same pixel* has in that frame; the two warped log images are
  blended with weights ``1 - s`` and ``s``, so the synthesised sequence starts and ends exactly at
  the real frames. Limits: (1) the depth of the target pixel is approximated by the frame's depth at
  the same pixel, so near depth discontinuities (and for large inter-frame motion) foreground and
  background are mixed (ghosted edges); (2) static scene and brightness constancy (no moving
  objects, no lighting change other than the blend); (3) pixels that project outside a frame, or
  have no valid depth (<= 0, inf, NaN), fall back to that frame's unwarped value at the same pixel
  (i.e. to linear blending); (4) bilinear sampling of the log image in float32 smooths textures
  slightly; (5) disocclusions are filled by whichever frame sees the point, weighted by time,
  without visibility reasoning. It is a cheap substitute for a frame interpolator, not a renderer:
  for exact intermediate frames render them (``simulation.sequence``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F

from evo_toolkit.events.types import Events
from evo_toolkit.formats import tartanair as ta
from evo_toolkit.geometry.se3 import interpolate_pose, relative_pose
from evo_toolkit.simulation.esim import EventSimulator, SimulatorInputError, _coord_dtype, log_intensity
from evo_toolkit.utils.errors import DataFormatError

__all__ = [
    "FolderFrames",
    "iter_folder_events",
    "simulate_folder",
]

Upsample = Literal["none", "linear", "reprojection"]


class FolderFrames:
    """Index of one camera of a TartanAir-v2 style trajectory folder (no images are loaded here).

    Args:
        folder: the trajectory folder (``.../P000``), holding ``image_<camera>/``.
        camera: camera name, e.g. ``"lcam_front"``.
        fps_in: frame rate used when there is no ``timestamps_<camera>.txt`` (Hz, > 0).
        max_frames: use only the first ``max_frames`` frames (``None``: all).

    Attributes:
        timestamps_us: ``(N,)`` int64 frame times (µs).
        image_paths: the N image files, in frame order.

    Raises:
        FileNotFoundError: no image folder, or a missing frame in the numbering.
        DataFormatError: fewer than 2 frames, or a timestamp file whose length differs.
    """

    def __init__(
        self,
        folder: str | Path,
        camera: str = "lcam_front",
        fps_in: float = 10.0,
        max_frames: int | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.camera = camera
        img_dir = self.folder / ta.image_dir(camera)
        if not img_dir.is_dir():
            raise FileNotFoundError(f"{img_dir}: image folder of camera {camera!r} not found")
        n = len(list(img_dir.glob(f"*_{camera}.png")))
        if max_frames is not None:
            if max_frames < 2:
                raise SimulatorInputError(f"max_frames: need at least 2 frames, got {max_frames}")
            n = min(n, int(max_frames))
        if n < 2:
            raise DataFormatError(
                f"{img_dir}: need at least 2 images named 000000_{camera}.png..., found {n}"
            )
        self.image_paths = [img_dir / ta.image_name(i, camera) for i in range(n)]
        for p in self.image_paths:
            if not p.is_file():
                raise FileNotFoundError(f"{p}: missing frame (images must be numbered 0..N-1 without gaps)")
        fps = float(fps_in)
        if not math.isfinite(fps) or fps <= 0:
            raise SimulatorInputError(f"fps_in: expected a frame rate > 0 Hz, got {fps_in}")
        ts_path = self.folder / ta.timestamps_name(camera)
        if ts_path.is_file():
            ts = ta.read_timestamps(ts_path)
            if len(ts) < n:
                raise DataFormatError(f"{ts_path}: {len(ts)} timestamps for {n} images")
            self.timestamps_us = ts[:n].astype(np.int64)
        else:
            self.timestamps_us = np.array([round(i * 1_000_000 / fps) for i in range(n)], dtype=np.int64)

    def __len__(self) -> int:
        return len(self.image_paths)

    def image(self, i: int) -> np.ndarray:
        """``(H, W)`` uint8 grayscale frame ``i`` (OpenCV BT.601 conversion of colour files)."""
        return ta.read_image(self.image_paths[i], gray=True)

    def depth(self, i: int) -> np.ndarray:
        """``(H, W)`` float32 z-depth (m) of frame ``i``."""
        return ta.read_depth_png(self.folder / ta.depth_dir(self.camera) / ta.depth_name(i, self.camera))

    def poses(self) -> np.ndarray:
        """``(N, 4, 4)`` float64 ``T_world_cam`` in our camera convention (converted from NED)."""
        T = ta.read_poses(self.folder / ta.pose_name(self.camera))
        if len(T) < len(self):
            raise DataFormatError(
                f"{self.folder / ta.pose_name(self.camera)}: {len(T)} poses for {len(self)} images"
            )
        return T[: len(self)]

    def intrinsics(self, height: int, width: int) -> tuple[float, float, float, float]:
        """``[fx, fy, cx, cy]``: ``meta.json`` when present, else the TartanAir-v2 90° pinhole.

        The default is ``fx = fy = W / 2`` (90° horizontal field of view) and ``(cx, cy) = (W / 2,
        H / 2)``, which is TartanAir-v2's dataspec ``[320, 320, 320, 320]`` at 640x640 (its code also
        uses ``W / 2 - 0.5``; see :mod:`evo_toolkit.formats.tartanair`).
        """
        meta = self.folder / "meta.json"
        if meta.is_file():
            k = ta.read_meta(meta)["intrinsics"]
            return float(k[0]), float(k[1]), float(k[2]), float(k[3])
        return width / 2.0, width / 2.0, width / 2.0, height / 2.0


# ---------------------------------------------------------------------------------------------- geometry
class _Warper:
    """Backward warp of a frame's log image into a nearby view, using the frame's own depth map."""

    def __init__(self, intrinsics: Sequence[float], height: int, width: int, device: torch.device) -> None:
        fx, fy, cx, cy = (float(v) for v in intrinsics)
        self.k = (fx, fy, cx, cy)
        self.h, self.w = height, width
        v, u = torch.meshgrid(
            torch.arange(height, dtype=torch.float32, device=device),
            torch.arange(width, dtype=torch.float32, device=device),
            indexing="ij",
        )
        self.rays = torch.stack([(u - cx) / fx, (v - cy) / fy, torch.ones_like(u)], 0).reshape(3, -1)

    def points(self, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Back-projected points ``(3, H*W)`` of the target pixels, and the valid-depth mask."""
        d = depth.reshape(1, -1)
        valid = torch.isfinite(d) & (d > 0)
        return self.rays * torch.where(valid, d, torch.ones_like(d)), valid.reshape(-1)

    def warp(
        self,
        log_img: torch.Tensor,
        pts: torch.Tensor,
        valid: torch.Tensor,
        T_src_tgt: torch.Tensor | np.ndarray,  # noqa: N803
    ) -> torch.Tensor:
        """Sample ``log_img`` (source frame) at the projections of the target pixels' points."""
        fx, fy, cx, cy = self.k
        T = torch.as_tensor(T_src_tgt, dtype=torch.float32, device=pts.device)
        x = T[:3, :3] @ pts + T[:3, 3:4]
        z = x[2]
        front = z > 1e-6
        zs = torch.where(front, z, torch.ones_like(z))
        u = fx * x[0] / zs + cx
        v = fy * x[1] / zs + cy
        inside = front & valid & (u >= 0) & (u <= self.w - 1) & (v >= 0) & (v <= self.h - 1)
        gx = 2.0 * u / max(self.w - 1, 1) - 1.0
        gy = 2.0 * v / max(self.h - 1, 1) - 1.0
        grid = torch.stack([gx, gy], -1).reshape(1, self.h, self.w, 2)
        src = log_img.to(torch.float32).reshape(1, 1, self.h, self.w)
        sampled = F.grid_sample(src, grid, mode="bilinear", padding_mode="border", align_corners=True)
        sampled = sampled.reshape(-1).to(torch.float64)
        return torch.where(inside, sampled, log_img.reshape(-1)).reshape(self.h, self.w)


# ---------------------------------------------------------------------------------------------- simulation
def _sample_times(t0: int, t1: int, sample_rate_hz: float) -> list[int]:
    """Sample times in ``(t0, t1]``: ``m = round((t1 - t0) * rate)`` uniform steps ending at ``t1``."""
    dt = t1 - t0
    m = min(max(1, round(dt * sample_rate_hz * 1e-6)), dt)
    return [t0 + round(dt * j / m) for j in range(1, m + 1)]


def iter_folder_events(
    folder: str | Path,
    *,
    cp: float,
    cn: float,
    camera: str = "lcam_front",
    fps_in: float = 10.0,
    sample_rate_hz: float = 1000.0,
    upsample: Upsample = "none",
    refractory_us: int = 0,
    log_eps: float = 1e-3,
    intrinsics: Sequence[float] | None = None,
    max_frames: int | None = None,
    device: torch.device | str | None = None,
    **realism: Any,
) -> Iterator[tuple[int, int, Events]]:
    """Stream the events of a trajectory folder, one original frame interval at a time.

    Holds two frames (and for ``"reprojection"`` their depth maps) in memory at a time.

    Args:
        folder: trajectory folder with ``image_<camera>/`` (see the module docstring).
        cp: positive contrast threshold (log units).
        cn: negative contrast threshold (log units).
        camera: camera name (``"lcam_front"``, ``"rcam_front"``, ...).
        fps_in: frame rate when the folder has no ``timestamps_<camera>.txt`` (Hz).
        sample_rate_hz: rate of the intermediate samples for ``"linear"`` / ``"reprojection"`` (Hz).
        upsample: ``"none"``, ``"linear"`` or ``"reprojection"`` (module docstring).
        refractory_us: refractory period (µs).
        log_eps: log offset, ``ln(I/255 + log_eps)``.
        intrinsics: ``[fx, fy, cx, cy]`` for ``"reprojection"`` (default: ``meta.json`` or the
            TartanAir-v2 90° pinhole, :meth:`FolderFrames.intrinsics`).
        max_frames: use only the first frames.
        device: where to simulate (default CPU).
        **realism: further :class:`~evo_toolkit.simulation.esim.EventSimulator` arguments.

    Yields:
        ``(t_i, t_{i+1}, events)`` with the events in ``(t_i, t_{i+1}]`` (µs), for each interval.

    Raises:
        FileNotFoundError: missing folder, frame, depth map or pose file.
        DataFormatError: malformed files, frames of different sizes.
        SimulatorInputError: invalid options.
    """
    if upsample not in ("none", "linear", "reprojection"):
        raise SimulatorInputError(f"upsample: expected 'none', 'linear' or 'reprojection', got {upsample!r}")
    rate = float(sample_rate_hz)
    if not math.isfinite(rate) or rate <= 0:
        raise SimulatorInputError(f"sample_rate_hz: expected a rate > 0 Hz, got {sample_rate_hz}")
    frames = FolderFrames(folder, camera, fps_in=fps_in, max_frames=max_frames)
    dev = torch.device("cpu") if device is None else torch.device(device)
    ts = frames.timestamps_us
    sim = EventSimulator(cp=cp, cn=cn, refractory_us=refractory_us, log_eps=log_eps, **realism)

    def load(i: int) -> torch.Tensor:
        img = frames.image(i)
        if i and img.shape != shape:
            raise DataFormatError(f"{frames.image_paths[i]}: size {img.shape}, expected {shape} as frame 0")
        return log_intensity(torch.from_numpy(img).to(dev), log_eps)

    first = frames.image(0)
    shape = first.shape
    h, w = int(shape[0]), int(shape[1])
    prev = log_intensity(torch.from_numpy(first).to(dev), log_eps)
    sim.reset_log(prev, int(ts[0]))
    warper: _Warper | None = None
    poses: torch.Tensor | None = None  # (N, 4, 4) float64 T_world_cam
    prev_pts: tuple[torch.Tensor, torch.Tensor] | None = None
    if upsample == "reprojection":
        poses = torch.from_numpy(np.asarray(frames.poses(), np.float64))
        k = frames.intrinsics(h, w) if intrinsics is None else tuple(float(v) for v in intrinsics)
        if len(k) != 4:
            raise SimulatorInputError(f"intrinsics: expected [fx, fy, cx, cy], got {intrinsics!r}")
        warper = _Warper(k, h, w, dev)
        prev_pts = warper.points(_load_depth(frames, 0, shape, dev))

    for i in range(1, len(frames)):
        t0, t1 = int(ts[i - 1]), int(ts[i])
        cur = load(i)
        parts: list[Events] = []
        if upsample == "none":
            parts.append(sim.step_log(cur, t1))
        else:
            cur_pts = None
            if warper is not None:
                cur_pts = warper.points(_load_depth(frames, i, shape, dev))
            for t in _sample_times(t0, t1, rate):
                if t == t1:
                    sample = cur
                else:
                    s = (t - t0) / (t1 - t0)
                    if warper is None:
                        sample = prev + s * (cur - prev)
                    else:
                        if poses is None or prev_pts is None or cur_pts is None:  # set with the warper
                            raise RuntimeError("reprojection upsampling lost its poses or depth points")
                        T_w_t = interpolate_pose(poses[i - 1], poses[i], s)
                        w0 = warper.warp(prev, prev_pts[0], prev_pts[1], relative_pose(poses[i - 1], T_w_t))
                        w1 = warper.warp(cur, cur_pts[0], cur_pts[1], relative_pose(poses[i], T_w_t))
                        sample = (1.0 - s) * w0 + s * w1
                parts.append(sim.step_log(sample, t))
            prev_pts = cur_pts
        prev = cur
        if parts:
            yield t0, t1, Events.concat(parts)
        else:
            yield t0, t1, Events.empty(h, w, coord_dtype=_coord_dtype(h, w), device=dev)


def _load_depth(frames: FolderFrames, i: int, shape: tuple[int, ...], dev: torch.device) -> torch.Tensor:
    d = frames.depth(i)
    if d.shape != shape:
        raise DataFormatError(f"depth {i} of {frames.folder}: size {d.shape}, expected {shape} as the images")
    return torch.from_numpy(d).to(dev)


def simulate_folder(folder: str | Path, **kwargs: Any) -> Events:
    """All events of a trajectory folder, concatenated.

    Args:
        folder: trajectory folder with ``image_<camera>/``.
        **kwargs: the keyword arguments of :func:`iter_folder_events` (``cp`` and ``cn`` required).

    Returns:
        :class:`Events` in ``(t_0, t_{N-1}]`` (µs, the folder's clock), sorted by time.

    Example:
        >>> import tempfile, numpy as np
        >>> from evo_toolkit.formats import tartanair as ta
        >>> root = tempfile.mkdtemp()
        >>> for i, v in enumerate([60, 120, 60]):
        ...     img = np.full((4, 4), v, np.uint8)
        ...     _ = ta.write_image(f"{root}/image_lcam_front/{ta.image_name(i)}", img)
        >>> ev = simulate_folder(root, cp=0.3, cn=0.3)  # 10 Hz frames: 0, 100000, 200000 µs
        >>> len(ev), ev.p[:16].unique().tolist(), ev.t_end_us
        (64, [1], 200000)
    """
    return Events.concat([ev for _, _, ev in iter_folder_events(folder, **kwargs)])
