"""Optical flow induced by depth and camera motion (static scene).

Conventions, precisely:

* ``depth0`` is the **z-depth** (metres) of frame 0 at its pixel centres (integer coordinates,
  :mod:`evo_toolkit.geometry.pinhole`).
* ``T_cam0_cam1`` maps points of camera 1 into camera 0, i.e. ``inv(T_world_cam0) @ T_world_cam1``
  (the sample dict's ``T_prev_curr`` with frame 0 = prev). The flow uses its inverse ``T_cam1_cam0``.
* The result is the **forward** flow at frame-0 pixels: pixel ``p0`` with depth ``Z0`` back-projects
  to ``P0 = Z0 K^-1 [p0, 1]``, moves to ``P1 = T_cam1_cam0 P0`` and projects to ``p1 = pi(K P1)``;
  ``flow = p1 - p0`` (channel 0 = x, 1 = y). So ``image1[p0 + flow] ~ image0[p0]`` and
  :func:`~evo_toolkit.geometry.warp.backward_warp` of frame 1 by this flow reconstructs frame 0.
* ``valid`` is true where ``Z0 > 0`` (finite), ``Z1 = P1.z > min_depth``, ``p1`` lies inside
  ``[0, W-1] x [0, H-1]``, and - when ``depth1`` is given - the point is not occluded in frame 1:
  ``Z1 <= depth1(p1) * (1 + occlusion_rel_tol)`` with ``depth1`` sampled bilinearly at ``p1``
  (bilinear sampling across a depth edge blends foreground into the background, so background
  points next to an occluder are marked invalid: conservative). Flow is still computed (finite)
  at invalid pixels where possible; non-finite values are zeroed.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from evo_toolkit.geometry.pinhole import PinholeCamera, backproject_depth, project_points
from evo_toolkit.geometry.se3 import pose_inverse
from evo_toolkit.utils.checks import check_shape

__all__ = ["flow_from_depth_pose"]


def _intrinsics_tensor(camera: PinholeCamera | torch.Tensor, batch: int, like: torch.Tensor) -> torch.Tensor:
    if isinstance(camera, PinholeCamera):
        k = camera.as_vector(dtype=like.dtype, device=like.device)
    else:
        check_shape(camera, "* 4", "camera")
        k = camera.to(dtype=like.dtype, device=like.device)
    if k.dim() == 1:
        k = k.expand(batch, 4)
    if k.shape != (batch, 4):
        raise ValueError(
            f"flow_from_depth_pose: intrinsics must be (4,) or ({batch}, 4), got {tuple(k.shape)}"
        )
    return k


def flow_from_depth_pose(
    depth0: torch.Tensor,
    T_cam0_cam1: torch.Tensor,  # noqa: N803
    camera: PinholeCamera | torch.Tensor,
    depth1: torch.Tensor | None = None,
    occlusion_rel_tol: float = 0.05,
    min_depth: float = 1e-3,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward optical flow from frame 0 to frame 1 from frame-0 depth and the relative pose.

    See the module docstring for the exact conventions.

    Args:
        depth0: ``(B, H, W)`` z-depth of frame 0, metres (``<= 0``, NaN or inf = no depth).
        T_cam0_cam1: ``(B, 4, 4)`` (or ``(4, 4)``) pose of camera 1 in camera 0,
            ``inv(T_world_cam0) @ T_world_cam1``.
        camera: a :class:`PinholeCamera` or intrinsics ``[fx, fy, cx, cy]`` of shape ``(4,)`` or ``(B, 4)``.
        depth1: optional ``(B, H, W)`` z-depth of frame 1 for the occlusion (z-buffer) test.
        occlusion_rel_tol: relative depth tolerance of the occlusion test.
        min_depth: a point whose depth in camera 1 is not above this (metres) is invalid.

    Returns:
        ``flow`` ``(B, 2, H, W)`` in pixels (dtype of ``depth0``) and ``valid`` ``(B, H, W)`` bool.

    Raises:
        ShapeError: on wrong shapes.
        ValueError: on mismatching sizes.
    """
    check_shape(depth0, "B H W", "depth0")
    b, h, w = depth0.shape
    if T_cam0_cam1.dim() == 2:
        T_cam0_cam1 = T_cam0_cam1.expand(b, 4, 4)
    check_shape(T_cam0_cam1, "B 4 4", "T_cam0_cam1")
    if T_cam0_cam1.shape[0] != b:
        raise ValueError(
            f"flow_from_depth_pose: T_cam0_cam1 batch {T_cam0_cam1.shape[0]} != depth0 batch {b}"
        )
    if depth1 is not None:
        check_shape(depth1, "B H W", "depth1")
        if depth1.shape != depth0.shape:
            raise ValueError(
                f"flow_from_depth_pose: depth1 {tuple(depth1.shape)} != depth0 {tuple(depth0.shape)}"
            )
    if isinstance(camera, PinholeCamera) and (camera.height, camera.width) != (h, w):
        raise ValueError(
            f"flow_from_depth_pose: camera is ({camera.height}, {camera.width}), depth is ({h}, {w})"
        )
    k = _intrinsics_tensor(camera, b, depth0)

    finite0 = torch.isfinite(depth0) & (depth0 > 0)
    d0 = torch.where(finite0, depth0, torch.ones_like(depth0))
    pts0 = backproject_depth(d0, k)  # (B, H, W, 3)
    T10 = pose_inverse(T_cam0_cam1.to(dtype=depth0.dtype, device=depth0.device))
    R = T10[:, :3, :3]
    t = T10[:, :3, 3]
    pts1 = torch.einsum("bij,bhwj->bhwi", R, pts0) + t[:, None, None, :]
    uv1 = project_points(pts1, k[:, None, None, :])
    z1 = pts1[..., 2]
    grid = torch.stack(
        torch.meshgrid(
            torch.arange(w, device=depth0.device, dtype=depth0.dtype),
            torch.arange(h, device=depth0.device, dtype=depth0.dtype),
            indexing="xy",
        ),
        dim=-1,
    )
    flow = uv1 - grid
    inside = (uv1[..., 0] >= 0) & (uv1[..., 0] <= w - 1) & (uv1[..., 1] >= 0) & (uv1[..., 1] <= h - 1)
    valid = finite0 & (z1 > min_depth) & inside
    if depth1 is not None:
        finite1 = torch.isfinite(depth1) & (depth1 > 0)
        d1 = torch.where(finite1, depth1, torch.zeros_like(depth1)).to(depth0.dtype)
        gx = 2.0 * uv1[..., 0] / max(w - 1, 1) - 1.0
        gy = 2.0 * uv1[..., 1] / max(h - 1, 1) - 1.0
        g = torch.stack((gx, gy), dim=-1).clamp(-2.0, 2.0)
        z_target = F.grid_sample(d1[:, None], g, mode="bilinear", padding_mode="zeros", align_corners=True)[
            :, 0
        ]
        # a target with any invalid neighbour gets a blended (too small) depth -> occluded: conservative
        valid = valid & (z1 <= z_target * (1.0 + occlusion_rel_tol))
    flow = torch.where(torch.isfinite(flow), flow, torch.zeros_like(flow))
    flow = torch.where(valid[..., None] | finite0[..., None], flow, torch.zeros_like(flow))
    return flow.permute(0, 3, 1, 2).contiguous(), valid
