"""The one API the dataset writer and the event simulator use: a seeded, renderable sequence.

``SequenceSpec`` is a plain JSON-able description (``to_dict``/``from_dict``). ``SequenceRenderer``
builds the scene (:meth:`Scene.random`), the trajectory (:func:`random_trajectory`, kept inside the
scene's free space) and the lighting (:class:`Lighting`) from sub-seeds of ``spec.seed`` (derived with
SHA-256, stable across Python runs), and renders intensity at any integer-µs timestamp. Everything is
deterministic: the same spec gives the same images on every run (and, up to float rounding, on
every device).

Time stamps: ``render_timestamps_us[k] = round(k * 1e6 / render_rate_hz)`` for ``t <= duration``
(the frames fed to the event simulator) and ``gt_timestamps_us`` likewise at ``gt_rate_hz`` (the
ground-truth frames; with the default rates they are a subset of the render times).
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from dataclasses import KW_ONLY, asdict, dataclass, fields
from typing import Any, Literal

import torch

from evo_toolkit.geometry.flow import flow_from_depth_pose
from evo_toolkit.geometry.pinhole import PinholeCamera
from evo_toolkit.geometry.se3 import relative_pose
from evo_toolkit.simulation.frame_camera import FrameCamera
from evo_toolkit.simulation.lighting import LIGHTING_PRESETS, Lighting, LightingPreset
from evo_toolkit.simulation.render import _footprint_per_m, render
from evo_toolkit.simulation.scene import Scene, SceneKind
from evo_toolkit.simulation.trajectories import (
    SPEED_PRESETS,
    SinusoidTrajectory,
    SpeedPreset,
    random_trajectory,
)

__all__ = ["RESOLUTION_PRESETS", "SequenceRenderer", "SequenceSpec", "resolution_preset", "subseed"]

#: name -> (height, width)
RESOLUTION_PRESETS: dict[str, tuple[int, int]] = {
    f"{w}x{h}": (h, w) for h, w in ((480, 640), (640, 640), (240, 320), (120, 160), (48, 64))
}
_SCENES: tuple[str, ...] = ("room", "corridor", "empty_room")
#: The :class:`SequenceSpec` fields that take one of a fixed set of values.
_CHOICES = {"speed": tuple(SPEED_PRESETS), "lighting": LIGHTING_PRESETS, "scene": _SCENES}


def resolution_preset(name: str) -> tuple[int, int]:
    """``"WIDTHxHEIGHT"`` preset name -> ``(height, width)`` (e.g. ``"640x480"`` -> ``(480, 640)``).

    Raises:
        ValueError: for an unknown name.
    """
    if name not in RESOLUTION_PRESETS:
        raise ValueError(f"resolution_preset: unknown preset {name!r}; known: {tuple(RESOLUTION_PRESETS)}")
    return RESOLUTION_PRESETS[name]


def subseed(seed: int, tag: str) -> int:
    """A stable 31-bit sub-seed of ``seed`` for the component ``tag`` (SHA-256 based)."""
    digest = hashlib.sha256(f"{int(seed)}:{tag}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


@dataclass(frozen=True)
class SequenceSpec:
    """Description of one simulated sequence.

    Args:
        name: sequence name (folder name).
        seed: master seed.
        height: image height, pixels.
        width: image width, pixels.
        fov_deg: horizontal field of view, degrees (90 = TartanAir's fx = W / 2).
        duration_s: sequence length, seconds (keyword-only, required).
        speed: motion preset ``"slow" | "fast" | "aggressive"``.
        lighting: lighting preset ``"bright" | "dim" | "low_light" | "flicker" | "hdr"``.
        scene: scene generator ``"room" | "corridor" | "empty_room"``.
        render_rate_hz: rate of the intensity renders fed to the event simulator.
        gt_rate_hz: rate of the ground-truth frames (image, depth, flow, pose). Default 10 Hz: DSEC's
            flow ground truth is at 10 Hz (E-RAFT's 100 ms event windows) and vid2e treats TartanAir
            as 10 Hz; one sample (voxel-grid pair, flow, relative pose) per pair of GT frames.
    """

    name: str
    seed: int
    _: KW_ONLY
    height: int = 480
    width: int = 640
    fov_deg: float = 90.0
    duration_s: float
    speed: SpeedPreset = "slow"
    lighting: LightingPreset = "bright"
    scene: SceneKind = "room"
    render_rate_hz: float = 1000.0
    gt_rate_hz: float = 10.0

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ValueError(f"SequenceSpec.name must be a non-empty folder name, got {self.name!r}")
        if (
            int(self.height) != self.height
            or int(self.width) != self.width
            or self.height < 1
            or self.width < 1
        ):
            raise ValueError(
                f"SequenceSpec: height/width must be positive integers, got {self.height}x{self.width}"
            )
        if not 0 < self.fov_deg < 180:
            raise ValueError(f"SequenceSpec.fov_deg must be in (0, 180), got {self.fov_deg}")
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise ValueError(f"SequenceSpec.duration_s must be positive, got {self.duration_s}")
        for key, choices in _CHOICES.items():
            if getattr(self, key) not in choices:
                raise ValueError(f"SequenceSpec.{key} must be one of {choices}, got {getattr(self, key)!r}")
        if not (self.render_rate_hz > 0 and self.gt_rate_hz > 0):
            raise ValueError("SequenceSpec: render_rate_hz and gt_rate_hz must be positive")
        if self.gt_rate_hz > self.render_rate_hz:
            raise ValueError(
                f"SequenceSpec: gt_rate_hz ({self.gt_rate_hz}) must not exceed "
                f"render_rate_hz ({self.render_rate_hz})"
            )

    @classmethod
    def with_resolution(cls, preset: str, **kwargs: Any) -> SequenceSpec:
        """Build a spec whose ``height``/``width`` come from a :data:`RESOLUTION_PRESETS` name."""
        h, w = resolution_preset(preset)
        return cls(height=h, width=w, **kwargs)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict of all fields."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SequenceSpec:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        known = {f.name for f in fields(cls) if f.name != "_"}
        extra = set(data) - known
        if extra:
            raise ValueError(f"SequenceSpec.from_dict: unknown keys {sorted(extra)}")
        return cls(**data)


class SequenceRenderer:
    """Render a :class:`SequenceSpec`.

    Args:
        spec: the sequence description.
        device: where rendering runs (``None`` = CPU). Poses stay float64 on the CPU.
        supersample: odd rays-per-pixel side for edge anti-aliasing of the renders (1 = off).
        frame_camera: the frame-camera model of :meth:`frame`; ``None`` = ``FrameCamera(seed=...)``
            with a 5 ms exposure.
        cache_size: number of renders kept (consecutive ``ground_truth`` calls reuse frame ``i + 1``).
        textures: ``"baked"``: noise textures from the scene's mip-mapped atlas (baked once, at the first
            render; :class:`~evo_toolkit.simulation.textures.TextureAtlas`); ``"analytic"``: evaluated
            per ray; ``"auto"``: baked when the atlas has fewer texels than the sequence has rays
            (``len(render_timestamps_us) * H * W * supersample**2``), i.e. when baking pays for itself,
            else analytic. The two agree within the tolerance of ``tests/simulation/test_render.py``
            (mean abs < 0.01, p99 < 0.05 on [0, 1] images); geometry (depth, flow, poses) is the same.
        reference: render with the reference implementation (:func:`render` ``reference=True``).

    Attributes:
        camera: the :class:`PinholeCamera` (``from_fov``, TartanAir principal point ``(W/2, H/2)``).
        scene: the :class:`Scene`.
        trajectory: the :class:`SinusoidTrajectory`.
        lighting: the :class:`Lighting`.
        bake_textures: whether renders read the baked atlas (the resolved ``textures`` option).
        render_timestamps_us: ``(M,)`` int64.
        gt_timestamps_us: ``(N,)`` int64.
    """

    def __init__(
        self,
        spec: SequenceSpec,
        device: torch.device | str | None = None,
        supersample: int = 1,
        frame_camera: FrameCamera | None = None,
        cache_size: int = 4,
        textures: Literal["auto", "baked", "analytic"] = "auto",
        reference: bool = False,
    ) -> None:
        if textures not in ("auto", "baked", "analytic"):
            raise ValueError(f"SequenceRenderer: textures must be auto|baked|analytic, got {textures!r}")
        self.spec = spec
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.supersample = supersample
        self.camera = PinholeCamera.from_fov(spec.height, spec.width, spec.fov_deg)
        self.scene = Scene.random(subseed(spec.seed, "scene"), spec.scene)
        self.trajectory: SinusoidTrajectory = random_trajectory(
            subseed(spec.seed, "trajectory"), self.scene.free_min, self.scene.free_max, spec.speed
        )
        self.lighting = Lighting(spec.lighting, subseed(spec.seed, "lighting"), spec.duration_s)
        self.frame_camera = (
            frame_camera if frame_camera is not None else FrameCamera(seed=subseed(spec.seed, "frames"))
        )
        duration_us = int(round(spec.duration_s * 1e6))
        self.duration_us = duration_us
        self.render_timestamps_us = self._timestamps(spec.render_rate_hz, duration_us)
        self.gt_timestamps_us = self._timestamps(spec.gt_rate_hz, duration_us)
        self._cache: OrderedDict[int, dict[str, torch.Tensor]] = OrderedDict()
        self._cache_size = max(0, int(cache_size))
        self.reference = bool(reference)
        if textures == "auto":
            rays = len(self.render_timestamps_us) * spec.height * spec.width * supersample**2
            texels = self.scene.texture_atlas_texels(_footprint_per_m(self.camera))
            self.bake_textures = texels <= rays
        else:
            self.bake_textures = textures == "baked"

    @staticmethod
    def _timestamps(rate_hz: float, duration_us: int) -> torch.Tensor:
        n = int(math.floor(duration_us * rate_hz / 1e6 + 1e-9)) + 1
        k = torch.arange(n, dtype=torch.float64)
        return torch.round(k * (1e6 / rate_hz)).to(torch.int64)

    def __len__(self) -> int:
        """Number of ground-truth frames."""
        return int(self.gt_timestamps_us.shape[0])

    def pose(self, t_us: int) -> torch.Tensor:
        """``T_world_cam`` ``(4, 4)`` float64 at ``t_us`` (our camera convention, y-down world)."""
        return self.trajectory.pose(int(t_us))

    def _render(self, t_us: int) -> dict[str, torch.Tensor]:
        t_us = int(t_us)
        if t_us in self._cache:
            self._cache.move_to_end(t_us)
            return self._cache[t_us]
        T = self.pose(t_us).to(self.device)
        out = render(
            self.scene,
            self.camera,
            T,
            self.lighting.at(t_us),
            supersample=self.supersample,
            bake_textures=self.bake_textures,
            reference=self.reference,
        )
        if self._cache_size:
            self._cache[t_us] = out
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        return out

    def render_image(self, t_us: int) -> torch.Tensor:
        """``(H, W)`` float32 intensity in [0, 1] at ``t_us`` (on ``device``)."""
        return self._render(t_us)["image"]

    def depth(self, t_us: int) -> torch.Tensor:
        """``(H, W)`` float32 z-depth (m) at ``t_us`` (on ``device``; inf where no surface is hit)."""
        return self._render(t_us)["depth"]

    def render_images(self, timestamps_us: torch.Tensor | list[int]) -> torch.Tensor:
        """``(T, H, W)`` float32 renders at ``timestamps_us`` (each frame vectorised over its pixels)."""
        ts = torch.as_tensor(timestamps_us, dtype=torch.int64).reshape(-1).tolist()
        if not ts:
            return torch.zeros(0, self.spec.height, self.spec.width, device=self.device)
        return torch.stack([self.render_image(t) for t in ts])

    def frame(self, index: int) -> torch.Tensor:
        """``(H, W)`` uint8 frame-camera image of ground-truth frame ``index`` (blur, noise, 8 bit)."""
        t = int(self.gt_timestamps_us[self._check_index(index)])
        return self.frame_camera.capture(self.render_images, t)

    def _check_index(self, index: int) -> int:
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"SequenceRenderer: ground-truth index {index} out of range for {n} frames")
        return index % n

    def ground_truth(self, index: int) -> dict[str, Any]:
        """Ground truth of frame ``index``.

        Returns:
            dict with ``image`` ``(H, W)`` float32 (the ideal render), ``depth`` ``(H, W)`` float32
            z-depth (m), ``flow`` ``(2, H, W)`` float32 forward flow to frame ``index + 1`` in pixels
            (zeros for the last frame), ``flow_valid`` ``(H, W)`` bool (occlusion-aware; all false for
            the last frame), ``T_world_cam`` ``(4, 4)`` float64, ``intrinsics`` ``(4,)`` float32
            ``[fx, fy, cx, cy]`` and ``timestamp_us`` int. Tensors are on the CPU.
        """
        i = self._check_index(index)
        t0 = int(self.gt_timestamps_us[i])
        r0 = self._render(t0)
        T0 = self.pose(t0)
        h, w = self.spec.height, self.spec.width
        if i + 1 < len(self):
            t1 = int(self.gt_timestamps_us[i + 1])
            r1 = self._render(t1)
            T01 = relative_pose(T0, self.pose(t1))
            flow, valid = flow_from_depth_pose(
                r0["depth"][None],
                T01.to(device=r0["depth"].device, dtype=torch.float32)[None],
                self.camera,
                depth1=r1["depth"][None],
            )
            flow, valid = flow[0], valid[0]
        else:
            flow = torch.zeros(2, h, w, device=r0["depth"].device)
            valid = torch.zeros(h, w, dtype=torch.bool, device=r0["depth"].device)
        return {
            "image": r0["image"].float().cpu(),
            "depth": r0["depth"].float().cpu(),
            "flow": flow.float().cpu(),
            "flow_valid": valid.cpu(),
            "T_world_cam": T0,
            "intrinsics": self.camera.as_vector(),
            "timestamp_us": t0,
        }

    def metadata(self) -> dict[str, Any]:
        """JSON-friendly description (spec, camera, scene, trajectory, lighting) for ``meta.json``."""
        return {
            "spec": self.spec.to_dict(),
            "camera": self.camera.to_dict(),
            "scene": self.scene.to_dict(),
            "trajectory": self.trajectory.to_dict(),
            "lighting": self.lighting.to_dict(),
        }
