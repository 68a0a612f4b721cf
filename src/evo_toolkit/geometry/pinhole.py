"""Pinhole camera model: intrinsics, projection and depth back-projection.

Pixel convention: pixel ``(x, y)`` has its centre at the integer coordinates ``x`` (column) and ``y``
(row), so the image spans ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``. A camera point ``(X, Y, Z)`` (camera
frame x right, y down, z forward) projects to ``u = fx X / Z + cx``, ``v = fy Y / Z + cy``. Depth
maps are **z-depth** (the ``Z`` coordinate, metres), never ray length.

The functional forms take intrinsics as a ``(..., 4)`` tensor ``[fx, fy, cx, cy]`` (the sample-dict
``intrinsics`` layout); :class:`PinholeCamera` is a small immutable value object whose methods
delegate to them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal

import torch

from evo_toolkit.utils.checks import check_shape

__all__ = [
    "PinholeCamera",
    "backproject_depth",
    "intrinsics_to_matrix",
    "pixel_grid",
    "project_points",
]


def pixel_grid(
    height: int,
    width: int,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Pixel-centre coordinates of an image.

    Args:
        height: image height H in pixels.
        width: image width W in pixels.
        device: device of the result.
        dtype: floating dtype of the result.

    Returns:
        ``(H, W, 2)`` tensor with ``[..., 0] = x`` (column) and ``[..., 1] = y`` (row).

    Example:
        >>> pixel_grid(2, 3)[1, 2].tolist()
        [2.0, 1.0]
    """
    if height <= 0 or width <= 0:
        raise ValueError(f"pixel_grid: height and width must be positive, got ({height}, {width})")
    ys = torch.arange(height, device=device, dtype=dtype)
    xs = torch.arange(width, device=device, dtype=dtype)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack((gx, gy), dim=-1)


def _split_intrinsics(intrinsics: torch.Tensor) -> tuple[torch.Tensor, ...]:
    check_shape(intrinsics, "* 4", "intrinsics")
    return intrinsics.unbind(-1)


def intrinsics_to_matrix(intrinsics: torch.Tensor) -> torch.Tensor:
    """``[fx, fy, cx, cy]`` ``(..., 4)`` -> calibration matrix ``K`` ``(..., 3, 3)``."""
    fx, fy, cx, cy = _split_intrinsics(intrinsics)
    zero = torch.zeros_like(fx)
    one = torch.ones_like(fx)
    rows = [
        torch.stack((fx, zero, cx), -1),
        torch.stack((zero, fy, cy), -1),
        torch.stack((zero, zero, one), -1),
    ]
    return torch.stack(rows, dim=-2)


def project_points(points: torch.Tensor, intrinsics: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Project camera-frame points to pixel coordinates.

    Args:
        points: ``(..., 3)`` points in the camera frame (metres).
        intrinsics: ``[fx, fy, cx, cy]``, shape ``(4,)`` or broadcastable to ``(..., 4)`` against the
            leading dims of ``points`` (for a batch ``(B, H, W, 3)`` pass ``(B, 1, 1, 4)``).
        eps: ``|Z|`` below ``eps`` is clamped to ``eps`` (keeping the sign) to avoid division by zero.
            Points behind the camera project with the usual sign flip; callers mask them with ``Z > 0``.

    Returns:
        ``(..., 2)`` pixel coordinates ``(u, v)``.
    """
    check_shape(points, "* 3", "points")
    fx, fy, cx, cy = _split_intrinsics(intrinsics)
    x, y, z = points.unbind(-1)
    z_safe = torch.where(z.abs() < eps, torch.full_like(z, eps) * torch.where(z < 0, -1.0, 1.0), z)
    u = fx * x / z_safe + cx
    v = fy * y / z_safe + cy
    return torch.stack((u, v), dim=-1)


def backproject_depth(depth: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """Back-project a z-depth map to camera-frame points.

    Args:
        depth: ``(..., H, W)`` z-depth in metres.
        intrinsics: ``[fx, fy, cx, cy]`` of shape ``(4,)`` or ``(..., 4)`` (one per leading index of
            ``depth``).

    Returns:
        ``(..., H, W, 3)`` points ``(X, Y, Z)`` with ``Z = depth``.
    """
    check_shape(depth, "* H W", "depth")
    check_shape(intrinsics, "* 4", "intrinsics")
    h, w = depth.shape[-2:]
    grid = pixel_grid(h, w, device=depth.device, dtype=depth.dtype)
    k = intrinsics.to(device=depth.device, dtype=depth.dtype)[..., None, None, :]
    fx, fy, cx, cy = k.unbind(-1)
    x = (grid[..., 0] - cx) / fx * depth
    y = (grid[..., 1] - cy) / fy * depth
    return torch.stack((x, y, depth), dim=-1)


@dataclass(frozen=True)
class PinholeCamera:
    """An ideal pinhole camera (no distortion).

    Args:
        fx: focal length along x, pixels.
        fy: focal length along y, pixels.
        cx: principal point x (column), pixels, in the integer-pixel-centre convention.
        cy: principal point y (row), pixels.
        height: image height H, pixels.
        width: image width W, pixels.

    Example:
        >>> cam = PinholeCamera.from_fov(480, 640, 90.0)
        >>> cam.as_vector().tolist()
        [320.0, 320.0, 320.0, 240.0]
    """

    fx: float
    fy: float
    cx: float
    cy: float
    height: int
    width: int

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"PinholeCamera: fx and fy must be positive, got fx={self.fx}, fy={self.fy}")
        if (
            int(self.height) != self.height
            or int(self.width) != self.width
            or self.height <= 0
            or self.width <= 0
        ):
            raise ValueError(
                f"PinholeCamera: height and width must be positive integers, got "
                f"({self.height}, {self.width})"
            )
        for name in ("fx", "fy", "cx", "cy"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"PinholeCamera: {name} must be finite")
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "width", int(self.width))
        for name in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @classmethod
    def from_fov(
        cls,
        height: int,
        width: int,
        fov_deg: float = 90.0,
        principal_point: Literal["tartanair", "centered"] = "tartanair",
    ) -> PinholeCamera:
        """A square-pixel camera with horizontal field of view ``fov_deg``.

        ``fx = fy = (W / 2) / tan(fov / 2)``. With ``principal_point="tartanair"`` the principal
        point is ``(W / 2, H / 2)``, as in TartanAir's stated intrinsics (``[320, 320, 320, 240]`` for
        640x480 at 90 deg, TartanVO ``dataset_intrinsics``); ``"centered"`` gives the exact image
        centre ``((W - 1) / 2, (H - 1) / 2)`` of the integer-pixel-centre convention. Our renderer
        casts rays with whatever intrinsics it is given, so either choice is self-consistent.

        Args:
            height: image height, pixels.
            width: image width, pixels.
            fov_deg: horizontal field of view in degrees, in (0, 180).
            principal_point: ``"tartanair"`` or ``"centered"`` (see above).

        Returns:
            The camera.
        """
        if not 0.0 < fov_deg < 180.0:
            raise ValueError(f"PinholeCamera.from_fov: fov_deg must be in (0, 180), got {fov_deg}")
        if principal_point not in ("tartanair", "centered"):
            raise ValueError(
                "PinholeCamera.from_fov: principal_point must be 'tartanair' or 'centered', "
                f"got {principal_point!r}"
            )
        f = (width / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
        if principal_point == "tartanair":
            cx, cy = width / 2.0, height / 2.0
        else:
            cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
        return cls(f, f, cx, cy, height, width)

    @classmethod
    def from_vector(cls, intrinsics: torch.Tensor | list[float], height: int, width: int) -> PinholeCamera:
        """Build from ``[fx, fy, cx, cy]`` and the image size."""
        vals = [
            float(v) for v in (intrinsics.tolist() if isinstance(intrinsics, torch.Tensor) else intrinsics)
        ]
        if len(vals) != 4:
            raise ValueError(
                f"PinholeCamera.from_vector: expected 4 values [fx, fy, cx, cy], got {len(vals)}"
            )
        return cls(vals[0], vals[1], vals[2], vals[3], height, width)

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view in degrees (across the full image width)."""
        return math.degrees(
            math.atan((self.cx + 0.5) / self.fx) + math.atan((self.width - 0.5 - self.cx) / self.fx)
        )

    def as_vector(
        self, dtype: torch.dtype = torch.float32, device: torch.device | str | None = None
    ) -> torch.Tensor:
        """``(4,)`` tensor ``[fx, fy, cx, cy]``."""
        return torch.tensor([self.fx, self.fy, self.cx, self.cy], dtype=dtype, device=device)

    @property
    def K(self) -> torch.Tensor:  # noqa: N802
        """``(3, 3)`` float32 calibration matrix on the CPU (``intrinsics_to_matrix`` for other dtypes)."""
        return intrinsics_to_matrix(self.as_vector())

    def scaled(self, factor: float) -> PinholeCamera:
        """The camera of the image resized by ``factor`` (e.g. 0.5 halves both sides).

        The new size is ``round(H * factor), round(W * factor)``. Intrinsics follow the pixel-area
        convention of an area/bilinear ``align_corners=False`` resize (``cv2.resize``,
        ``F.interpolate``): ``f' = f * s`` and ``c' = (c + 0.5) * s - 0.5`` where ``s`` is the actual
        ratio of the new to the old size along that axis. Note: many codebases (TartanVO) use
        ``c' = c * s``, which is off by ``(s - 1) / 2`` pixels.

        Args:
            factor: positive scale factor.

        Returns:
            The scaled camera.
        """
        if not factor > 0:
            raise ValueError(f"PinholeCamera.scaled: factor must be positive, got {factor}")
        h = max(1, round(self.height * factor))
        w = max(1, round(self.width * factor))
        sx, sy = w / self.width, h / self.height
        return PinholeCamera(
            self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5, h, w
        )

    def pixel_grid(
        self, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32
    ) -> torch.Tensor:
        """``(H, W, 2)`` pixel-centre coordinates ``(x, y)``."""
        return pixel_grid(self.height, self.width, device=device, dtype=dtype)

    def project(self, points: torch.Tensor) -> torch.Tensor:
        """Project ``(..., 3)`` camera-frame points to ``(..., 2)`` pixels (see :func:`project_points`)."""
        return project_points(points, self.as_vector(dtype=points.dtype, device=points.device))

    def backproject(self, depth: torch.Tensor) -> torch.Tensor:
        """Back-project a ``(..., H, W)`` z-depth map to ``(..., H, W, 3)`` camera-frame points."""
        check_shape(depth, "* H W", "depth")
        if tuple(depth.shape[-2:]) != (self.height, self.width):
            raise ValueError(
                f"PinholeCamera.backproject: depth is {tuple(depth.shape[-2:])}, camera is "
                f"({self.height}, {self.width})"
            )
        return backproject_depth(depth, self.as_vector(dtype=depth.dtype, device=depth.device))

    def ray_directions(
        self, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32
    ) -> torch.Tensor:
        """``(H, W, 3)`` camera-frame ray directions ``((x - cx) / fx, (y - cy) / fy, 1)`` (z = 1)."""
        ones = torch.ones(self.height, self.width, device=device, dtype=dtype)
        return backproject_depth(ones, self.as_vector(dtype=dtype, device=device))

    def to_dict(self) -> dict[str, float | int]:
        """JSON-friendly dict of the six fields (floats and ints, in field order)."""
        return asdict(self)
