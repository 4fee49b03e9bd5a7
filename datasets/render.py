"""The hand of a synthetic session, rasterised per frame over the static scene
(:mod:`synergrasp.datasets.scene`); the sensor's effects follow in :mod:`synergrasp.datasets.sensor`.

Hand — :func:`_draw_hand`, numba, per frame, only inside each primitive's screen bounding box:
capsules (bones, palm edges, forearm), triangles (palm faces) and one-sided discs (the paper
markers), z-buffered against the static scene. Every pixel also records which marker, if any, is its
front surface; a marker is visible when the hand and the scene leave its centre pixel or enough of
its disc open (another marker over it does not hide it).

:class:`FrameRenderer` puts the two together per frame: the hand's shadow on the table
(:func:`_cast_hand_shadows`, a ray to the light from each table pixel near it) and, when asked,
motion blur (the colour is the mean of the hand at two instants of the exposure).

Rays: pixel (u, v) has direction ((u − cx)/fx, (v − cy)/fy, 1) in the camera frame, so the ray
parameter is the z-depth.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Values of the per-pixel ident buffer: nothing of the hand, skin, or (0–20) that marker.
NO_SURFACE = -1
SKIN_ID = 64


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
def _draw_hand(color, depth, ident, caps, radii, cap_rgb, tris, tri_rgb, discs, disc_n, disc_r, disc_rgb, disc_on,
              fx, fy, cx, cy, light, ambient, under, centre_px, open_px, open_centre):
    """Rasterise the hand into colour (H, W, 3) uint8, depth (H, W) float32 m and ident (H, W) int8.

    caps (K, 2, 3) m camera frame, radii (K,), cap_rgb (K, 3) 0–255; tris (T, 3, 3), tri_rgb (T, 3);
    discs (M, 3) centres, disc_n (M, 3) unit normals, disc_r radius m, disc_rgb (3,), disc_on (M,) bool.
    light (3,) unit direction towards the light in the camera frame. Skin pixels get ident SKIN_ID,
    marker m's pixels get m.

    What hides a marker is the hand or the scene, not another marker lying over it: under (H, W)
    float32 is scratch for the depth without markers, and per disc open_px (M,) int64 ← the pixels
    where the disc lies in front of hand and scene, open_centre (M,) bool ← whether its pixel
    centre_px (M, 2) int64 (u, v) is one of them.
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
    open_px[:] = 0
    open_centre[:] = False
    for m in range(discs.shape[0]):  # the depth of hand and scene, before any marker covers it
        qx, qy, qz = discs[m, 0], discs[m, 1], discs[m, 2]
        u0, u1, v0, v1 = _bbox(qx - disc_r, qx + disc_r, qy - disc_r, qy + disc_r, qz - disc_r, qz + disc_r,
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
        u0, u1, v0, v1 = _bbox(qx - r, qx + r, qy - r, qy + r, qz - r, qz + r, fx, fy, cx, cy, w, h)
        num = nx * qx + ny * qy + nz * qz
        uc, vc = centre_px[m, 0], centre_px[m, 1]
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
def _cast_hand_shadows(color, ident, table_xy, stamp, mark, caps, radii, boxes, tris, tri_boxes, light, factor):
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


def _hand_box(capsules: np.ndarray, radii: np.ndarray, fx: float, fy: float, cx: float, cy: float,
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
def _blend_half(color, other, rows0, rows1, cols0, cols1):
    """color ← (color + other) / 2 in the block [rows0:rows1, cols0:cols1] ((H, W, 3) uint8 both)."""
    for v in range(rows0, rows1):
        for u in range(cols0, cols1):
            for c in range(3):
                color[v, u, c] = (np.uint16(color[v, u, c]) + np.uint16(other[v, u, c])) >> 1


#: A marker whose centre pixel is covered still shows when at least this fraction of its disc does.
VISIBLE_FRACTION = 0.4
#: ... and at least this many pixels (a disc seen edge-on is a line no detector can call a marker).
MIN_SHOWN_PX = 4


def _marker_visibility(idents: list[np.ndarray], centre_px: np.ndarray, open_centre: list[np.ndarray],
                      open_px: list[np.ndarray], expected_px: np.ndarray) -> np.ndarray:
    """(21,) bool: marker m is visible when, in every one of ``idents`` (the instants of a blurred
    exposure), its centre pixel shows a marker that neither the hand nor the scene hides it
    under, or at least VISIBLE_FRACTION of the pixels its unoccluded disc would cover (and
    MIN_SHOWN_PX) show it. Another marker lying over it does not hide it (the detector must tell
    the two apart); with motion blur, the pixels it shows must show it at both instants.

    idents: (H, W) int8 arrays from :func:`_draw_hand`; centre_px: (21, 2) int (u, v) of the
    projected centres; open_centre, open_px: per instant, (21,) from :func:`_draw_hand`;
    expected_px: (21,) the unoccluded disc's area in pixels.
    """
    n = len(centre_px)
    h, w = idents[0].shape
    u, v = centre_px[:, 0], centre_px[:, 1]
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    at = [ident[np.clip(v, 0, h - 1), np.clip(u, 0, w - 1)] for ident in idents]
    centre = inside & np.all(open_centre, axis=0) & np.all([(a >= 0) & (a < n) for a in at], axis=0)
    need = np.maximum(VISIBLE_FRACTION * expected_px, MIN_SHOWN_PX)
    if len(idents) == 1:
        return centre | (open_px[0] >= need)
    ident = idents[0]
    same = np.all([other == ident for other in idents[1:]], axis=0)
    shown = np.bincount(ident[same & (ident >= 0) & (ident < n)].astype(np.intp), minlength=n)
    return centre | (shown >= need)


def _disc_area_px(centres: np.ndarray, normals: np.ndarray, radius: float, fx: float, fy: float) -> np.ndarray:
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
        self._under = np.empty_like(static_depth)

    def _draw(self, which: int, prim, drawn: np.ndarray, centre_px: np.ndarray, box=None):
        """Colour, depth, ident buffers of the hand over the scene, and per marker the pixels and
        whether the pixel centre_px (21, 2) that hand and scene leave open (see :func:`_draw_hand`)."""
        color, depth, ident = self._buffers[which]
        open_px, open_centre = np.zeros(len(drawn), np.int64), np.zeros(len(drawn), np.bool_)
        if box is None:
            np.copyto(color, self.static_color)
            np.copyto(depth, self.static_depth)
            ident.fill(NO_SURFACE)
        else:
            color[box], depth[box], ident[box] = self.static_color[box], self.static_depth[box], NO_SURFACE
        _draw_hand(color, depth, ident, prim.capsules, prim.radii, self.skin_rgb, prim.triangles, self.palm_rgb,
                  prim.markers, prim.normals, self.marker_radius, self.marker_rgb, drawn,
                  self.fx, self.fy, self.cx, self.cy, self.light, self.ambient, self._under, centre_px, open_px, open_centre)
        return color, depth, ident, open_px, open_centre

    def render(self, prim, drawn: np.ndarray, earlier=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Colour (H, W, 3) uint8, depth (H, W) float32 (inf: nothing) and marker visibility (21,).

        prim: the hand's skin this frame (camera frame); drawn
        (21,) which markers are painted. earlier: the skin at the exposure's start for motion blur
        — the colour is then the mean of both instants (depth stays sharp), and a marker is visible
        when it shows at both (see :func:`_marker_visibility`).
        The buffers are reused by the next call.
        """
        # the pixel of each marker's centre at the exposure's end: the marker must show there at both instants
        z = np.maximum(prim.markers[:, 2], 1e-9)
        centre_px = np.rint(np.stack([self.fx * prim.markers[:, 0] / z + self.cx,
                                      self.fy * prim.markers[:, 1] / z + self.cy], axis=1)).astype(np.int64)
        color, depth, ident, open_px, open_centre = self._draw(0, prim, drawn, centre_px)
        area = _disc_area_px(prim.markers, prim.normals, self.marker_radius, self.fx, self.fy)
        idents, centres, pixels = [ident], [open_centre], [open_px]
        if earlier is not None:
            h, w = depth.shape
            box = _hand_box(np.stack([prim.capsules, earlier.capsules]), prim.radii, self.fx, self.fy, self.cx, self.cy, w, h)
            other, _, ident_b, open_b, centre_b = self._draw(1, earlier, drawn, centre_px, box)
            _blend_half(color, other, box[0].start, box[0].stop, box[1].start, box[1].stop)
            idents.append(ident_b)
            centres.append(centre_b)
            pixels.append(open_b)
        visible = _marker_visibility(idents, centre_px, centres, pixels, area) & drawn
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
        _cast_hand_shadows(color, ident, self.table_xy, self._stamp, self._mark, caps, prim.radii,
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
