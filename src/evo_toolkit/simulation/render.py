"""Vectorised ray-cast renderer of :class:`~evo_toolkit.simulation.scene.Scene` (intensity + depth).

One ray per pixel centre (or an odd ``k x k`` stratified grid per pixel with ``supersample=k``, whose
centre sample gives depth), cast through the scene in chunks, all pixels at once; runs wherever the
pose tensor lives (CPU or CUDA). Shading is diffuse only, without shadows or inter-reflections:

``radiance = albedo * (ambient + diffuse * max(0, n.l) / (1 + (d / d0)^2)) + window_radiance * in_window``

``image = clip(gain * radiance + offset, 0, 1)`` (plus the optional low-light noise of the lighting
state). The image is "linear-ish" scene intensity (no camera response curve); the event simulator
takes its log. Textures are anti-aliased by their pixel footprint (``z / fx`` over the cosine of the
incidence angle).
"""

from __future__ import annotations

import torch

from evo_toolkit.geometry.pinhole import PinholeCamera
from evo_toolkit.simulation.lighting import LightingState, apply_sensor_noise
from evo_toolkit.simulation.scene import Scene
from evo_toolkit.utils.checks import check_shape

__all__ = ["render", "shade"]


def shade(
    scene: Scene,
    origin: torch.Tensor,
    dirs: torch.Tensor,
    lighting: LightingState,
    fx: float,
    antialias: bool = True,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Cast and shade rays.

    Args:
        scene: the scene.
        origin: ``(3,)`` camera centre in the world (float32).
        dirs: ``(N, 3)`` world ray directions whose camera-frame z component is 1.
        lighting: the lighting state.
        fx: focal length (pixels), for the texture footprint.
        antialias: filter textures by their pixel footprint.

    Returns:
        ``radiance`` ``(N,)`` (before gain), ``t`` ``(N,)`` z-depth (inf = no hit), ``primitive`` ``(N,)``.
    """
    hit = scene.intersect(origin, dirs)
    n = dirs.shape[0]
    albedo = torch.zeros(n, device=dirs.device, dtype=torch.float32)
    t = torch.where(torch.isfinite(hit.t), hit.t, torch.zeros_like(hit.t))
    p = origin[None, :] + t[:, None] * dirs
    dn = dirs / dirs.norm(dim=-1, keepdim=True)
    cos_inc = (-(dn * hit.normal).sum(-1)).abs().clamp_min(0.2)
    footprint = t / fx / cos_inc if antialias else None
    # group rays by primitive once (one sort) instead of one full-size mask per primitive
    order = torch.argsort(hit.primitive)
    counts = torch.bincount(hit.primitive + 1, minlength=scene.num_primitives + 1).tolist()
    start = counts[0]  # rays without a hit come first (id -1)
    for pid in range(scene.num_primitives):
        cnt = counts[pid + 1]
        if cnt == 0:
            continue
        idx = order[start : start + cnt]
        start += cnt
        fp = footprint[idx] if footprint is not None else None
        albedo[idx] = scene.textures[pid](hit.uv[idx], fp).to(torch.float32)
    light = scene.light_position.to(device=dirs.device, dtype=torch.float32)
    to_light = light[None, :] - p
    dist = to_light.norm(dim=-1).clamp_min(1e-6)
    ndotl = ((hit.normal * to_light).sum(-1) / dist).clamp_min(0.0)
    falloff = 1.0 / (1.0 + (dist / lighting.light_falloff_m) ** 2)
    radiance = albedo * (lighting.ambient + lighting.diffuse * ndotl * falloff)
    if scene.window is not None and lighting.window_radiance > 0:
        wall, u0, u1, v0, v1 = scene.window
        in_win = (
            (hit.primitive == wall)
            & (hit.uv[:, 0] >= u0)
            & (hit.uv[:, 0] <= u1)
            & (hit.uv[:, 1] >= v0)
            & (hit.uv[:, 1] <= v1)
        )
        radiance = radiance + lighting.window_radiance * in_win.to(radiance.dtype)
    return radiance, hit.t, hit.primitive


def render(
    scene: Scene,
    camera: PinholeCamera,
    T_world_cam: torch.Tensor,  # noqa: N803
    lighting: LightingState | None = None,
    supersample: int = 1,
    antialias: bool = True,
    chunk_rays: int = 1 << 17,
) -> dict[str, torch.Tensor]:
    """Render intensity, z-depth and world points of one view.

    Args:
        scene: the scene.
        camera: the pinhole camera (its size sets the image size).
        T_world_cam: ``(4, 4)`` camera pose (any float dtype; the device of the outputs).
        lighting: lighting state; ``None`` = the ``bright`` preset at ``t = 0``.
        supersample: odd ``k >= 1``: ``k x k`` rays per pixel averaged for the image (edge
            anti-aliasing); depth and points come from the centre ray.
        antialias: filter textures by their pixel footprint.
        chunk_rays: rays per chunk (memory bound: about 1 kB per ray with 20 primitives).

    Returns:
        dict with ``image`` ``(H, W)`` float32 in [0, 1], ``depth`` ``(H, W)`` float32 z-depth in
        metres (``inf`` where no geometry is hit, which cannot happen inside a closed room),
        ``points`` ``(H, W, 3)`` float32 world points and ``primitive`` ``(H, W)`` int64 ids.

    Raises:
        ShapeError: if ``T_world_cam`` is not ``(4, 4)``.
        ValueError: if ``supersample`` is not a positive odd integer.
    """
    check_shape(T_world_cam, "4 4", "T_world_cam")
    if supersample < 1 or supersample % 2 == 0:
        raise ValueError(f"render: supersample must be a positive odd integer, got {supersample}")
    if chunk_rays < 1:
        raise ValueError(f"render: chunk_rays must be positive, got {chunk_rays}")
    lighting = lighting if lighting is not None else LightingState(0)
    device = T_world_cam.device
    R = T_world_cam[:3, :3].to(torch.float32)
    c = T_world_cam[:3, 3].to(torch.float32)
    h, w = camera.height, camera.width
    k = supersample
    offs = (torch.arange(k, device=device, dtype=torch.float32) - (k - 1) / 2) / k
    oy, ox = torch.meshgrid(offs, offs, indexing="ij")
    centre = (k * k) // 2
    ys = torch.arange(h, device=device, dtype=torch.float32)
    xs = torch.arange(w, device=device, dtype=torch.float32)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    px = (gx.reshape(1, -1) + ox.reshape(-1, 1)).reshape(-1)  # sample-major: (k*k, H*W)
    py = (gy.reshape(1, -1) + oy.reshape(-1, 1)).reshape(-1)
    dirs_cam = torch.stack(
        ((px - camera.cx) / camera.fx, (py - camera.cy) / camera.fy, torch.ones_like(px)), -1
    )
    dirs = dirs_cam @ R.T
    rad = torch.empty(dirs.shape[0], device=device, dtype=torch.float32)
    tz = torch.empty_like(rad)
    prim = torch.empty(dirs.shape[0], device=device, dtype=torch.int64)
    for s in range(0, dirs.shape[0], chunk_rays):
        r_, t_, p_ = shade(scene, c, dirs[s : s + chunk_rays], lighting, camera.fx, antialias)
        rad[s : s + chunk_rays] = r_
        tz[s : s + chunk_rays] = t_
        prim[s : s + chunk_rays] = p_
    rad = rad.reshape(k * k, h, w).mean(0)
    depth = tz.reshape(k * k, h, w)[centre]
    primitive = prim.reshape(k * k, h, w)[centre]
    image = (lighting.gain * rad + lighting.offset).clamp(0.0, 1.0)
    image = apply_sensor_noise(image, lighting)
    d_centre = dirs.reshape(k * k, h, w, 3)[centre]
    depth_f = torch.where(torch.isfinite(depth), depth, torch.zeros_like(depth))
    points = c + depth_f[..., None] * d_centre
    return {"image": image, "depth": depth, "points": points, "primitive": primitive}
