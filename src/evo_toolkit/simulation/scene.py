"""Procedural 3-D scenes of analytic primitives, and vectorised ray casting in torch.

World frame: the axes follow the camera convention with **y pointing down** (gravity along +y), x
and z horizontal. A camera with identity rotation looks horizontally along +z with its image rows
going down. With this choice :func:`evo_toolkit.geometry.frames.cam_to_ned` turns world poses into a
NED world with z down, as in TartanAir.

A scene is a closed room of 6 inward-facing planes (floor at ``y = room_max[1]``, ceiling at
``y = room_min[1]``), plus oriented boxes and spheres standing in a band along the walls, a window
rectangle on one wall (emissive; its brightness comes from the lighting preset), a point light under
the ceiling, and a box of **free space** (``free_min``, ``free_max``) that is at least
``clearance_m`` from every object and wall: trajectories stay inside it, so every ray from the
camera hits geometry at a positive depth.

Primitive ids: ``[0, 6)`` room planes (order: x-, x+, y- (ceiling), y+ (floor), z-, z+), then the
boxes, then the spheres. Every primitive has its own texture (``scene.textures[id]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import torch

from evo_toolkit.geometry.se3 import so3_exp
from evo_toolkit.simulation.textures import Texture, TextureAtlas, random_texture, texture_parts
from evo_toolkit.utils.checks import check_shape
from evo_toolkit.utils.seeding import make_generator

__all__ = ["RayHit", "Scene", "SceneKind"]

SceneKind = Literal["room", "corridor", "empty_room"]
_KINDS: tuple[str, ...] = ("room", "corridor", "empty_room")
_EPS = 1e-4


class RayHit(NamedTuple):
    """Nearest intersection of each ray.

    Attributes:
        t: ``(N,)`` ray parameter of the hit (``inf`` where nothing is hit). With directions whose
            camera-frame z component is 1, ``t`` is the z-depth.
        primitive: ``(N,)`` int64 primitive id (``-1`` where nothing is hit).
        uv: ``(N, 2)`` surface coordinates in metres.
        normal: ``(N, 3)`` unit surface normal facing the ray origin.
    """

    t: torch.Tensor
    primitive: torch.Tensor
    uv: torch.Tensor
    normal: torch.Tensor


@dataclass
class Scene:
    """A room with boxes and spheres (see the module docstring).

    Args:
        room_min: ``(3,)`` room corner, metres (world frame).
        room_max: ``(3,)`` opposite corner.
        box_centers: ``(B, 3)`` box centres.
        box_rotations: ``(B, 3, 3)`` world-from-box rotations.
        box_half_sizes: ``(B, 3)`` half extents along the box axes.
        sphere_centers: ``(S, 3)``.
        sphere_radii: ``(S,)``.
        textures: one texture per primitive (``6 + B + S`` entries).
        free_min: ``(3,)`` corner of the free-space box for the camera.
        free_max: ``(3,)``.
        light_position: ``(3,)`` point-light position.
        window: ``(plane_id, u0, u1, v0, v1)``: emissive rectangle in the uv coordinates of a wall.
        kind: the generator that made the scene.
        seed: its seed.
    """

    room_min: torch.Tensor
    room_max: torch.Tensor
    box_centers: torch.Tensor
    box_rotations: torch.Tensor
    box_half_sizes: torch.Tensor
    sphere_centers: torch.Tensor
    sphere_radii: torch.Tensor
    textures: list[Texture]
    free_min: torch.Tensor
    free_max: torch.Tensor
    light_position: torch.Tensor
    window: tuple[int, float, float, float, float] | None = None
    kind: str = "custom"
    seed: int | None = None
    _device_cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_shape(self.room_min, "3", "room_min")
        check_shape(self.room_max, "3", "room_max")
        check_shape(self.box_centers, "B 3", "box_centers")
        check_shape(self.box_rotations, "B 3 3", "box_rotations")
        check_shape(self.box_half_sizes, "B 3", "box_half_sizes")
        check_shape(self.sphere_centers, "S 3", "sphere_centers")
        check_shape(self.sphere_radii, "S", "sphere_radii")
        if not (self.room_max > self.room_min).all():
            raise ValueError("Scene: room_max must exceed room_min on every axis")
        if len(self.textures) != self.num_primitives:
            raise ValueError(f"Scene: {self.num_primitives} primitives but {len(self.textures)} textures")

    @property
    def num_boxes(self) -> int:
        """Number of boxes."""
        return int(self.box_centers.shape[0])

    @property
    def num_spheres(self) -> int:
        """Number of spheres."""
        return int(self.sphere_centers.shape[0])

    @property
    def num_primitives(self) -> int:
        """``6 + boxes + spheres``."""
        return 6 + self.num_boxes + self.num_spheres

    # ------------------------------------------------------------------ construction
    @classmethod
    def random(cls, seed: int, kind: SceneKind = "room", clearance_m: float = 0.4) -> Scene:
        """Generate a seeded random scene.

        Kinds:
            ``"room"``: 5-9 m x 2.6-3.6 m (height) x 5-9 m room, 6-14 boxes (resting on the floor with
            a random yaw, or floating with a random 3-D orientation) and 0-3 spheres in a 1 m band
            along the walls. ``"corridor"``: 2.4-3.2 m wide, 12-20 m long, objects in a 0.5 m band
            along the side walls. ``"empty_room"``: the 6 textured planes only (analytic tests).

        Args:
            seed: the seed; the same seed and kind give the same scene on every run and device.
            kind: ``"room"``, ``"corridor"`` or ``"empty_room"``.
            clearance_m: minimum distance between the free space and any object or wall.

        Returns:
            The scene (CPU float32 tensors).
        """
        if kind not in _KINDS:
            raise ValueError(f"Scene.random: kind must be one of {_KINDS}, got {kind!r}")
        g = make_generator(seed)

        def u(lo: float, hi: float) -> float:
            return lo + (hi - lo) * float(torch.rand((), generator=g, dtype=torch.float64))

        def ri(lo: int, hi: int) -> int:
            return int(torch.randint(lo, hi + 1, (), generator=g))

        height = u(2.6, 3.6)
        if kind == "corridor":
            lx, lz, band_x, band_z = u(2.4, 3.2), u(12.0, 20.0), 0.5, 0.8
            n_box, n_sph = ri(6, 12), ri(0, 2)
        elif kind == "room":
            lx, lz, band_x, band_z = u(5.0, 9.0), u(5.0, 9.0), 1.0, 1.0
            n_box, n_sph = ri(6, 14), ri(0, 3)
        else:
            lx, lz, band_x, band_z = u(4.0, 7.0), u(4.0, 7.0), 0.0, 0.0
            n_box, n_sph = 0, 0
        floor_y = 1.5  # the world origin is about 1.5 m above the floor
        room_min = torch.tensor([-lx / 2, floor_y - height, -lz / 2], dtype=torch.float64)
        room_max = torch.tensor([lx / 2, floor_y, lz / 2], dtype=torch.float64)
        inset = torch.tensor([band_x + clearance_m, 0.5, band_z + clearance_m], dtype=torch.float64)
        inset[1] = max(0.5, clearance_m)
        free_min = room_min + inset
        free_max = room_max - inset

        def pick_wall() -> tuple[bool, float]:
            """(against an x-wall?, band width); corridors only use the long side walls."""
            if kind == "corridor" or u(0.0, 1.0) < lz / (lx + lz):
                return True, band_x
            return False, band_z

        centers, rots, halves = [], [], []
        for _ in range(n_box):
            floating = u(0.0, 1.0) < 0.3
            use_x_wall, band = pick_wall()
            if floating:
                r_max = band / 2.0
                h = torch.tensor([u(0.1, 0.5), u(0.1, 0.5), u(0.1, 0.5)], dtype=torch.float64)
                h = h * min(1.0, 0.95 * r_max / float(h.norm()))
                rot = so3_exp(torch.randn(3, generator=g, dtype=torch.float64) * 1.5)
                radius = float(h.norm())
                cy = u(float(room_min[1]) + radius + 0.05, floor_y - radius - 0.05)
            else:
                hx, hz = u(0.15, 0.6), u(0.15, 0.6)
                s = min(1.0, 0.95 * (band / 2.0) / math.hypot(hx, hz))
                hx, hz = hx * s, hz * s
                hy = u(0.15, min(1.2, height / 2 - 0.1))
                h = torch.tensor([hx, hy, hz], dtype=torch.float64)
                yaw = u(-math.pi, math.pi)
                rot = so3_exp(torch.tensor([0.0, yaw, 0.0], dtype=torch.float64))
                radius = math.hypot(hx, hz)
                cy = floor_y - hy
            side = 1.0 if u(0.0, 1.0) < 0.5 else -1.0
            if use_x_wall:
                cx = side * (lx / 2 - band / 2)
                cz = u(float(room_min[2]) + radius, float(room_max[2]) - radius)
            else:
                cz = side * (lz / 2 - band / 2)
                cx = u(float(room_min[0]) + radius, float(room_max[0]) - radius)
            centers.append(torch.tensor([cx, cy, cz], dtype=torch.float64))
            rots.append(rot)
            halves.append(h)
        s_centers, s_radii = [], []
        for _ in range(n_sph):
            use_x_wall, band = pick_wall()
            r = u(0.15, 0.45 * band)
            side = 1.0 if u(0.0, 1.0) < 0.5 else -1.0
            cy = u(float(room_min[1]) + r + 0.1, floor_y - r)
            if use_x_wall:
                c = [side * (lx / 2 - band / 2), cy, u(float(room_min[2]) + r, float(room_max[2]) - r)]
            else:
                c = [u(float(room_min[0]) + r, float(room_max[0]) - r), cy, side * (lz / 2 - band / 2)]
            s_centers.append(torch.tensor(c, dtype=torch.float64))
            s_radii.append(r)

        n_prim = 6 + n_box + n_sph
        tex_seed = int(torch.randint(0, 2**30, (), generator=g))
        textures = [random_texture(tex_seed + 7 * i) for i in range(n_prim)]
        # window on one of the four walls (plane ids 0, 1, 4, 5), in that wall's uv coordinates
        wall = [0, 1, 4, 5][ri(0, 3)]
        wall_len = lz if wall in (0, 1) else lx
        ww, wh = min(u(1.0, 2.0), 0.6 * wall_len), u(0.8, 1.4)
        wc = u(-wall_len / 2 + ww / 2 + 0.1, wall_len / 2 - ww / 2 - 0.1)
        wy = u(float(room_min[1]) + 0.4 + wh / 2, floor_y - 0.8 - wh / 2)
        # uv of a wall: (horizontal coordinate along the wall, y), see _plane_axes
        window = (wall, wc - ww / 2, wc + ww / 2, wy - wh / 2, wy + wh / 2)
        lx_pos = u(float(free_min[0]), float(free_max[0]))
        lz_pos = u(float(free_min[2]), float(free_max[2]))
        light = torch.tensor([lx_pos, float(room_min[1]) + 0.3, lz_pos], dtype=torch.float64)

        def stack(xs: list[torch.Tensor], shape: tuple[int, ...]) -> torch.Tensor:
            return torch.stack(xs).float() if xs else torch.zeros(shape)

        return cls(
            room_min=room_min.float(),
            room_max=room_max.float(),
            box_centers=stack(centers, (0, 3)),
            box_rotations=stack(rots, (0, 3, 3)),
            box_half_sizes=stack(halves, (0, 3)),
            sphere_centers=stack(s_centers, (0, 3)),
            sphere_radii=torch.tensor(s_radii, dtype=torch.float32),
            textures=textures,
            free_min=free_min.float(),
            free_max=free_max.float(),
            light_position=light.float(),
            window=window,
            kind=kind,
            seed=seed,
        )

    # ------------------------------------------------------------------ queries
    def _tensors(self, device: torch.device) -> dict[str, torch.Tensor]:
        key = str(device)
        if key not in self._device_cache:
            self._device_cache[key] = {
                "room_min": self.room_min.to(device),
                "room_max": self.room_max.to(device),
                "box_c": self.box_centers.to(device),
                "box_r": self.box_rotations.to(device),
                "box_h": self.box_half_sizes.to(device),
                "sph_c": self.sphere_centers.to(device),
                "sph_r": self.sphere_radii.to(device),
            }
        return self._device_cache[key]

    @property
    def num_charts(self) -> int:
        """Texture charts: one per room plane, six per box (one per face), one per sphere."""
        return 6 + 6 * self.num_boxes + self.num_spheres

    def chart_rects(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Surface-coordinate rectangles of the texture charts (what :class:`TextureAtlas` bakes).

        Chart order: planes ``0..5`` (chart id = plane id), then box ``b`` face ``f`` at
        ``6 + 6 b + f`` with ``f = 2 * axis + (sign > 0)`` (the face whose box-frame normal is
        ``sign * e_axis``), then sphere ``s`` at ``6 + 6 B + s``. The rectangles bound the ``uv`` that
        :meth:`intersect` returns on each chart.

        Returns:
            ``rects`` ``(C, 4)`` float64 ``[u0, v0, u1, v1]`` (metres) and ``primitive`` ``(C,)`` int64.
        """
        lo, hi = self.room_min.double(), self.room_max.double()
        rects: list[list[float]] = []
        prims: list[int] = []
        for plane in range(6):
            ui, vi = _plane_axes(plane)
            rects.append([float(lo[ui]), float(lo[vi]), float(hi[ui]), float(hi[vi])])
            prims.append(plane)
        for b in range(self.num_boxes):
            h = self.box_half_sizes[b].double().tolist()
            for f in range(6):
                ax, sign = f // 2, (1.0 if f % 2 else -1.0)
                a1, a2 = (ax + 1) % 3, (ax + 2) % 3
                off = (ax * 2.0 + sign) * 3.1
                rects.append([off - h[a1], off - h[a2], off + h[a1], off + h[a2]])
                prims.append(6 + b)
        for i in range(self.num_spheres):
            r = float(self.sphere_radii[i])
            rects.append([-math.pi * r, -math.pi / 2 * r, math.pi * r, math.pi / 2 * r])
            prims.append(6 + self.num_boxes + i)
        return torch.tensor(rects, dtype=torch.float64).reshape(-1, 4), torch.tensor(prims, dtype=torch.int64)

    def primitive_view_distance(self) -> torch.Tensor:
        """Lower bound of the distance (m) from any point of the free space to each primitive, ``(P,)``.

        Planes: the gap between the free-space box and the plane; boxes and spheres: the distance from
        the free-space box to their bounding sphere (0 where they overlap). The texture atlas uses it
        to choose how fine a chart must be baked for a camera inside the free space.
        """
        fmin, fmax = self.free_min.double(), self.free_max.double()
        lo, hi = self.room_min.double(), self.room_max.double()
        gaps = torch.stack((fmin - lo, hi - fmax), -1).reshape(6)  # x-, x+, y-, y+, z-, z+
        out = [gaps.clamp_min(0.0)]

        def to_free_box(c: torch.Tensor) -> torch.Tensor:
            return torch.maximum(torch.maximum(fmin - c, c - fmax), torch.zeros_like(c)).norm(dim=-1)

        if self.num_boxes:
            cb = self.box_centers.double()
            out.append((to_free_box(cb) - self.box_half_sizes.double().norm(dim=-1)).clamp_min(0.0))
        if self.num_spheres:
            cs = self.sphere_centers.double()
            out.append((to_free_box(cs) - self.sphere_radii.double()).clamp_min(0.0))
        return torch.cat(out)

    def primitive_corners(self) -> torch.Tensor:
        """``(B + S, 8, 3)`` float64 world corners of each box and of each sphere's bounding cube."""
        pm = (-1.0, 1.0)
        signs = torch.tensor([[sx, sy, sz] for sx in pm for sy in pm for sz in pm], dtype=torch.float64)
        local = signs[None] * self.box_half_sizes.double()[:, None]
        boxes = torch.einsum("bij,bkj->bki", self.box_rotations.double(), local)
        boxes = boxes + self.box_centers.double()[:, None]
        radii = self.sphere_radii.double()[:, None, None]
        spheres = self.sphere_centers.double()[:, None] + signs[None] * radii
        return torch.cat((boxes, spheres))

    def texture_atlas(
        self, footprint_per_m: float, device: torch.device | str | None = None, oversample: float = 1.0
    ) -> TextureAtlas:
        """The baked noise textures of every chart (cached per device and footprint scale).

        Args:
            footprint_per_m: smallest pixel footprint per metre of distance the camera produces
                (``cos(widest ray angle) / fx``; 0 bakes every chart at full detail).
            device: where the atlas lives.
            oversample: texels per footprint (see :class:`TextureAtlas`).

        Returns:
            The atlas; chart ids as in :meth:`chart_rects`.
        """
        dev = torch.device(device) if device is not None else torch.device("cpu")
        key = f"atlas:{dev}:{footprint_per_m:.9g}:{oversample:.6g}"
        if key not in self._device_cache:
            noises, rects, min_fp = self._atlas_inputs(footprint_per_m)
            self._device_cache[key] = TextureAtlas(noises, rects, min_fp, device=dev, oversample=oversample)
        return self._device_cache[key]

    def texture_atlas_texels(self, footprint_per_m: float, oversample: float = 1.0) -> int:
        """Size (texels) of :meth:`texture_atlas` for these arguments, without baking it."""
        return TextureAtlas.estimate_texels(*self._atlas_inputs(footprint_per_m), oversample=oversample)

    def _atlas_inputs(self, footprint_per_m: float) -> tuple[list[Any], torch.Tensor, torch.Tensor]:
        rects, prims = self.chart_rects()
        noises = []
        for pid in prims.tolist():
            parts = texture_parts(self.textures[pid])
            noises.append(parts[0] if parts is not None else None)
        return noises, rects, self.primitive_view_distance()[prims] * float(footprint_per_m)

    def texture_table(self, device: torch.device | str | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-primitive texture rows for the fast renderer.

        Returns:
            ``(P, 13)`` float32 rows of :func:`texture_parts` and a ``(P,)`` bool mask of the
            primitives whose texture is a built-in kind (the others are evaluated per ray).
        """
        dev = torch.device(device) if device is not None else torch.device("cpu")
        key = f"texture_table:{dev}"
        if key not in self._device_cache:
            rows, known = [], []
            for tex in self.textures:
                parts = texture_parts(tex)
                known.append(parts is not None)
                flat = (0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0) + (0.0,) * 6
                rows.append(parts[1] if parts is not None else flat)
            self._device_cache[key] = (
                torch.tensor(rows, dtype=torch.float32, device=dev).reshape(-1, 13),
                torch.tensor(known, dtype=torch.bool, device=dev),
            )
        return self._device_cache[key]

    def distance_to_objects(self, points: torch.Tensor) -> torch.Tensor:
        """Lower bound of the distance (metres) from points ``(N, 3)`` to any box, sphere or wall."""
        check_shape(points, "N 3", "points")
        p = points.to(torch.float32)
        tt = self._tensors(p.device)
        d = torch.minimum((p - tt["room_min"]).amin(-1), (tt["room_max"] - p).amin(-1))
        if self.num_boxes:
            local = torch.einsum("bji,nbj->nbi", tt["box_r"], p[:, None, :] - tt["box_c"][None])
            q = local.abs() - tt["box_h"][None]
            outside = q.clamp_min(0).norm(dim=-1) + q.amax(-1).clamp(max=0)
            d = torch.minimum(d, outside.amin(-1))
        if self.num_spheres:
            ds = (p[:, None, :] - tt["sph_c"][None]).norm(dim=-1) - tt["sph_r"][None]
            d = torch.minimum(d, ds.amin(-1))
        return d

    def intersect(self, origins: torch.Tensor, dirs: torch.Tensor) -> RayHit:
        """Cast rays and return the nearest hit.

        Args:
            origins: ``(N, 3)`` ray origins (world, metres), or ``(3,)`` shared by all rays.
            dirs: ``(N, 3)`` ray directions (need not be unit; ``t`` is in units of ``|dir|``).

        Returns:
            :class:`RayHit` (float32 on the device of ``dirs``).
        """
        check_shape(dirs, "N 3", "dirs")
        d = dirs.to(torch.float32)
        o = origins.to(device=d.device, dtype=torch.float32)
        if o.dim() == 1:
            o = o.expand_as(d)
        check_shape(o, "N 3", "origins")
        n = d.shape[0]
        tt = self._tensors(d.device)
        d_safe = torch.where(d.abs() < 1e-12, torch.full_like(d, 1e-12), d)

        # room: inward planes; the exit point from inside is the smallest positive t over the slabs
        lo, hi = tt["room_min"], tt["room_max"]
        t_lo = (lo - o) / d_safe  # planes 0, 2, 4 (x-, y-, z-)
        t_hi = (hi - o) / d_safe  # planes 1, 3, 5
        t_planes = torch.stack((t_lo, t_hi), dim=-1).reshape(n, 6)  # order x-, x+, y-, y+, z-, z+
        t_planes = torch.where(t_planes > _EPS, t_planes, torch.full_like(t_planes, math.inf))
        t_best, prim = t_planes.min(dim=-1)

        face_axis = torch.zeros(n, dtype=torch.int64, device=d.device)
        box_local_hit: torch.Tensor | None = None
        if self.num_boxes:
            R = tt["box_r"]  # (B, 3, 3) world_from_box
            ol = torch.einsum("bji,nbj->nbi", R, o[:, None, :] - tt["box_c"][None])  # R^T (o - c)
            dl = torch.einsum("bji,nj->nbi", R, d)
            dl = torch.where(dl.abs() < 1e-12, torch.full_like(dl, 1e-12), dl)
            h = tt["box_h"][None]
            t1 = (-h - ol) / dl
            t2 = (h - ol) / dl
            tmin_ax = torch.minimum(t1, t2)
            tmax = torch.maximum(t1, t2).amin(-1)
            tmin, axis = tmin_ax.max(dim=-1)
            hit = (tmin <= tmax) & (tmin > _EPS)
            t_box = torch.where(hit, tmin, torch.full_like(tmin, math.inf))
            tb, bi = t_box.min(dim=-1)
            better = tb < t_best
            t_best = torch.where(better, tb, t_best)
            prim = torch.where(better, 6 + bi, prim)
            sel_axis = axis.gather(1, bi[:, None])[:, 0]
            face_axis = torch.where(better, sel_axis, face_axis)
            box_local_hit = (
                ol.gather(1, bi[:, None, None].expand(n, 1, 3))[:, 0]
                + tb[:, None] * dl.gather(1, bi[:, None, None].expand(n, 1, 3))[:, 0]
            )
        if self.num_spheres:
            oc = o[:, None, :] - tt["sph_c"][None]
            a = (d * d).sum(-1)[:, None]
            b = (oc * d[:, None, :]).sum(-1)
            c = (oc * oc).sum(-1) - tt["sph_r"][None] ** 2
            disc = b * b - a * c
            sq = disc.clamp_min(0).sqrt()
            t_near = (-b - sq) / a
            ts = torch.where((disc >= 0) & (t_near > _EPS), t_near, torch.full_like(t_near, math.inf))
            tsb, si = ts.min(dim=-1)
            better = tsb < t_best
            t_best = torch.where(better, tsb, t_best)
            prim = torch.where(better, 6 + self.num_boxes + si, prim)

        hit_any = torch.isfinite(t_best)
        prim = torch.where(hit_any, prim, torch.full_like(prim, -1))
        t_fin = torch.where(hit_any, t_best, torch.zeros_like(t_best))
        p = o + t_fin[:, None] * d
        uv = torch.zeros(n, 2, device=d.device, dtype=torch.float32)
        normal = torch.zeros(n, 3, device=d.device, dtype=torch.float32)

        # planes: axes of plane k (normal axis k // 2): uv = the two other world coordinates
        is_plane = (prim >= 0) & (prim < 6)
        axis_p = prim.clamp(0, 5) // 2
        u_idx = torch.tensor([2, 0, 0], device=d.device)[axis_p]  # x-walls: (z, y); floor/ceiling: (x, z)
        v_idx = torch.tensor([1, 2, 1], device=d.device)[axis_p]  # z-walls: (x, y)
        uv_plane = torch.stack((p.gather(1, u_idx[:, None])[:, 0], p.gather(1, v_idx[:, None])[:, 0]), -1)
        sign = torch.where(prim % 2 == 0, 1.0, -1.0)  # inward normal: +axis for the min plane
        n_plane = torch.nn.functional.one_hot(axis_p, 3).to(torch.float32) * sign[:, None]
        uv = torch.where(is_plane[:, None], uv_plane, uv)
        normal = torch.where(is_plane[:, None], n_plane, normal)

        if self.num_boxes and box_local_hit is not None:
            is_box = (prim >= 6) & (prim < 6 + self.num_boxes)
            bi_all = (prim - 6).clamp(0, self.num_boxes - 1)
            lp = box_local_hit
            ax = face_axis
            a1 = (ax + 1) % 3
            a2 = (ax + 2) % 3
            face_sign = torch.sign(lp.gather(1, ax[:, None])[:, 0])
            uv_box = torch.stack((lp.gather(1, a1[:, None])[:, 0], lp.gather(1, a2[:, None])[:, 0]), -1)
            uv_box = uv_box + (ax.to(torch.float32) * 2.0 + face_sign)[:, None] * 3.1  # decorrelate faces
            n_local = torch.nn.functional.one_hot(ax, 3).to(torch.float32) * face_sign[:, None]
            n_box = torch.einsum("nij,nj->ni", tt["box_r"][bi_all], n_local)
            uv = torch.where(is_box[:, None], uv_box, uv)
            normal = torch.where(is_box[:, None], n_box, normal)
        if self.num_spheres:
            is_sph = prim >= 6 + self.num_boxes
            si_all = (prim - 6 - self.num_boxes).clamp(0, self.num_spheres - 1)
            cen = tt["sph_c"][si_all]
            rad = tt["sph_r"][si_all]
            nv = (p - cen) / rad[:, None]
            az = torch.atan2(nv[:, 0], nv[:, 2])
            el = torch.asin(nv[:, 1].clamp(-1.0, 1.0))
            uv_s = torch.stack((az * rad, el * rad), -1)
            uv = torch.where(is_sph[:, None], uv_s, uv)
            normal = torch.where(is_sph[:, None], nv, normal)
        # face the ray origin
        flip = (normal * d).sum(-1) > 0
        normal = torch.where(flip[:, None], -normal, normal)
        t_out = torch.where(hit_any, t_best, torch.full_like(t_best, math.inf))
        return RayHit(t_out, prim, uv, normal)

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly description of the scene (for ``meta.json``)."""
        return {
            "kind": self.kind,
            "seed": self.seed,
            "room_min": self.room_min.tolist(),
            "room_max": self.room_max.tolist(),
            "free_min": self.free_min.tolist(),
            "free_max": self.free_max.tolist(),
            "num_boxes": self.num_boxes,
            "num_spheres": self.num_spheres,
            "light_position": self.light_position.tolist(),
            "window": list(self.window) if self.window is not None else None,
            "textures": [t.to_dict() for t in self.textures],
        }


def _plane_axes(plane: int) -> tuple[int, int]:
    """World coordinate indices used as (u, v) on room plane ``plane``."""
    axis = plane // 2
    return ((2, 1), (0, 2), (0, 1))[axis]
