"""Compiled (numba) kernels of the session generator, per frame or per session, beside their callers:
the hand rasterised and its shadows (render.py), the static scene ray-cast (scene.py), the sensor's
effects (sensor.py). Those modules' docstrings say what each draws; there is no numpy twin (the
rasteriser is the reference, checked against the truth it writes). Every kernel's name ends in ``_nb``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

#: Values of the per-pixel ident buffer: nothing of the hand, skin, or (0–20) that marker.
NO_SURFACE = -1
SKIN_ID = 64
#: Resolution of the sensor's depth quantisation table (m).
LUT_STEP = 1e-4


class Pinhole(NamedTuple):
    """The camera's intrinsics (px)."""

    fx: float
    fy: float
    cx: float
    cy: float


class HandShapes(NamedTuple):
    """The hand's primitives for one frame, camera frame (m), colours 0–255 (render.py's docstring)."""

    caps: np.ndarray       # (K, 2, 3) capsule axes
    radii: np.ndarray      # (K,)
    cap_rgb: np.ndarray    # (K, 3)
    tris: np.ndarray       # (T, 3, 3) palm triangles
    tri_rgb: np.ndarray    # (T, 3)
    discs: np.ndarray      # (M, 3) marker centres
    disc_n: np.ndarray     # (M, 3) their unit normals
    disc_r: float          # marker radius
    disc_rgb: np.ndarray   # (3,)
    disc_on: np.ndarray    # (M,) bool: drawn


class StaticScene(NamedTuple):
    """The static scene's analytic surfaces, task frame (scene.py's Surface, packed)."""

    kinds: np.ndarray      # (S,) surface kind codes
    params: np.ndarray     # (S, P) their parameters
    albedo: np.ndarray     # (S, 3) in [0, 1]
    textures: np.ndarray   # (S,) texture codes
    grid: np.ndarray       # the textures' value-noise grid


class SensorFrame(NamedTuple):
    """A frame's sensor fields and parameters (sensor.py): the noise and dropout fields read at this
    frame's random offsets (rows, columns), the fixed-point colour gains, the depth model."""

    cnoise: np.ndarray     # colour noise field
    coy: int
    cox: int
    dnoise: np.ndarray     # depth noise field (unit normal)
    doy: int
    dox: int
    drop: np.ndarray       # dropout field (bool)
    poy: int
    pox: int
    g0: int                # colour gains × 256
    g1: int
    g2: int
    sigma0: float          # axial noise σ(z) = sigma0 + sigma2 (z − 0.4)², m
    sigma2: float
    lut: np.ndarray        # depth after disparity quantisation, every LUT_STEP
    zmin: float            # the depth range, m
    zmax: float
    jump: float            # a larger step to a neighbour invalidates the pixel, m


@njit(cache=True, inline="always")
def _bbox_nb(xmin, xmax, ymin, ymax, zmin, zmax, fx, fy, cx, cy, w, h):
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
def _shade_nb(r, g, b, nx, ny, nz, light, ambient):
    lam = nx * light[0] + ny * light[1] + nz * light[2]
    k = ambient + (1.0 - ambient) * max(lam, 0.0)
    return min(r * k, 255.0), min(g * k, 255.0), min(b * k, 255.0)


@njit(cache=True, nogil=True)
def draw_hand_nb(color, depth, ident, hand, cam, light, ambient, under, centre_px, open_px, open_centre):
    """Rasterise the hand into colour (H, W, 3) uint8, depth (H, W) float32 m and ident (H, W) int8.

    hand: :class:`HandShapes` (caps (K, 2, 3) m camera frame, radii (K,), cap_rgb (K, 3) 0–255;
    tris (T, 3, 3), tri_rgb (T, 3); discs (M, 3) centres, disc_n (M, 3) unit normals, disc_r radius m,
    disc_rgb (3,), disc_on (M,) bool); cam: :class:`Pinhole`. light (3,) unit direction towards the light in the camera frame. Skin pixels get ident SKIN_ID,
    marker m's pixels get m.

    What hides a marker is the hand or the scene, not another marker lying over it: under (H, W)
    float32 is scratch for the depth without markers, and per disc open_px (M,) int64 ← the pixels
    where the disc lies in front of hand and scene, open_centre (M,) bool ← whether its pixel
    centre_px (M, 2) int64 (u, v) is one of them.
    """
    caps, radii, cap_rgb, tris, tri_rgb, discs, disc_n, disc_r, disc_rgb, disc_on = hand
    fx, fy, cx, cy = cam
    h, w = depth.shape
    for k in range(caps.shape[0]):
        ax, ay, az = caps[k, 0, 0], caps[k, 0, 1], caps[k, 0, 2]
        bx, by, bz = caps[k, 1, 0], caps[k, 1, 1], caps[k, 1, 2]
        r = radii[k]
        u0, u1, v0, v1 = _bbox_nb(min(ax, bx) - r, max(ax, bx) + r, min(ay, by) - r, max(ay, by) + r,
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
                cr, cg, cb = _shade_nb(cap_rgb[k, 0], cap_rgb[k, 1], cap_rgb[k, 2], nx, ny, nz, light, ambient)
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
        u0, u1, v0, v1 = _bbox_nb(min(p0[0], p1[0], p2[0]), max(p0[0], p1[0], p2[0]), min(p0[1], p1[1], p2[1]),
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
                cr, cg, cb = _shade_nb(tri_rgb[k, 0], tri_rgb[k, 1], tri_rgb[k, 2], s * nx, s * ny, s * nz, light, ambient)
                color[v, u, 0], color[v, u, 1], color[v, u, 2] = cr, cg, cb
                ident[v, u] = SKIN_ID
    open_px[:] = 0
    open_centre[:] = False
    for m in range(discs.shape[0]):  # the depth of hand and scene, before any marker covers it
        qx, qy, qz = discs[m, 0], discs[m, 1], discs[m, 2]
        u0, u1, v0, v1 = _bbox_nb(qx - disc_r, qx + disc_r, qy - disc_r, qy + disc_r, qz - disc_r, qz + disc_r,
                                  fx, fy, cx, cy, w, h)
        under[v0 : v1 + 1, u0 : u1 + 1] = depth[v0 : v1 + 1, u0 : u1 + 1]
    for m in range(discs.shape[0]):
        if not disc_on[m]:
            continue
        qx, qy, qz = discs[m, 0], discs[m, 1], discs[m, 2]
        nx, ny, nz = disc_n[m, 0], disc_n[m, 1], disc_n[m, 2]
        if nx * qx + ny * qy + nz * qz >= 0.0:
            continue  # seen from behind: the paper's back is glued to the skin
        r = disc_r
        u0, u1, v0, v1 = _bbox_nb(qx - r, qx + r, qy - r, qy + r, qz - r, qz + r, fx, fy, cx, cy, w, h)
        num = nx * qx + ny * qy + nz * qz
        uc, vc = centre_px[m, 0], centre_px[m, 1]
        cr, cg, cb = _shade_nb(disc_rgb[0], disc_rgb[1], disc_rgb[2], nx, ny, nz, light, ambient)
        for v in range(v0, v1 + 1):
            dy = (v - cy) / fy
            for u in range(u0, u1 + 1):
                dx = (u - cx) / fx
                den = nx * dx + ny * dy + nz
                if den >= 0.0:
                    continue
                t = num / den
                ex, ey, ez = t * dx - qx, t * dy - qy, t - qz
                if ex * ex + ey * ey + ez * ez > r * r or t <= 0.0 or t >= under[v, u]:
                    continue
                open_px[m] += 1
                if u == uc and v == vc:
                    open_centre[m] = True
                if t >= depth[v, u]:
                    continue
                depth[v, u] = t
                color[v, u, 0], color[v, u, 1], color[v, u, 2] = cr, cg, cb
                ident[v, u] = m


@njit(cache=True, nogil=True)
def cast_hand_shadows_nb(color, ident, table_xy, stamp, mark, caps, radii, boxes, tris, tri_boxes, light, factor):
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


@njit(cache=True, nogil=True)
def blend_half_nb(color, other, rows0, rows1, cols0, cols1):
    """color ← (color + other) / 2 in the block [rows0:rows1, cols0:cols1] ((H, W, 3) uint8 both)."""
    for v in range(rows0, rows1):
        for u in range(cols0, cols1):
            for c in range(3):
                color[v, u, c] = (np.uint16(color[v, u, c]) + np.uint16(other[v, u, c])) >> 1


@njit(cache=True, inline="always")
def _ray_surface_nb(kind, q, ox, oy, oz, dx, dy, dz):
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
def _blotch_nb(grid, x, y, cells_per_m):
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
def _texture_nb(kind, grid, x, y, z):
    """Albedo multiplier of a procedural texture at a task-frame point (m)."""
    if kind == 0:
        return 1.0
    if kind == 1:  # wood: warped grain along x, knots of value noise
        warp = 0.6 * np.sin(x * 7.0 + 1.3 * np.sin(y * 3.0)) + 0.4 * _blotch_nb(grid, x, y, 6.0)
        return 0.86 + 0.09 * np.sin(2 * np.pi * (y * 28.0 + warp)) + 0.04 * _blotch_nb(grid, x * 0.3, y * 4.0, 60.0)
    if kind == 2:  # floor tiles 0.3 m with dark joints
        fx, fy = (x * 3.33) % 1.0, (y * 3.33) % 1.0
        if abs(fx - 0.5) > 0.48 or abs(fy - 0.5) > 0.48:
            return 0.55
        return 0.92 + 0.05 * _blotch_nb(grid, x, y, 30.0)
    if kind == 3:
        return 0.9 + 0.05 * np.sin(z * 4.0 + x * 2.0 + y * 2.0) + 0.03 * _blotch_nb(grid, x + y, z, 15.0)
    return 0.96 + 0.04 * _blotch_nb(grid, x + 0.3 * z, y + 0.7 * z, 80.0)


@njit(cache=True, nogil=True)
def cast_static_nb(scene, rot, origin, cam, light, ambient, color, depth, table_xy):
    """Ray-cast the :class:`StaticScene` from a camera at rot (3, 3), origin (3,) in the task frame
    with intrinsics cam (:class:`Pinhole`) into color (H, W, 3) uint8, depth (H, W) m and table_xy."""
    kinds, params, albedo, textures, grid = scene
    fx, fy, cx, cy = cam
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
                t, nx, ny, nz = _ray_surface_nb(kinds[k], params[k], ox, oy, oz, dx, dy, dz)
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
                        t, _, _, _ = _ray_surface_nb(kinds[k], params[k], px, py, pz, light[0], light[1], light[2])
                        if t < np.inf:
                            lam = 0.0
                            break
            shade = ambient + (1.0 - ambient) * max(lam, 0.0)
            tex = _texture_nb(textures[hit], grid, px, py, pz)
            for c in range(3):
                val = 255.0 * albedo[hit, c] * tex * shade
                color[v, u, c] = np.uint8(min(max(val, 0.0), 255.0))


@njit(cache=True, nogil=True, fastmath=True)
def sensor_nb(color, depth, out_color, out_depth, frame):
    """The sensor's colour (out_color) and depth (out_depth, NaN invalid) of a rendered frame, for the
    frame's fields and parameters (:class:`SensorFrame`)."""
    (cnoise, coy, cox, dnoise, doy, dox, drop, poy, pox, g0, g1, g2, sigma0, sigma2, lut, zmin, zmax,
     jump) = frame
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
            k = int(zn / LUT_STEP + 0.5)
            out_depth[i, j] = lut[min(max(k, 0), top)]
