"""The hand of a synthetic session, rasterised per frame over the static scene
(:mod:`synergrasp.datasets.scene`); the sensor's effects follow in :mod:`synergrasp.datasets.sensor`.

Hand — ``_kernels.draw_hand_nb``, numba, per frame, only inside each primitive's screen bounding box:
capsules (bones, palm edges, forearm), triangles (palm faces) and one-sided discs (the paper
markers), z-buffered against the static scene. Every pixel also records which marker, if any, is its
front surface; a marker is visible when the hand and the scene leave its centre pixel or enough of
its disc open (another marker over it does not hide it).

:class:`FrameRenderer` puts the two together per frame: the hand's shadow on the table
(``_kernels.cast_hand_shadows_nb``, a ray to the light from each table pixel near it) and, when asked,
motion blur (the colour is the mean of the hand at two instants of the exposure).

Rays: pixel (u, v) has direction ((u − cx)/fx, (v − cy)/fy, 1) in the camera frame, so the ray
parameter is the z-depth.
"""

from __future__ import annotations

import numpy as np

from synergrasp.datasets._kernels import NO_SURFACE, HandShapes, Pinhole, blend_half_nb, cast_hand_shadows_nb, draw_hand_nb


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

    idents: (H, W) int8 arrays from ``_kernels.draw_hand_nb``; centre_px: (21, 2) int (u, v) of the
    projected centres; open_centre, open_px: per instant, (21,) from ``_kernels.draw_hand_nb``;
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
        whether the pixel centre_px (21, 2) that hand and scene leave open (see ``_kernels.draw_hand_nb``)."""
        color, depth, ident = self._buffers[which]
        open_px, open_centre = np.zeros(len(drawn), np.int64), np.zeros(len(drawn), np.bool_)
        if box is None:
            np.copyto(color, self.static_color)
            np.copyto(depth, self.static_depth)
            ident.fill(NO_SURFACE)
        else:
            color[box], depth[box], ident[box] = self.static_color[box], self.static_depth[box], NO_SURFACE
        shapes = HandShapes(prim.capsules, prim.radii, self.skin_rgb, prim.triangles, self.palm_rgb, prim.markers,
                            prim.normals, self.marker_radius, self.marker_rgb, drawn)
        draw_hand_nb(color, depth, ident, shapes, Pinhole(self.fx, self.fy, self.cx, self.cy), self.light, self.ambient,
                     self._under, centre_px, open_px, open_centre)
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
            blend_half_nb(color, other, box[0].start, box[0].stop, box[1].start, box[1].stop)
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
        cast_hand_shadows_nb(color, ident, self.table_xy, self._stamp, self._mark, caps, prim.radii,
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
