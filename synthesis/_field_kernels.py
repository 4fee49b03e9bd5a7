"""Compiled kernels of the meshes' signed distance field (distance_field.py holds the numpy side).

- :func:`splat_band_nb`: exact unsigned distance and closest surface point of every grid node
  within ``band`` of a triangle's bounding box (point–triangle closest point by its Voronoi regions);
- :func:`propagate_nb`: the closest points carried from node to node in a forward and a backward
  raster pass (a vector distance transform, Danielsson's), so nodes beyond the band get the distance
  to a nearby exact surface point;
- :func:`field_sdf_nb`: trilinear signed distance and the gradient of that interpolant at one
  point of a packed mesh row (objects.pack_solids), the twin of ``distance_field.field_sdf``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Packed mesh row (objects.pack_solids): kind, centre (3), nx, ny, nz, bounding radius, origin (3),
#: spacing, then the nx·ny·nz node values (C order).
FIELD_HEADER = 12


@njit(cache=True)
def _closest_on_triangle_nb(px, py, pz, a, b, c):
    """The point of triangle (a, b, c) (3,) each nearest p: (x, y, z)."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = px - a[0], py - a[1], pz - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return a[0], a[1], a[2]
    bpx, bpy, bpz = px - b[0], py - b[1], pz - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return b[0], b[1], b[2]
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return a[0] + v * abx, a[1] + v * aby, a[2] + v * abz
    cpx, cpy, cpz = px - c[0], py - c[1], pz - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return c[0], c[1], c[2]
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return a[0] + w * acx, a[1] + w * acy, a[2] + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])
    denom = va + vb + vc
    if denom <= 0.0:          # a degenerate (zero-area) triangle: its first vertex
        return a[0], a[1], a[2]
    v = vb / denom
    w = vc / denom
    return a[0] + abx * v + acx * w, a[1] + aby * v + acy * w, a[2] + abz * v + acz * w


@njit(cache=True)
def splat_band_nb(V, F, origin, h, dist, closest, band):
    """Exact unsigned distance dist (nx, ny, nz) and closest point closest (nx, ny, nz, 3) of the nodes
    within ``band`` (m) of each triangle's bounding box; other nodes keep their values (inf)."""
    nx, ny, nz = dist.shape
    for f in range(F.shape[0]):
        a, b, c = V[F[f, 0]], V[F[f, 1]], V[F[f, 2]]
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        n = (nx, ny, nz)
        for d in range(3):
            m0 = min(a[d], min(b[d], c[d])) - band
            m1 = max(a[d], max(b[d], c[d])) + band
            lo[d] = max(int(math.floor((m0 - origin[d]) / h)), 0)
            hi[d] = min(int(math.ceil((m1 - origin[d]) / h)), n[d] - 1)
        for i in range(lo[0], hi[0] + 1):
            x = origin[0] + i * h
            for j in range(lo[1], hi[1] + 1):
                y = origin[1] + j * h
                for k in range(lo[2], hi[2] + 1):
                    z = origin[2] + k * h
                    cx, cy, cz = _closest_on_triangle_nb(x, y, z, a, b, c)
                    dd = math.sqrt((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2)
                    if dd < dist[i, j, k]:
                        dist[i, j, k] = dd
                        closest[i, j, k, 0] = cx
                        closest[i, j, k, 1] = cy
                        closest[i, j, k, 2] = cz


@njit(cache=True)
def _relax_nb(dist, closest, origin, h, i, j, k, step):
    """Node (i, j, k) takes the closest point of any of the 13 neighbours a raster pass in direction
    ``step`` (+1 forward, −1 backward) has already visited, when it is nearer."""
    nx, ny, nz = dist.shape
    x, y, z = origin[0] + i * h, origin[1] + j * h, origin[2] + k * h
    for di in range(-1, 2):
        for dj in range(-1, 2):
            for dk in range(-1, 2):
                order = di * 9 + dj * 3 + dk          # visited: before this node in the pass's order
                if order * step >= 0:
                    continue
                a, b, c = i + di, j + dj, k + dk
                if a < 0 or b < 0 or c < 0 or a >= nx or b >= ny or c >= nz or not np.isfinite(dist[a, b, c]):
                    continue
                cx, cy, cz = closest[a, b, c, 0], closest[a, b, c, 1], closest[a, b, c, 2]
                dd = math.sqrt((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2)
                if dd < dist[i, j, k]:
                    dist[i, j, k] = dd
                    closest[i, j, k, 0] = cx
                    closest[i, j, k, 1] = cy
                    closest[i, j, k, 2] = cz


@njit(cache=True)
def propagate_nb(dist, closest, origin, h, sweeps):
    """Carry closest points through the grid: ``sweeps`` times a forward and a backward raster pass,
    each node taking a visited neighbour's closest point when it is nearer."""
    nx, ny, nz = dist.shape
    for _ in range(sweeps):
        for i in range(nx):
            for j in range(ny):
                for k in range(nz):
                    _relax_nb(dist, closest, origin, h, i, j, k, 1)
        for i in range(nx - 1, -1, -1):
            for j in range(ny - 1, -1, -1):
                for k in range(nz - 1, -1, -1):
                    _relax_nb(dist, closest, origin, h, i, j, k, -1)


@njit(cache=True)
def field_sdf_nb(s, px, py, pz):
    """Signed distance (m) and unit gradient of a packed mesh row ``s`` at one point: trilinear in the
    grid; beyond it, the distance from the point to the surface point nearest the clamped point."""
    nx, ny, nz = int(s[4]), int(s[5]), int(s[6])
    ox, oy, oz, h = s[8], s[9], s[10], s[11]
    ru, rv, rw = (px - ox) / h, (py - oy) / h, (pz - oz) / h
    u = min(max(ru, 0.0), nx - 1.0)
    v = min(max(rv, 0.0), ny - 1.0)
    w = min(max(rw, 0.0), nz - 1.0)
    i = min(int(u), nx - 2)
    j = min(int(v), ny - 2)
    k = min(int(w), nz - 2)
    fu, fv, fw = u - i, v - j, w - k
    base = FIELD_HEADER
    syz = ny * nz
    c000 = s[base + i * syz + j * nz + k]
    c001 = s[base + i * syz + j * nz + k + 1]
    c010 = s[base + i * syz + (j + 1) * nz + k]
    c011 = s[base + i * syz + (j + 1) * nz + k + 1]
    c100 = s[base + (i + 1) * syz + j * nz + k]
    c101 = s[base + (i + 1) * syz + j * nz + k + 1]
    c110 = s[base + (i + 1) * syz + (j + 1) * nz + k]
    c111 = s[base + (i + 1) * syz + (j + 1) * nz + k + 1]
    c00 = c000 + (c001 - c000) * fw
    c01 = c010 + (c011 - c010) * fw
    c10 = c100 + (c101 - c100) * fw
    c11 = c110 + (c111 - c110) * fw
    c0 = c00 + (c01 - c00) * fv
    c1 = c10 + (c11 - c10) * fv
    d = c0 + (c1 - c0) * fu
    gx = (c1 - c0) / h
    gy = ((1 - fu) * (c01 - c00) + fu * (c11 - c10)) / h
    gz = ((1 - fu) * ((1 - fv) * (c001 - c000) + fv * (c011 - c010))
          + fu * ((1 - fv) * (c101 - c100) + fv * (c111 - c110))) / h
    n = math.sqrt(gx * gx + gy * gy + gz * gz)
    if n > 1e-12:
        gx, gy, gz = gx / n, gy / n, gz / n
    else:
        gx, gy, gz = 0.0, 0.0, 1.0
    if ru != u or rv != v or rw != w:
        # beyond the grid: from the surface point nearest the clamped point
        qx, qy, qz = ox + u * h, oy + v * h, oz + w * h
        sx, sy, sz = qx - d * gx, qy - d * gy, qz - d * gz
        rx, ry, rz = px - sx, py - sy, pz - sz
        r = math.sqrt(rx * rx + ry * ry + rz * rz)
        if r > 1e-12:
            return r, rx / r, ry / r, rz / r
    return d, gx, gy, gz
