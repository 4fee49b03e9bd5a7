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

from synergrasp.datasets._kernels import Pinhole, StaticScene, cast_static_nb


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
    cast_static_nb(StaticScene(kinds, params, albedo, textures, grid),
                   np.ascontiguousarray(task_from_camera[:3, :3], dtype=float),
                   np.ascontiguousarray(task_from_camera[:3, 3], dtype=float), Pinhole(fx, fy, cx, cy),
                   np.asarray(light_task, float), ambient, color, depth, table_xy)
    return color, depth, table_xy


# --------------------------------------------------------------------------------------------
# Hand (numba)
