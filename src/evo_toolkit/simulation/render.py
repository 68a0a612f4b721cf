"""Vectorised ray-cast renderer of :class:`~evo_toolkit.simulation.scene.Scene` (intensity + depth).

One ray per pixel centre (or an odd ``k x k`` stratified grid per pixel with ``supersample=k``, whose
centre sample gives depth), cast through the scene in chunks, all pixels at once; runs wherever the
pose tensor lives (CPU or CUDA). Shading is diffuse only, without shadows or inter-reflections:

``radiance = albedo * (ambient + diffuse * max(0, n.l) / (1 + (d / d0)^2)) + window_radiance * in_window``

``image = clip(gain * radiance + offset, 0, 1)`` (plus the optional low-light noise of the lighting
state). The image is "linear-ish" scene intensity (no camera response curve); the event simulator
takes its log. Textures are anti-aliased by their pixel footprint (``z / fx`` over the cosine of the
incidence angle).

Two implementations give the same geometry:

* the **fast path** (default): ray directions cached per camera; one shared camera centre, so each
  box's ray-frame origin is computed once; boxes and spheres are culled to the screen rectangle of
  their projected bounding corners (only those rays are tested); uv, normals and the stripes/checkers
  patterns are vectorised over all primitives; noise textures are read from a mip-mapped
  :class:`~evo_toolkit.simulation.textures.TextureAtlas` baked once per scene and camera
  (``bake_textures=False`` evaluates them per ray instead). Depth, primitive ids and points equal the
  reference up to float rounding; the baked images match the per-ray ones within the tolerance that
  ``tests/simulation/test_render.py`` checks (mean abs < 0.01, p99 < 0.05).
* the **reference path** (``reference=True``): the first, straightforward implementation
  (:func:`shade`, :meth:`Scene.intersect` on flat ray chunks, textures per primitive and ray), kept
  for benchmarks and tests.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import torch

from evo_toolkit.geometry.pinhole import PinholeCamera
from evo_toolkit.simulation.lighting import LightingState, apply_sensor_noise
from evo_toolkit.simulation.scene import _EPS, Scene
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
    bake_textures: bool = False,
    reference: bool = False,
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
        bake_textures: fast path only: read noise textures from the scene's baked atlas
            (:meth:`Scene.texture_atlas`, built at the first call for this camera and cached on the
            scene: one-off cost of about 1 µs per texel, 0.5-5 M texels, worth it for sequences, not
            for one view); ``False`` evaluates them per ray, as the reference does.
        reference: use the reference implementation (module docstring) instead of the fast path.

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
    if not reference:
        return _render_fast(
            scene, camera, T_world_cam, lighting, supersample, antialias, chunk_rays, bake_textures
        )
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


# ---------------------------------------------------------------------------------------------------
# fast path
# ---------------------------------------------------------------------------------------------------
_RAYS: OrderedDict[tuple[object, ...], torch.Tensor] = OrderedDict()


def _camera_rays(camera: PinholeCamera, k: int, device: torch.device) -> torch.Tensor:
    """``(3, k*k, H, W)`` camera-frame ray directions (z = 1), component- then sample-major; cached."""
    key = (camera.height, camera.width, camera.fx, camera.fy, camera.cx, camera.cy, k, str(device))
    if key in _RAYS:
        _RAYS.move_to_end(key)
        return _RAYS[key]
    h, w = camera.height, camera.width
    offs = (torch.arange(k, device=device, dtype=torch.float32) - (k - 1) / 2) / k
    oy, ox = torch.meshgrid(offs, offs, indexing="ij")
    ys = torch.arange(h, device=device, dtype=torch.float32)
    xs = torch.arange(w, device=device, dtype=torch.float32)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    px = (gx.reshape(1, -1) + ox.reshape(-1, 1)).reshape(-1)
    py = (gy.reshape(1, -1) + oy.reshape(-1, 1)).reshape(-1)
    dirs = torch.stack(((px - camera.cx) / camera.fx, (py - camera.cy) / camera.fy, torch.ones_like(px)))
    dirs = dirs.reshape(3, k * k, h, w)
    _RAYS[key] = dirs
    while len(_RAYS) > 8:
        _RAYS.popitem(last=False)
    return dirs


def _footprint_per_m(camera: PinholeCamera) -> float:
    """Smallest pixel footprint per metre of distance: ``cos(widest ray angle) / fx``."""
    x = max(abs(-0.5 - camera.cx), abs(camera.width - 0.5 - camera.cx)) / camera.fx
    y = max(abs(-0.5 - camera.cy), abs(camera.height - 0.5 - camera.cy)) / camera.fy
    return 1.0 / math.sqrt(1.0 + x * x + y * y) / camera.fx


def _screen_rects(
    scene: Scene, R: torch.Tensor, c: torch.Tensor, camera: PinholeCamera  # noqa: N803
) -> list[tuple[int, int, int, int] | None]:
    """Pixel rectangle ``(y0, y1, x0, x1)`` (end-exclusive) that may see each box/sphere, ``None`` if none.

    Conservative: the projection of a convex object in front of the camera lies in the convex hull of
    its projected corners; a margin of one pixel covers sub-pixel samples and rounding. Objects with a
    corner near or behind the camera plane get the whole image (unless entirely behind it).
    """
    key = "corners64"
    if key not in scene._device_cache:
        scene._device_cache[key] = scene.primitive_corners()
    corners = scene._device_cache[key]
    if corners.shape[0] == 0:
        return []
    pc = (corners - c.to(torch.float64).cpu()) @ R.to(torch.float64).cpu()  # R^T (p - c)
    z = pc[..., 2]
    behind = (z <= _EPS).all(-1).tolist()
    near = (z <= 1e-3).any(-1).tolist()
    zs = z.clamp_min(1e-3)
    u = camera.fx * pc[..., 0] / zs + camera.cx
    v = camera.fy * pc[..., 1] / zs + camera.cy
    bounds = torch.stack((v.amin(-1), v.amax(-1), u.amin(-1), u.amax(-1)), -1).clamp(-1e6, 1e6).tolist()
    h, w = camera.height, camera.width
    out: list[tuple[int, int, int, int] | None] = []
    for i, (vmin, vmax, umin, umax) in enumerate(bounds):
        if behind[i]:
            out.append(None)
            continue
        if near[i]:
            out.append((0, h, 0, w))
            continue
        y0, y1 = max(0, math.floor(vmin) - 1), min(h, math.ceil(vmax) + 2)
        x0, x1 = max(0, math.floor(umin) - 1), min(w, math.ceil(umax) + 2)
        out.append((y0, y1, x0, x1) if (y0 < y1 and x0 < x1) else None)
    return out


def _fast_tensors(scene: Scene, o: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-frame constants on ``o``'s device, component-major.

    Box-frame origins ``R_b^T (o - c_b)``, slab numerators, sphere terms, per-chart surface normals.
    """
    tt = scene._tensors(o.device)
    out = dict(tt)
    key = f"fast:{o.device}"
    if key not in scene._device_cache:
        nb = scene.num_boxes
        normals = torch.zeros(3, scene.num_charts, dtype=torch.float32)
        for plane in range(6):
            normals[plane // 2, plane] = 1.0 if plane % 2 == 0 else -1.0  # inward
        for b in range(nb):
            for f in range(6):
                normals[:, 6 + 6 * b + f] = scene.box_rotations[b, :, f // 2] * (1.0 if f % 2 else -1.0)
        scene._device_cache[key] = {
            "chart_normals": normals.to(o.device),
            "box_rt9": tt["box_r"].transpose(1, 2).reshape(nb, 9).T.contiguous(),  # (9, B) rows of R^T
        }
    out.update(scene._device_cache[key])
    if scene.num_boxes:
        ol = torch.einsum("bji,bj->bi", tt["box_r"], o[None, :] - tt["box_c"])
        out["box_ol"] = ol.T.contiguous()  # (3, B)
        out["box_n1"] = (-tt["box_h"] - ol).T.contiguous()
        out["box_n2"] = (tt["box_h"] - ol).T.contiguous()
        # IEEE division handles rays parallel to a slab unless the origin lies exactly on its plane
        out["box_exact_zero"] = torch.tensor(bool((out["box_n1"] == 0).any() or (out["box_n2"] == 0).any()))
    if scene.num_spheres:
        oc = o[None, :] - tt["sph_c"]
        out["sph_oc"] = oc
        out["sph_cc"] = (oc * oc).sum(-1) - tt["sph_r"] ** 2
    return out


def _min_update(t_best: torch.Tensor, prim: torch.Tensor, t: torch.Tensor, pid: torch.Tensor | int) -> None:
    """In place: where ``t < t_best``, take ``t`` and ``pid`` (ties keep the earlier primitive)."""
    better = t < t_best
    t_best.copy_(torch.where(better, t, t_best))
    if isinstance(pid, int):
        prim.masked_fill_(better, pid)
    else:
        prim.copy_(torch.where(better, pid, prim))


def _cast_band(
    scene: Scene,
    tf: dict[str, torch.Tensor],
    o: torch.Tensor,
    d: torch.Tensor,
    rects: list[tuple[int, int, int, int] | None],
    row0: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Nearest hit ``t`` ``(S, hb, W)`` and primitive id of the rays ``d`` ``(3, S, hb, W)``."""
    lo, hi = tf["room_min"], tf["room_max"]
    inside = bool(((o - lo).min() > 1e-3) & ((hi - o).min() > 1e-3))
    if inside and float(d.abs().amax()) < 1e3:
        # from inside the room the exit plane of each axis is the one the ray points to: t > 0
        # (>= 1e-3 / 1e3 > EPS); the order x, y, z with strict < keeps the reference's tie-breaking
        def exit_plane(a: int) -> tuple[torch.Tensor, torch.Tensor]:
            pos = d[a] >= 0
            t_a = torch.where(pos, hi[a] - o[a], o[a] - lo[a]) / d[a].abs()
            return t_a, pos.to(torch.int64) + 2 * a

        t_best, prim = exit_plane(0)
        for a in (1, 2):
            _min_update(t_best, prim, *exit_plane(a))
    else:
        d_safe = torch.where(d.abs() < 1e-12, torch.full_like(d, 1e-12), d)
        t_all = torch.cat(((lo - o)[:, None, None, None] / d_safe, (hi - o)[:, None, None, None] / d_safe))
        t_all = torch.where(t_all > _EPS, t_all, torch.full_like(t_all, math.inf))
        t_planes = t_all[[0, 3, 1, 4, 2, 5]]  # order x-, x+, y-, y+, z-, z+
        t_best, prim = t_planes.min(dim=0)
    a_all: torch.Tensor | None = None
    nb = scene.num_boxes
    hb = d.shape[2]
    for i, rect in enumerate(rects):
        if rect is None:
            continue
        y0, y1 = max(rect[0] - row0, 0), min(rect[1] - row0, hb)
        if y0 >= y1:
            continue
        x0, x1 = rect[2], rect[3]
        ds = d[:, :, y0:y1, x0:x1]
        sub_shape = ds.shape[1:]
        ds = ds.reshape(3, -1)
        if i < nb:
            dl = tf["box_rt9"][:, i].reshape(3, 3) @ ds  # R^T d, (3, m)
            if bool(tf["box_exact_zero"]):
                dl = torch.where(dl.abs() < 1e-12, torch.full_like(dl, 1e-12), dl)
            t1 = tf["box_n1"][:, i : i + 1] / dl
            t2 = tf["box_n2"][:, i : i + 1] / dl
            near = torch.minimum(t1, t2)
            far = torch.maximum(t1, t2)
            tmin = torch.maximum(torch.maximum(near[0], near[1]), near[2])
            tmax = torch.minimum(torch.minimum(far[0], far[1]), far[2])
            hit = (tmin <= tmax) & (tmin > _EPS)
        else:
            j = i - nb
            if a_all is None:
                a_all = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
            a = a_all[:, y0:y1, x0:x1].reshape(-1)
            oc = tf["sph_oc"][j]
            b = oc[0] * ds[0] + oc[1] * ds[1] + oc[2] * ds[2]
            disc = b * b - a * tf["sph_cc"][j]
            tmin = (-b - disc.clamp_min(0).sqrt()) / a
            hit = (disc >= 0) & (tmin > _EPS)
        t_cand = torch.where(hit, tmin, torch.full_like(tmin, math.inf)).reshape(sub_shape)
        _min_update(t_best[:, y0:y1, x0:x1], prim[:, y0:y1, x0:x1], t_cand, 6 + i)
    return t_best.reshape(-1), prim.reshape(-1)


def _surface(
    scene: Scene,
    tf: dict[str, torch.Tensor],
    o: torch.Tensor,
    d: torch.Tensor,
    t: torch.Tensor,
    prim: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Surface quantities of flat component-major rays ``d`` ``(3, N)``.

    Returns points ``(3, N)``, uv ``(2, N)``, normals ``(3, N)`` (not yet facing the origin), chart
    ids, primitive ids (-1: no hit) and finite ``t``.
    """
    hit_any = torch.isfinite(t)
    prim = torch.where(hit_any, prim, torch.full_like(prim, -1))
    t_fin = torch.where(hit_any, t, torch.zeros_like(t))
    p = o[:, None] + t_fin[None] * d
    # planes (the default; boxes and spheres overwrite their rays)
    axis_p = prim.clamp(0, 5) // 2
    u_idx = torch.tensor([2, 0, 0], device=d.device)[axis_p]
    v_idx = torch.tensor([1, 2, 1], device=d.device)[axis_p]
    uv = torch.cat((p.gather(0, u_idx[None]), p.gather(0, v_idx[None])))
    chart = prim.clamp_min(0)
    nb, ns = scene.num_boxes, scene.num_spheres
    sph: tuple[torch.Tensor, torch.Tensor] | None = None
    if nb:
        idx = ((prim >= 6) & (prim < 6 + nb)).nonzero().squeeze(1)
        if idx.numel():
            bi = prim[idx] - 6
            rt = tf["box_rt9"].index_select(1, bi)  # (9, m)
            dd = d[:, idx]
            rows_ = [rt[3 * r] * dd[0] + rt[3 * r + 1] * dd[1] + rt[3 * r + 2] * dd[2] for r in range(3)]
            dl = torch.stack(rows_)
            dl = torch.where(dl.abs() < 1e-12, torch.full_like(dl, 1e-12), dl)
            t1 = tf["box_n1"].index_select(1, bi) / dl
            t2 = tf["box_n2"].index_select(1, bi) / dl
            _, ax = torch.minimum(t1, t2).max(dim=0)
            lp = tf["box_ol"].index_select(1, bi) + t_fin[idx][None] * dl
            face_sign = torch.sign(lp.gather(0, ax[None])[0])
            off = (ax.to(torch.float32) * 2.0 + face_sign) * 3.1
            uv_box = torch.cat((lp.gather(0, ((ax + 1) % 3)[None]), lp.gather(0, ((ax + 2) % 3)[None]))) + off
            uv[:, idx] = uv_box
            chart[idx] = 6 + 6 * bi + 2 * ax + (face_sign > 0).to(torch.int64)
    if ns:
        idx = (prim >= 6 + nb).nonzero().squeeze(1)
        if idx.numel():
            si = prim[idx] - 6 - nb
            rad = tf["sph_r"][si]
            nv = (p[:, idx] - tf["sph_c"][si].T) / rad[None]
            az = torch.atan2(nv[0], nv[2])
            el = torch.asin(nv[1].clamp(-1.0, 1.0))
            uv[:, idx] = torch.stack((az * rad, el * rad))
            chart[idx] = 6 + 6 * nb + si
            sph = (idx, nv)
    normal = tf["chart_normals"].index_select(1, chart)
    if sph is not None:
        normal[:, sph[0]] = sph[1]
    return p, uv, normal, chart, prim, t_fin


def _albedo(
    scene: Scene,
    prim: torch.Tensor,
    chart: torch.Tensor,
    uv: torch.Tensor,
    footprint: torch.Tensor | None,
    atlas: object | None,
) -> torch.Tensor:
    """Albedo of every ray (``uv`` ``(2, N)``): vectorised patterns + atlas noise, per ray where needed."""
    from evo_toolkit.simulation.textures import TextureAtlas, _texture_albedo_planar

    n = prim.shape[0]
    hit = prim >= 0
    if isinstance(atlas, TextureAtlas):
        table, known = scene.texture_table(prim.device)
        channels = atlas._sample_planar(chart, uv[0], uv[1], footprint)
        params = table.T.index_select(1, prim.clamp_min(0))
        albedo = _texture_albedo_planar(params, uv[0], uv[1], footprint, channels)
        albedo = torch.where(hit, albedo, torch.zeros_like(albedo))
        per_ray = [i for i, k in enumerate(known.tolist()) if not k]
    else:
        albedo = torch.zeros(n, device=uv.device, dtype=torch.float32)
        per_ray = list(range(scene.num_primitives))
    if per_ray:
        order = torch.argsort(prim)
        counts = torch.bincount(prim + 1, minlength=scene.num_primitives + 1).tolist()
        starts = [sum(counts[: i + 1]) for i in range(scene.num_primitives)]
        for pid_ in per_ray:
            cnt = counts[pid_ + 1]
            if cnt == 0:
                continue
            idx = order[starts[pid_] : starts[pid_] + cnt]
            fp = footprint[idx] if footprint is not None else None
            albedo[idx] = scene.textures[pid_](uv[:, idx].T.contiguous(), fp).to(torch.float32)
    return albedo


def _render_fast(
    scene: Scene,
    camera: PinholeCamera,
    T_world_cam: torch.Tensor,  # noqa: N803
    lighting: LightingState,
    supersample: int,
    antialias: bool,
    chunk_rays: int,
    bake_textures: bool,
) -> dict[str, torch.Tensor]:
    device = T_world_cam.device
    R = T_world_cam[:3, :3].to(torch.float32)
    c = T_world_cam[:3, 3].to(torch.float32)
    h, w = camera.height, camera.width
    k = supersample
    kk = k * k
    dirs = (R @ _camera_rays(camera, k, device).reshape(3, -1)).reshape(3, kk, h, w)
    rects = _screen_rects(scene, T_world_cam[:3, :3], T_world_cam[:3, 3], camera)
    tf = _fast_tensors(scene, c)
    atlas = None
    if bake_textures:
        atlas = scene.texture_atlas(_footprint_per_m(camera) if antialias else 0.0, device)
    light = scene.light_position.to(device=device, dtype=torch.float32)
    rad = torch.empty(kk, h, w, device=device, dtype=torch.float32)
    tz = torch.empty(kk, h, w, device=device, dtype=torch.float32)
    prim_out = torch.empty(kk, h, w, device=device, dtype=torch.int64)
    rows = max(1, chunk_rays // (kk * w))
    for r0 in range(0, h, rows):
        r1 = min(h, r0 + rows)
        d_img = dirs[:, :, r0:r1].contiguous()
        t, prim = _cast_band(scene, tf, c, d_img, rects, r0)
        d = d_img.reshape(3, -1)
        p, uv, normal, chart, prim, t_fin = _surface(scene, tf, c, d, t, prim)
        dot = normal[0] * d[0] + normal[1] * d[1] + normal[2] * d[2]
        sgn = torch.where(dot > 0, -1.0, 1.0)  # normals face the ray origin
        dlen = torch.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        cos_inc = (dot.abs() / dlen).clamp_min(0.2)
        footprint = t_fin / camera.fx / cos_inc if antialias else None
        albedo = _albedo(scene, prim, chart, uv, footprint, atlas)
        to_light = light[:, None] - p
        dist = torch.sqrt(to_light[0] ** 2 + to_light[1] ** 2 + to_light[2] ** 2).clamp_min(1e-6)
        ndl = normal[0] * to_light[0] + normal[1] * to_light[1] + normal[2] * to_light[2]
        ndotl = (sgn * ndl / dist).clamp_min(0.0)
        falloff = 1.0 / (1.0 + (dist / lighting.light_falloff_m) ** 2)
        radiance = albedo * (lighting.ambient + lighting.diffuse * ndotl * falloff)
        if scene.window is not None and lighting.window_radiance > 0:
            wall, u0, u1, v0, v1 = scene.window
            uu, vv = uv[0], uv[1]
            in_win = (prim == wall) & (uu >= u0) & (uu <= u1) & (vv >= v0) & (vv <= v1)
            radiance = radiance + lighting.window_radiance * in_win.to(radiance.dtype)
        shape = (kk, r1 - r0, w)
        rad[:, r0:r1] = radiance.reshape(shape)
        tz[:, r0:r1] = torch.where(prim >= 0, t, torch.full_like(t, math.inf)).reshape(shape)
        prim_out[:, r0:r1] = prim.reshape(shape)
    centre = kk // 2
    image = rad.mean(0) if kk > 1 else rad[0]
    image = (lighting.gain * image + lighting.offset).clamp(0.0, 1.0)
    image = apply_sensor_noise(image, lighting)
    depth = tz[centre]
    depth_f = torch.where(torch.isfinite(depth), depth, torch.zeros_like(depth))
    points = c + depth_f[..., None] * dirs[:, centre].permute(1, 2, 0)
    return {"image": image, "depth": depth, "points": points, "primitive": prim_out[centre]}
