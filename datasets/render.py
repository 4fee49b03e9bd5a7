"""A small RGB-D renderer for synthetic sessions: a static scene ray-cast once, a hand rasterised
per frame, and the sensor's colour and depth effects.

Static scene (table, floor, wall, object, stand, distractor) — :func:`render_static`, numba, once
per session: per-pixel rays against analytic solids (planes, spheres, vertical capped cylinders,
axis-aligned boxes), Lambertian shading of textured albedo, shadows cast by the solids. Result:
shaded colour (uint8), the z-depth of the front surface (m, inf where the ray meets nothing) and
where the table top is seen.

Hand — :func:`draw_hand`, numba, per frame, only inside each primitive's screen bounding box:
capsules (bones, palm edges, forearm), triangles (palm faces) and one-sided discs (the paper
markers), z-buffered against the static scene. Every pixel also records which marker, if any, is its
front surface; a marker is visible when its centre pixel shows it or enough of its disc does.

:class:`FrameRenderer` puts the two together per frame: the hand's shadow on the table
(:func:`cast_hand_shadows`, a ray to the light from each table pixel near it) and, when asked,
motion blur (the colour is the mean of the hand at two instants of the exposure).

Sensor — :func:`apply_sensor`, numba, per frame: a global (per-channel) gain, additive colour noise;
depth with the Xtion axial noise σ(z) = 0.0012 + 0.0019·(z − 0.4)² m, quantised in disparity to
1/8 px (baseline 0.075 m), invalid (NaN) outside the range, at depth discontinuities and where a
dropout field says so. Noise and dropout fields are drawn once per session and read at a random
offset each frame.

Rays: pixel (u, v) has direction ((u − cx)/fx, (v − cy)/fy, 1) in the camera frame, so the ray
parameter is the z-depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

#: Values of the per-pixel ident buffer: nothing of the hand, skin, or (0–20) that marker.
NO_SURFACE = -1
SKIN_ID = 64


# --------------------------------------------------------------------------------------------
# Static scene (numba, once per session)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Surface:
    """One analytic surface of the static scene, in the task frame (m).

    kind: "plane" (params: normal (3), offset d with n·p = d), "sphere" (centre, radius),
    "cylinder" (centre, radius, height; vertical axis, capped), "box" (centre, size; axis-aligned).
    albedo: (3,) in [0, 1]; texture: "none", "wood", "tiles", "wall", "speckle".
    """

    kind: str
    params: tuple
    albedo: tuple[float, float, float]
    texture: str = "none"


_KINDS = {"plane": 0, "sphere": 1, "cylinder": 2, "box": 3}
_TEXTURES = {"none": 0, "wood": 1, "tiles": 2, "wall": 3, "speckle": 4}


def _pack(surfaces: list[Surface]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Surfaces as arrays for the kernel: kinds (S,), params (S, 8), albedo (S, 3), textures (S,)."""
    kinds = np.array([_KINDS[s.kind] for s in surfaces], np.int64)
    params = np.zeros((len(surfaces), 8))
    for i, s in enumerate(surfaces):
        flat = np.concatenate([np.atleast_1d(np.asarray(p, float)) for p in s.params])
        params[i, : len(flat)] = flat
    albedo = np.array([s.albedo for s in surfaces], float).reshape(-1, 3)
    textures = np.array([_TEXTURES[s.texture] for s in surfaces], np.int64)
    return kinds, params, albedo, textures


@njit(cache=True, inline="always")
def _ray_surface(kind, q, ox, oy, oz, dx, dy, dz):
    """(t, nx, ny, nz) of the ray o + t·d against one surface; t = inf when missed."""
    inf = np.inf
    if kind == 0:
        den = q[0] * dx + q[1] * dy + q[2] * dz
        if den == 0.0:
            return inf, 0.0, 0.0, 1.0
        t = (q[3] - (q[0] * ox + q[1] * oy + q[2] * oz)) / den
        return (t if t > 1e-6 else inf), q[0], q[1], q[2]
    if kind == 1:
        cx, cy, cz = ox - q[0], oy - q[1], oz - q[2]
        a = dx * dx + dy * dy + dz * dz
        b = dx * cx + dy * cy + dz * cz
        c = cx * cx + cy * cy + cz * cz - q[3] * q[3]
        h = b * b - a * c
        if h < 0.0:
            return inf, 0.0, 0.0, 1.0
        t = (-b - np.sqrt(h)) / a
        if t <= 1e-6:
            return inf, 0.0, 0.0, 1.0
        return t, (cx + t * dx) / q[3], (cy + t * dy) / q[3], (cz + t * dz) / q[3]
    if kind == 2:
        cx, cy, cz = ox - q[0], oy - q[1], oz - q[2]
        r, hh = q[3], q[4] / 2
        best, nx, ny, nz = inf, 0.0, 0.0, 1.0
        a = dx * dx + dy * dy
        if a > 0.0:
            b = dx * cx + dy * cy
            c = cx * cx + cy * cy - r * r
            h = b * b - a * c
            if h >= 0.0:
                t = (-b - np.sqrt(h)) / a
                if t > 1e-6 and abs(cz + t * dz) <= hh:
                    best, nx, ny, nz = t, (cx + t * dx) / r, (cy + t * dy) / r, 0.0
        if dz != 0.0:
            cap = hh if cz > 0.0 else -hh
            t = (cap - cz) / dz
            px, py = cx + t * dx, cy + t * dy
            if t > 1e-6 and t < best and px * px + py * py <= r * r:
                best, nx, ny, nz = t, 0.0, 0.0, (1.0 if cap > 0.0 else -1.0)
        return best, nx, ny, nz
    # axis-aligned box: slabs
    o3 = (ox, oy, oz)
    d3 = (dx, dy, dz)
    enter, leave, axis, sign = -inf, inf, 0, 1.0
    for k in range(3):
        lo = q[k] - q[3 + k] / 2
        hi = q[k] + q[3 + k] / 2
        if d3[k] == 0.0:
            if o3[k] < lo or o3[k] > hi:
                return inf, 0.0, 0.0, 1.0
            continue
        t1 = (lo - o3[k]) / d3[k]
        t2 = (hi - o3[k]) / d3[k]
        near, far = min(t1, t2), max(t1, t2)
        if near > enter:
            enter, axis, sign = near, k, (-1.0 if d3[k] > 0.0 else 1.0)
        leave = min(leave, far)
    if enter > leave or enter <= 1e-6:
        return inf, 0.0, 0.0, 1.0
    return enter, (sign if axis == 0 else 0.0), (sign if axis == 1 else 0.0), (sign if axis == 2 else 0.0)


@njit(cache=True, inline="always")
def _blotch(grid, x, y, cells_per_m):
    """Bilinear value noise of a periodic (n, n) grid at (x, y) m."""
    n = grid.shape[0]
    fx, fy = x * cells_per_m, y * cells_per_m
    i0, j0 = int(np.floor(fx)), int(np.floor(fy))
    ax, ay = fx - i0, fy - j0
    i0, j0 = i0 % n, j0 % n
    i1, j1 = (i0 + 1) % n, (j0 + 1) % n
    return ((1 - ax) * ((1 - ay) * grid[i0, j0] + ay * grid[i0, j1])
            + ax * ((1 - ay) * grid[i1, j0] + ay * grid[i1, j1]))


@njit(cache=True, inline="always")
def _texture(kind, grid, x, y, z):
    """Albedo multiplier of a procedural texture at a task-frame point (m)."""
    if kind == 0:
        return 1.0
    if kind == 1:  # wood: warped grain along x, knots of value noise
        warp = 0.6 * np.sin(x * 7.0 + 1.3 * np.sin(y * 3.0)) + 0.4 * _blotch(grid, x, y, 6.0)
        return 0.86 + 0.09 * np.sin(2 * np.pi * (y * 28.0 + warp)) + 0.04 * _blotch(grid, x * 0.3, y * 4.0, 60.0)
    if kind == 2:  # floor tiles 0.3 m with dark joints
        fx, fy = (x * 3.33) % 1.0, (y * 3.33) % 1.0
        if abs(fx - 0.5) > 0.48 or abs(fy - 0.5) > 0.48:
            return 0.55
        return 0.92 + 0.05 * _blotch(grid, x, y, 30.0)
    if kind == 3:
        return 0.9 + 0.05 * np.sin(z * 4.0 + x * 2.0 + y * 2.0) + 0.03 * _blotch(grid, x + y, z, 15.0)
    return 0.96 + 0.04 * _blotch(grid, x + 0.3 * z, y + 0.7 * z, 80.0)


@njit(cache=True, nogil=True)
def _cast_static(kinds, params, albedo, textures, grid, rot, origin, fx, fy, cx, cy, light, ambient, color, depth,
                 table_xy):
    h, w = depth.shape
    ox, oy, oz = origin[0], origin[1], origin[2]
    for v in range(h):
        for u in range(w):
            ux, uy = (u - cx) / fx, (v - cy) / fy
            dx = rot[0, 0] * ux + rot[0, 1] * uy + rot[0, 2]
            dy = rot[1, 0] * ux + rot[1, 1] * uy + rot[1, 2]
            dz = rot[2, 0] * ux + rot[2, 1] * uy + rot[2, 2]
            best, hit, bnx, bny, bnz = np.inf, -1, 0.0, 0.0, 1.0
            for k in range(kinds.shape[0]):
                t, nx, ny, nz = _ray_surface(kinds[k], params[k], ox, oy, oz, dx, dy, dz)
                if t < best:
                    best, hit, bnx, bny, bnz = t, k, nx, ny, nz
            depth[v, u] = best
            if hit < 0:
                for c in range(3):
                    color[v, u, c] = 13
                continue
            px, py, pz = ox + best * dx, oy + best * dy, oz + best * dz
            table_xy[v, u, 0] = table_xy[v, u, 1] = np.nan
            if bnz > 0.999 and abs(pz) < 1e-4:
                table_xy[v, u, 0], table_xy[v, u, 1] = px, py
            lam = bnx * light[0] + bny * light[1] + bnz * light[2]
            if lam > 0.0:
                # cast shadows: the solids (not the room's planes) between the point and the light
                for k in range(kinds.shape[0]):
                    if k != hit and kinds[k] != 0:
                        t, _, _, _ = _ray_surface(kinds[k], params[k], px, py, pz, light[0], light[1], light[2])
                        if t < np.inf:
                            lam = 0.0
                            break
            shade = ambient + (1.0 - ambient) * max(lam, 0.0)
            tex = _texture(textures[hit], grid, px, py, pz)
            for c in range(3):
                val = 255.0 * albedo[hit, c] * tex * shade
                color[v, u, c] = np.uint8(min(max(val, 0.0), 255.0))


def render_static(
    surfaces: list[Surface],
    task_from_camera: np.ndarray,
    width: int,
    height: int,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    light_task: np.ndarray,
    ambient: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast the static scene once, with the solids' cast shadows.

    task_from_camera: (4, 4) camera → task transform. light_task: (3,) unit direction towards the
    light. Returns colour (H, W, 3) uint8, z-depth (H, W) float32 m (inf where nothing is hit) and
    table_xy (H, W, 2) float32: the task-frame (x, y) where a pixel sees the table top (z = 0), NaN
    elsewhere (where the hand's shadow may fall).
    """
    kinds, params, albedo, textures = _pack(surfaces)
    grid = rng.standard_normal((64, 64))
    color = np.empty((height, width, 3), np.uint8)
    depth = np.empty((height, width), np.float32)
    table_xy = np.empty((height, width, 2), np.float32)
    _cast_static(kinds, params, albedo, textures, grid, np.ascontiguousarray(task_from_camera[:3, :3], dtype=float),
                 np.ascontiguousarray(task_from_camera[:3, 3], dtype=float), fx, fy, cx, cy,
                 np.asarray(light_task, float), ambient, color, depth, table_xy)
    return color, depth, table_xy


# --------------------------------------------------------------------------------------------
# Hand (numba)
# --------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _bbox(xmin, xmax, ymin, ymax, zmin, zmax, fx, fy, cx, cy, w, h):
    """Conservative pixel box of a camera-frame axis box; (0, -1, 0, -1) when behind or outside."""
    if zmin <= 0.01:
        return 0, -1, 0, -1
    u0 = cx + fx * min(xmin / zmin, xmin / zmax)
    u1 = cx + fx * max(xmax / zmin, xmax / zmax)
    v0 = cy + fy * min(ymin / zmin, ymin / zmax)
    v1 = cy + fy * max(ymax / zmin, ymax / zmax)
    a = max(int(np.floor(u0)), 0)
    b = min(int(np.ceil(u1)), w - 1)
    c = max(int(np.floor(v0)), 0)
    d = min(int(np.ceil(v1)), h - 1)
    return a, b, c, d


@njit(cache=True, inline="always")
def _shade(r, g, b, nx, ny, nz, light, ambient):
    lam = nx * light[0] + ny * light[1] + nz * light[2]
    k = ambient + (1.0 - ambient) * max(lam, 0.0)
    return min(r * k, 255.0), min(g * k, 255.0), min(b * k, 255.0)


@njit(cache=True, nogil=True)
def draw_hand(color, depth, ident, caps, radii, cap_rgb, tris, tri_rgb, discs, disc_n, disc_r, disc_rgb, disc_on,
              fx, fy, cx, cy, light, ambient):
    """Rasterise the hand into colour (H, W, 3) uint8, depth (H, W) float32 m and ident (H, W) int8.

    caps (K, 2, 3) m camera frame, radii (K,), cap_rgb (K, 3) 0–255; tris (T, 3, 3), tri_rgb (T, 3);
    discs (M, 3) centres, disc_n (M, 3) unit normals, disc_r radius m, disc_rgb (3,), disc_on (M,) bool.
    light (3,) unit direction towards the light in the camera frame. Skin pixels get ident SKIN_ID,
    marker m's pixels get m.
    """
    h, w = depth.shape
    for k in range(caps.shape[0]):
        ax, ay, az = caps[k, 0, 0], caps[k, 0, 1], caps[k, 0, 2]
        bx, by, bz = caps[k, 1, 0], caps[k, 1, 1], caps[k, 1, 2]
        r = radii[k]
        u0, u1, v0, v1 = _bbox(min(ax, bx) - r, max(ax, bx) + r, min(ay, by) - r, max(ay, by) + r,
                               min(az, bz) - r, max(az, bz) + r, fx, fy, cx, cy, w, h)
        bax, bay, baz = bx - ax, by - ay, bz - az
        baba = bax * bax + bay * bay + baz * baz
        oax, oay, oaz = -ax, -ay, -az
        baoa = bax * oax + bay * oay + baz * oaz
        oaoa = oax * oax + oay * oay + oaz * oaz
        for v in range(v0, v1 + 1):
            dy = (v - cy) / fy
            for u in range(u0, u1 + 1):
                dx = (u - cx) / fx
                rdrd = dx * dx + dy * dy + 1.0
                bard = bax * dx + bay * dy + baz
                rdoa = dx * oax + dy * oay + oaz
                qa = baba * rdrd - bard * bard
                qb = baba * rdoa - baoa * bard
                qc = baba * oaoa - baoa * baoa - r * r * baba
                disc = qb * qb - qa * qc
                if disc < 0.0:
                    continue
                t = -1.0
                if qa > 1e-18:
                    t = (-qb - np.sqrt(disc)) / qa
                    y = baoa + t * bard
                    if y > 0.0 and y < baba:
                        px, py, pz = t * dx, t * dy, t
                        s = y / baba
                        nx, ny, nz = (px - ax - s * bax) / r, (py - ay - s * bay) / r, (pz - az - s * baz) / r
                    else:
                        t = -1.0
                if t < 0.0:
                    # the cap sphere on the side the infinite cylinder was hit (or the nearer one)
                    best = 1e30
                    for e in range(2):
                        ex, ey, ez = caps[k, e, 0], caps[k, e, 1], caps[k, e, 2]
                        sb = dx * ex + dy * ey + ez
                        sc = ex * ex + ey * ey + ez * ez - r * r
                        sh = sb * sb - rdrd * sc
                        if sh >= 0.0:
                            ts = (sb - np.sqrt(sh)) / rdrd
                            if ts > 0.0 and ts < best:
                                best = ts
                                nx, ny, nz = (ts * dx - ex) / r, (ts * dy - ey) / r, (ts - ez) / r
                    if best == 1e30:
                        continue
                    t = best
                if t <= 0.0 or t >= depth[v, u]:
                    continue
                depth[v, u] = t
                cr, cg, cb = _shade(cap_rgb[k, 0], cap_rgb[k, 1], cap_rgb[k, 2], nx, ny, nz, light, ambient)
                color[v, u, 0], color[v, u, 1], color[v, u, 2] = cr, cg, cb
                ident[v, u] = SKIN_ID
    for k in range(tris.shape[0]):
        p0, p1, p2 = tris[k, 0], tris[k, 1], tris[k, 2]
        e1 = p1 - p0
        e2 = p2 - p0
        nx = e1[1] * e2[2] - e1[2] * e2[1]
        ny = e1[2] * e2[0] - e1[0] * e2[2]
        nz = e1[0] * e2[1] - e1[1] * e2[0]
        nn = np.sqrt(nx * nx + ny * ny + nz * nz)
        if nn < 1e-15:
            continue
        nx, ny, nz = nx / nn, ny / nn, nz / nn
        u0, u1, v0, v1 = _bbox(min(p0[0], p1[0], p2[0]), max(p0[0], p1[0], p2[0]), min(p0[1], p1[1], p2[1]),
                               max(p0[1], p1[1], p2[1]), min(p0[2], p1[2], p2[2]), max(p0[2], p1[2], p2[2]),
                               fx, fy, cx, cy, w, h)
        for v in range(v0, v1 + 1):
            dy = (v - cy) / fy
            for u in range(u0, u1 + 1):
                dx = (u - cx) / fx
                # Möller–Trumbore with the ray origin at the camera centre
                px = dy * e2[2] - e2[1]
                py = e2[0] - dx * e2[2]
                pz = dx * e2[1] - dy * e2[0]
                det = e1[0] * px + e1[1] * py + e1[2] * pz
                if abs(det) < 1e-15:
                    continue
                tx, ty, tz = -p0[0], -p0[1], -p0[2]
                a = (tx * px + ty * py + tz * pz) / det
                if a < 0.0 or a > 1.0:
                    continue
                qx = ty * e1[2] - tz * e1[1]
                qy = tz * e1[0] - tx * e1[2]
                qz = tx * e1[1] - ty * e1[0]
                b = (dx * qx + dy * qy + qz) / det
                if b < 0.0 or a + b > 1.0:
                    continue
                t = (e2[0] * qx + e2[1] * qy + e2[2] * qz) / det
                if t <= 0.0 or t >= depth[v, u]:
                    continue
                depth[v, u] = t
                s = -1.0 if (nx * dx + ny * dy + nz) > 0.0 else 1.0
                cr, cg, cb = _shade(tri_rgb[k, 0], tri_rgb[k, 1], tri_rgb[k, 2], s * nx, s * ny, s * nz, light, ambient)
                color[v, u, 0], color[v, u, 1], color[v, u, 2] = cr, cg, cb
                ident[v, u] = SKIN_ID
    for m in range(discs.shape[0]):
        if not disc_on[m]:
            continue
        qx, qy, qz = discs[m, 0], discs[m, 1], discs[m, 2]
        nx, ny, nz = disc_n[m, 0], disc_n[m, 1], disc_n[m, 2]
        if nx * qx + ny * qy + nz * qz >= 0.0:
            continue  # seen from behind: the paper's back is glued to the skin
        r = disc_r
        u0, u1, v0, v1 = _bbox(qx - r, qx + r, qy - r, qy + r, qz - r, qz + r, fx, fy, cx, cy, w, h)
        num = nx * qx + ny * qy + nz * qz
        cr, cg, cb = _shade(disc_rgb[0], disc_rgb[1], disc_rgb[2], nx, ny, nz, light, ambient)
        for v in range(v0, v1 + 1):
            dy = (v - cy) / fy
            for u in range(u0, u1 + 1):
                dx = (u - cx) / fx
                den = nx * dx + ny * dy + nz
                if den >= 0.0:
                    continue
                t = num / den
                ex, ey, ez = t * dx - qx, t * dy - qy, t - qz
                if ex * ex + ey * ey + ez * ez > r * r or t <= 0.0 or t >= depth[v, u]:
                    continue
                depth[v, u] = t
                color[v, u, 0], color[v, u, 1], color[v, u, 2] = cr, cg, cb
                ident[v, u] = m


@njit(cache=True, nogil=True)
def cast_hand_shadows(color, ident, table_xy, stamp, mark, caps, radii, boxes, tris, tri_boxes, light, factor):
    """Darken table pixels (by ``factor``) whose way to the light is blocked by a capsule or triangle.

    caps (K, 2, 3) task frame, radii (K,), boxes (K, 4) pixel boxes (v0, v1, u0, u1) of each
    capsule's shadow; tris (T, 3, 3) and tri_boxes (T, 4) the same for triangles; light (3,) unit
    towards the light; table_xy (H, W, 2) from render_static.
    mark (H, W) int32 records ``stamp`` on shadowed pixels so overlapping shadows darken once.
    Only pixels the hand does not cover (ident == NO_SURFACE) are touched.
    """
    lx, ly, lz = light[0], light[1], light[2]
    for k in range(caps.shape[0]):
        ax, ay, az = caps[k, 0, 0], caps[k, 0, 1], caps[k, 0, 2]
        bx, by, bz = caps[k, 1, 0], caps[k, 1, 1], caps[k, 1, 2]
        r = radii[k]
        bax, bay, baz = bx - ax, by - ay, bz - az
        baba = bax * bax + bay * bay + baz * baz
        bard = bax * lx + bay * ly + baz * lz
        for v in range(boxes[k, 0], boxes[k, 1]):
            for u in range(boxes[k, 2], boxes[k, 3]):
                px = table_xy[v, u, 0]
                if px != px or ident[v, u] != NO_SURFACE or mark[v, u] == stamp:
                    continue
                py = table_xy[v, u, 1]
                # closest approach of the ray p + s·l (s > 0) to the segment a–b, by the capsule's quadratic
                oax, oay, oaz = px - ax, py - ay, -az
                baoa = bax * oax + bay * oay + baz * oaz
                rdoa = lx * oax + ly * oay + lz * oaz
                oaoa = oax * oax + oay * oay + oaz * oaz
                hit = False
                qa = baba - bard * bard
                qb = baba * rdoa - baoa * bard
                qc = baba * oaoa - baoa * baoa - r * r * baba
                disc = qb * qb - qa * qc
                if disc >= 0.0 and qa > 1e-18:
                    t = (-qb - np.sqrt(disc)) / qa
                    y = baoa + t * bard
                    hit = t > 0.0 and 0.0 < y < baba
                if not hit:
                    for e in range(2):
                        ox, oy, oz = px - caps[k, e, 0], py - caps[k, e, 1], -caps[k, e, 2]
                        sb = ox * lx + oy * ly + oz * lz
                        sc = ox * ox + oy * oy + oz * oz - r * r
                        if sb * sb - sc >= 0.0 and -sb > 0.0:
                            hit = True
                if hit:
                    mark[v, u] = stamp
                    for c in range(3):
                        color[v, u, c] = np.uint8(color[v, u, c] * factor)
    for k in range(tris.shape[0]):
        p0 = tris[k, 0]
        e1 = tris[k, 1] - p0
        e2 = tris[k, 2] - p0
        # Möller–Trumbore with the ray direction fixed: the light
        hx = ly * e2[2] - lz * e2[1]
        hy = lz * e2[0] - lx * e2[2]
        hz = lx * e2[1] - ly * e2[0]
        det = e1[0] * hx + e1[1] * hy + e1[2] * hz
        if abs(det) < 1e-15:
            continue
        for v in range(tri_boxes[k, 0], tri_boxes[k, 1]):
            for u in range(tri_boxes[k, 2], tri_boxes[k, 3]):
                px = table_xy[v, u, 0]
                if px != px or ident[v, u] != NO_SURFACE or mark[v, u] == stamp:
                    continue
                sx, sy, sz = px - p0[0], table_xy[v, u, 1] - p0[1], -p0[2]
                a = (sx * hx + sy * hy + sz * hz) / det
                if a < 0.0 or a > 1.0:
                    continue
                qx = sy * e1[2] - sz * e1[1]
                qy = sz * e1[0] - sx * e1[2]
                qz = sx * e1[1] - sy * e1[0]
                b = (lx * qx + ly * qy + lz * qz) / det
                if b < 0.0 or a + b > 1.0 or (e2[0] * qx + e2[1] * qy + e2[2] * qz) / det <= 0.0:
                    continue
                mark[v, u] = stamp
                for c in range(3):
                    color[v, u, c] = np.uint8(color[v, u, c] * factor)


def hand_box(capsules: np.ndarray, radii: np.ndarray, fx: float, fy: float, cx: float, cy: float,
             width: int, height: int) -> tuple[slice, slice]:
    """Pixel rows and columns (slices) covering capsules (..., K, 2, 3) m of radii (K,) in front of the camera."""
    p = capsules.reshape(-1, 3)
    z = np.maximum(p[:, 2], 0.05)
    r = np.broadcast_to(radii[:, None], capsules.shape[:-1]).reshape(-1)
    u, v = fx * p[:, 0] / z + cx, fy * p[:, 1] / z + cy
    m_u, m_v = fx * r / z + 2, fy * r / z + 2
    u0, u1 = int(max(np.floor((u - m_u).min()), 0)), int(min(np.ceil((u + m_u).max()) + 1, width))
    v0, v1 = int(max(np.floor((v - m_v).min()), 0)), int(min(np.ceil((v + m_v).max()) + 1, height))
    return slice(v0, max(v1, v0)), slice(u0, max(u1, u0))


@njit(cache=True, nogil=True)
def blend_half(color, other, rows0, rows1, cols0, cols1):
    """color ← (color + other) / 2 in the block [rows0:rows1, cols0:cols1] ((H, W, 3) uint8 both)."""
    for v in range(rows0, rows1):
        for u in range(cols0, cols1):
            for c in range(3):
                color[v, u, c] = (np.uint16(color[v, u, c]) + np.uint16(other[v, u, c])) >> 1


#: A marker whose centre pixel is covered still shows when at least this fraction of its disc does.
VISIBLE_FRACTION = 0.4
#: ... and at least this many pixels (a disc seen edge-on is a line no detector can call a marker).
MIN_SHOWN_PX = 4


def marker_visibility(idents: list[np.ndarray], uv: np.ndarray, expected_px: np.ndarray | None = None) -> np.ndarray:
    """(21,) bool: marker m is visible when the pixel nearest its projected centre shows it, or
    when at least VISIBLE_FRACTION of the pixels its unoccluded disc would cover (and MIN_SHOWN_PX)
    show it — in every one of ``idents`` (the instants of a blurred exposure).

    idents: (H, W) int8 arrays from :func:`draw_hand`; uv: (21, 2) projected marker centres (px);
    expected_px: (21,) the unoccluded disc's area in pixels (None: the centre rule alone).
    """
    h, w = idents[0].shape
    px = np.rint(uv).astype(int)
    inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    idx = np.nonzero(inside)[0]
    vis = np.zeros(len(uv), bool)
    vis[idx] = np.all([ident[px[idx, 1], px[idx, 0]] == idx for ident in idents], axis=0)
    if expected_px is not None:
        ident = idents[0]
        same = np.all([other == ident for other in idents[1:]], axis=0) if len(idents) > 1 else True
        shown = np.bincount(ident[same & (ident >= 0) & (ident < len(uv))].astype(np.intp), minlength=len(uv))
        vis |= shown >= np.maximum(VISIBLE_FRACTION * expected_px, MIN_SHOWN_PX)
    return vis


def disc_area_px(centres: np.ndarray, normals: np.ndarray, radius: float, fx: float, fy: float) -> np.ndarray:
    """(M,) projected area (px) of discs of ``radius`` m at centres (M, 3) with normals (M, 3), camera
    frame: π·(f·r/z)²·|cos θ| for the angle θ between the normal and the line of sight."""
    dist = np.linalg.norm(centres, axis=1)
    cos = np.abs(np.einsum("mi,mi->m", normals, centres)) / np.maximum(dist, 1e-9)
    return np.pi * fx * fy * (radius / np.maximum(centres[:, 2], 1e-9)) ** 2 * cos


class FrameRenderer:
    """Renders frames of one session: the static scene's buffers plus the hand of each frame.

    static_color (H, W, 3) uint8 and static_depth (H, W) float32 from :func:`render_static`;
    intrinsics (fx, fy, cx, cy) px; light (3,) unit, camera frame; skin_rgb (K, 3) per capsule and
    palm_rgb (T, 3) per triangle (0–255); marker_rgb (3,) and marker_radius (m).
    """

    def __init__(self, static_color, static_depth, intrinsics, light, ambient, skin_rgb, palm_rgb, marker_rgb,
                 marker_radius, table_xy=None, task_from_camera=None):
        self.static_color, self.static_depth = static_color, static_depth
        self.fx, self.fy, self.cx, self.cy = intrinsics
        self.light, self.ambient = np.asarray(light, float), float(ambient)
        # the hand's shadow on the table needs the table pixels and the camera's pose
        self.table_xy, self.task_from_camera = table_xy, task_from_camera
        if table_xy is not None:
            self._light_task = task_from_camera[:3, :3] @ self.light
            self._mark = np.zeros(static_depth.shape, np.int32)
            self._stamp = 0
        self.skin_rgb, self.palm_rgb = np.asarray(skin_rgb, float), np.asarray(palm_rgb, float)
        self.marker_rgb, self.marker_radius = np.asarray(marker_rgb, float), float(marker_radius)
        self._buffers = [(np.empty_like(static_color), np.empty_like(static_depth), np.empty(static_depth.shape, np.int8))
                         for _ in range(2)]

    def _draw(self, which: int, prim, drawn: np.ndarray, box=None):
        color, depth, ident = self._buffers[which]
        if box is None:
            np.copyto(color, self.static_color)
            np.copyto(depth, self.static_depth)
            ident.fill(NO_SURFACE)
        else:
            color[box], depth[box], ident[box] = self.static_color[box], self.static_depth[box], NO_SURFACE
        draw_hand(color, depth, ident, prim.capsules, prim.radii, self.skin_rgb, prim.triangles, self.palm_rgb,
                  prim.markers, prim.normals, self.marker_radius, self.marker_rgb, drawn,
                  self.fx, self.fy, self.cx, self.cy, self.light, self.ambient)
        return color, depth, ident

    def render(self, prim, uv: np.ndarray, drawn: np.ndarray, earlier=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Colour (H, W, 3) uint8, depth (H, W) float32 (inf: nothing) and marker visibility (21,).

        prim: the hand's skin this frame (camera frame); uv (21, 2) its projected markers; drawn
        (21,) which markers are painted. earlier: the skin at the exposure's start for motion blur
        — the colour is then the mean of both instants (depth stays sharp), and a marker is visible
        when it shows at both (see :func:`marker_visibility`).
        The buffers are reused by the next call.
        """
        color, depth, ident = self._draw(0, prim, drawn)
        area = disc_area_px(prim.markers, prim.normals, self.marker_radius, self.fx, self.fy)
        idents = [ident]
        if earlier is not None:
            h, w = depth.shape
            box = hand_box(np.stack([prim.capsules, earlier.capsules]), prim.radii, self.fx, self.fy, self.cx, self.cy, w, h)
            other, _, ident_b = self._draw(1, earlier, drawn, box)
            blend_half(color, other, box[0].start, box[0].stop, box[1].start, box[1].stop)
            idents.append(ident_b)
        visible = marker_visibility(idents, uv, area) & drawn
        if self.table_xy is not None:
            self._shadow(color, ident, prim)
        return color, depth, visible

    def _shadow(self, color, ident, prim) -> None:
        rot, tr = self.task_from_camera[:3, :3], self.task_from_camera[:3, 3]
        light = self._light_task
        if light[2] <= 0.05:
            return
        caps = prim.capsules @ rot.T + tr
        tris = prim.triangles @ rot.T + tr
        self._stamp += 1
        factor = self.ambient / (self.ambient + (1.0 - self.ambient) * light[2])
        cast_hand_shadows(color, ident, self.table_xy, self._stamp, self._mark, caps, prim.radii,
                          self._shadow_boxes(caps, prim.radii, ident.shape), tris,
                          self._shadow_boxes(tris, np.zeros(len(tris)), ident.shape), light, factor)

    def _shadow_boxes(self, points: np.ndarray, radii: np.ndarray, shape) -> np.ndarray:
        """(N, 4) pixel boxes (v0, v1, u0, u1) of the table shadows of N shapes given by their
        points (N, P, 3) task frame, each grown by its radius (N,) m."""
        rot, tr = self.task_from_camera[:3, :3], self.task_from_camera[:3, 3]
        light = self._light_task
        ends = points - (points[..., 2:3] / light[2]) * light
        cam = (ends - tr) @ rot
        z = np.maximum(cam[..., 2], 0.05)
        u, v = self.fx * cam[..., 0] / z + self.cx, self.fy * cam[..., 1] / z + self.cy
        m = (self.fx * radii / light[2] / z.min(axis=1) + 2)[:, None]
        h, w = shape
        boxes = np.stack([np.floor((v - m).min(1)), np.ceil((v + m).max(1)) + 1,
                          np.floor((u - m).min(1)), np.ceil((u + m).max(1)) + 1], 1)
        return np.clip(boxes, 0, [h, h, w, w]).astype(np.int64)


# --------------------------------------------------------------------------------------------
# Sensor (numba)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorModel:
    """The Xtion-like sensor's colour and depth effects (defaults from its datasheet and the
    published axial-noise fit σ(z) = 0.0012 + 0.0019·(z − 0.4)² m).

    color_noise: σ of the additive colour noise (8-bit levels). baseline_m: projector–camera
    baseline; disparity_step: disparity quantisation (px). depth range (m). edge_jump_m: a depth
    step larger than this to a 4-neighbour invalidates the pixel (silhouettes). dropout: fraction of
    pixels randomly invalid (small clusters). noise_pad: extra rows/columns of the noise fields.
    """

    color_noise: float = 2.5
    sigma0: float = 0.0012
    sigma2: float = 0.0019
    baseline_m: float = 0.075
    disparity_step: float = 1.0 / 8.0
    min_depth_m: float = 0.45
    max_depth_m: float = 3.5
    edge_jump_m: float = 0.02
    dropout: float = 0.004
    noise_pad: int = 64

    def sigma(self, z):
        """Axial depth noise σ (m) at depth z (m)."""
        return self.sigma0 + self.sigma2 * (np.asarray(z) - 0.4) ** 2

    def quantisation_step(self, z, fx: float):
        """Depth step (m) of one disparity quantum at depth z (m)."""
        return np.asarray(z) ** 2 / (fx * self.baseline_m) * self.disparity_step


@dataclass
class SensorFields:
    """Per-session random fields read at a random offset each frame."""

    color: np.ndarray   # (H + pad, W + pad, 3) int8, σ = color_noise (rounded to whole levels)
    depth: np.ndarray   # (H + pad, W + pad) float32, standard normal
    dropout: np.ndarray  # (H + pad, W + pad) bool
    _lut: tuple = ()

    def quantised_depth(self, model: SensorModel, fx: float) -> np.ndarray:
        """The disparity quantisation table of :func:`_quantisation_table`, built once."""
        if not self._lut or self._lut[0] != (model, fx):
            self._lut = ((model, fx), _quantisation_table(model, fx))
        return self._lut[1]

    @classmethod
    def draw(cls, model: SensorModel, width: int, height: int, rng: np.random.Generator) -> "SensorFields":
        shape = (height + model.noise_pad, width + model.noise_pad)
        color = np.clip(np.rint(rng.standard_normal(shape + (3,), dtype=np.float32) * model.color_noise), -127, 127).astype(np.int8)
        depth = rng.standard_normal(shape, dtype=np.float32)
        seeds = rng.random(shape, dtype=np.float32) < model.dropout / 3.0
        drop = seeds.copy()
        drop[1:] |= seeds[:-1]
        drop[:, 1:] |= seeds[:, :-1]
        return cls(color, depth, drop)


#: Resolution of the depth quantisation table (m).
_LUT_STEP = 1e-4


@njit(cache=True, nogil=True, fastmath=True)
def _sensor_kernel(color, depth, out_color, out_depth, cnoise, coy, cox, dnoise, doy, dox, drop, poy, pox,
                   g0, g1, g2, sigma0, sigma2, lut, zmin, zmax, jump):
    h, w = depth.shape
    for i in range(h):
        crow, nrow, orow = color[i], cnoise[i + coy], out_color[i]
        for j in range(w):
            # fixed-point gain (1/256) keeps this loop in integers
            a = ((np.int32(crow[j, 0]) * g0) >> 8) + nrow[j + cox, 0]
            b = ((np.int32(crow[j, 1]) * g1) >> 8) + nrow[j + cox, 1]
            c = ((np.int32(crow[j, 2]) * g2) >> 8) + nrow[j + cox, 2]
            orow[j, 0] = min(max(a, 0), 255)
            orow[j, 1] = min(max(b, 0), 255)
            orow[j, 2] = min(max(c, 0), 255)
    top = lut.shape[0] - 1
    for i in range(h):
        for j in range(w):
            z = depth[i, j]
            ok = z > zmin and z < zmax and not drop[i + poy, j + pox]
            if ok and i > 0:
                ok = abs(depth[i - 1, j] - z) <= jump
            if ok and i < h - 1:
                ok = abs(depth[i + 1, j] - z) <= jump
            if ok and j > 0:
                ok = abs(depth[i, j - 1] - z) <= jump
            if ok and j < w - 1:
                ok = abs(depth[i, j + 1] - z) <= jump
            if not ok:
                out_depth[i, j] = np.nan
                continue
            zn = z + (sigma0 + sigma2 * (z - 0.4) ** 2) * dnoise[i + doy, j + dox]
            k = int(zn / _LUT_STEP + 0.5)
            out_depth[i, j] = lut[min(max(k, 0), top)]


def _quantisation_table(model: "SensorModel", fx: float) -> np.ndarray:
    """Depth after disparity quantisation for depths 0, 0.1 mm, 0.2 mm, … up past the range."""
    z = np.arange(1, int((model.max_depth_m + 0.5) / _LUT_STEP) + 1) * _LUT_STEP
    fb = fx * model.baseline_m
    q = model.disparity_step
    return np.concatenate([[np.nan], fb / (np.floor(fb / (z * q) + 0.5) * q)]).astype(np.float32)


def apply_sensor(
    color: np.ndarray,
    depth: np.ndarray,
    model: SensorModel,
    fields: SensorFields,
    gain: np.ndarray,
    fx: float,
    rng: np.random.Generator,
    out_color: np.ndarray | None = None,
    out_depth: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The sensor's view of a rendered frame.

    color (H, W, 3) uint8 shaded radiance, depth (H, W) float32 m (inf: no surface); gain (3,)
    per-channel lighting gain. Returns colour (H, W, 3) uint8 and depth (H, W) float32 m, NaN invalid.
    """
    h, w = depth.shape
    out_color = np.empty((h, w, 3), np.uint8) if out_color is None else out_color
    out_depth = np.empty((h, w), np.float32) if out_depth is None else out_depth
    pad = model.noise_pad
    o = rng.integers(0, pad + 1, 6)
    g = np.rint(np.asarray(gain, float) * 256).astype(np.int32)
    lut = fields.quantised_depth(model, fx)
    _sensor_kernel(color, depth, out_color, out_depth, fields.color, o[0], o[1], fields.depth, o[2], o[3],
                   fields.dropout, o[4], o[5], g[0], g[1], g[2], model.sigma0, model.sigma2, lut,
                   model.min_depth_m, model.max_depth_m, model.edge_jump_m)
    return out_color, out_depth
