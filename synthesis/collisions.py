"""Collisions of the hand: with the object and its stand, with the table, and between fingers.

Geometry (synergrasp/robot_hand/model.py): links are capsules of radius ρ around their axis segments; the palm is a box,
checked exactly against spheres and elsewhere at points covering its surface 10 mm apart (a 40 mm
cylinder can sink at most ~0.6 mm between them). A pair "collides" when it interpenetrates by more
than ``tolerance`` (1 mm by default), the same slack the closing command allows.

- link vs solid: the clearance is min over the axis of sdf − ρ. For a convex solid the sdf along a
  segment is convex, so a golden-section search finds that minimum to micrometres; meshes
  (not convex) are sampled every 2.5 mm and the search refines about the least sample.
- link vs table (z = 0): the lowest end of the axis minus ρ; the palm box by its corners.
- finger vs finger and finger vs palm: the hand's own geometry, shared with the database's
  retargeting (synergrasp/robot_hand/self_collision.py and its compiled twins).

The numpy functions are vectorised over candidates (tests, the batched chains); their compiled twins
for one candidate (the annealing chains, closing) are in _kernels.py. The compiled ones skip pairs
whose bounding spheres are more than ``EXACT_WITHIN`` apart and then report that lower bound: every
clearance within 5 mm of contact is exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import SynthesisError
from synergrasp.robot_hand.model import HandModel, HandPose
from synergrasp.robot_hand.self_collision import LINK_PAIRS, PALM_LINKS, box_sdf, box_segment_clearance, golden_min, segment_distance
from synergrasp.synthesis._kernels import MESH_SEGMENT_STEP
from synergrasp.synthesis.objects import Scene, Solid, Sphere


@dataclass(frozen=True)
class CollisionSettings:
    tolerance: float = 0.001  # m of interpenetration allowed (contact slack)

    def __post_init__(self):
        check_fields(self, SynthesisError, non_negative=("tolerance",))


# --- numpy, vectorised over candidates ---------------------------------------------------------


def segment_clearance(solid: Solid, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """min over the segment a→b of the solid's signed distance (...,), for segments (..., 3)."""
    if not solid.convex:    # samples, then the search about the least (as segment_clearance_nb)
        length = np.linalg.norm(b - a, axis=-1).max(initial=0.0)
        n = max(int(math.ceil(length / MESH_SEGMENT_STEP)), 1)
        s = np.linspace(0.0, 1.0, n + 1)
        pts = a[..., None, :] + s[:, None] * (b - a)[..., None, :]
        d = solid.signed_distance(pts)
        arg = d.argmin(axis=-1)
        refined = golden_min(lambda t: solid.signed_distance(a + t[..., None] * (b - a)), a.shape[:-1],
                             np.maximum(arg - 1, 0) / n, np.minimum(arg + 1, n) / n)
        return np.minimum(d.min(axis=-1), refined)
    return golden_min(lambda s: solid.signed_distance(a + s[..., None] * (b - a)), a.shape[:-1])


@dataclass
class CollisionReport:
    """Clearances (m; negative = interpenetration) of candidates (N,)."""

    link_solid: np.ndarray   # (N, 15) each link against the object and its obstacles
    link_other: np.ndarray   # (N, 15) each link against other fingers, the palm and the table
    palm_solid: np.ndarray   # (N,) palm box against the object and its obstacles
    palm_table: np.ndarray   # (N,) lowest palm corner above the table
    tolerance: float

    @property
    def collides(self) -> np.ndarray:
        tol = -self.tolerance
        return (self.link_solid.min(-1) < tol) | (self.link_other.min(-1) < tol) | (self.palm_solid < tol) | (self.palm_table < tol)


def check(model: HandModel, pose: HandPose, scene: Scene, settings: CollisionSettings = CollisionSettings()) -> CollisionReport:
    """Every clearance of hand poses (leading axes flattened to N) in a scene."""
    seg = pose.segments.reshape(-1, 15, 2, 3)
    R = pose.R.reshape(-1, 3, 3)
    t = pose.t.reshape(-1, 3)
    n = seg.shape[0]
    rho = model.radius
    a, b = seg[:, :, 0], seg[:, :, 1]
    link_solid = np.full((n, 15), np.inf)
    palm_world = np.einsum("nij,mj->nmi", R, model.palm_samples) + t[:, None, :]
    palm_solid = np.full(n, np.inf)
    for solid in scene.solids():
        link_solid = np.minimum(link_solid, segment_clearance(solid, a, b) - rho)
        if isinstance(solid, Sphere):
            local = np.einsum("nji,nj->ni", R, solid.centre - t)
            palm_solid = np.minimum(palm_solid, box_sdf(local, model.palm_centre, model.palm_half) - solid.radius_m)
        else:
            palm_solid = np.minimum(palm_solid, solid.signed_distance(palm_world).min(-1))
    table = np.minimum(a[..., 2], b[..., 2]) - rho
    i, j = LINK_PAIRS[:, 0], LINK_PAIRS[:, 1]
    pair = segment_distance(a[:, i], b[:, i], a[:, j], b[:, j]) - 2 * rho
    other = table.copy()
    np.minimum.at(other, (slice(None), i), pair)
    np.minimum.at(other, (slice(None), j), pair)
    # palm box in hand coordinates: p_h = Rᵀ (p − t)
    ah = np.einsum("nji,nkj->nki", R, a[:, PALM_LINKS] - t[:, None, :])
    bh = np.einsum("nji,nkj->nki", R, b[:, PALM_LINKS] - t[:, None, :])
    other[:, PALM_LINKS] = np.minimum(other[:, PALM_LINKS], box_segment_clearance(ah, bh, model.palm_centre, model.palm_half) - rho)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * model.palm_half + model.palm_centre
    palm_table = (np.einsum("nij,mj->nmi", R, corners) + t[:, None, :])[..., 2].min(-1)
    return CollisionReport(link_solid, other, palm_solid, palm_table, settings.tolerance)
