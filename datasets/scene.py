"""The static scene of a synthetic session (table, floor, wall, object, stand, distractor),
ray-cast once per session by :func:`render_static` (numba): per-pixel rays against analytic solids
(planes, spheres, vertical capped cylinders, axis-aligned boxes), Lambertian shading of textured
albedo, shadows cast by the solids. Result: shaded colour (uint8), the z-depth of the front surface
(m, inf where the ray meets nothing) and where the table top is seen.

Rays: pixel (u, v) has direction ((u − cx)/fx, (v − cy)/fy, 1) in the camera frame, so the ray
parameter is the z-depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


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
