"""Collisions of the hand: with the object and its stand, with the table, and between fingers.

Geometry (hand.py): links are capsules of radius ρ around their axis segments; the palm is a box,
checked exactly against spheres and elsewhere at points covering its surface 10 mm apart (a 40 mm
cylinder can sink at most ~0.6 mm between them). A pair "collides" when it interpenetrates by more
than ``tolerance`` (1 mm by default), the same slack the closing command allows.

- link vs solid: the clearance is min over the axis of sdf − ρ. For a convex solid the sdf along a
  segment is convex, so a golden-section search finds that minimum to micrometres; meshes
  (not convex) are sampled every 2.5 mm and the search refines about the least sample.
- link vs table (z = 0): the lowest end of the axis minus ρ; the palm box by its corners.
- finger vs finger: segment–segment distance − 2ρ for every pair of links of different fingers.
- finger vs palm: the thumb's links and the long fingers' medial and distal links (the proximal
  links are attached at the palm's edge) against the palm box's exact signed distance.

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
from synergrasp.synthesis._kernels import GOLDEN, GOLDEN_STEPS, MESH_SEGMENT_STEP
from synergrasp.synthesis.hand import HandModel, HandPose
from synergrasp.synthesis.objects import Scene, Solid, Sphere

#: Link indices checked against the palm: the thumb's three links and the long fingers' medial + distal.
PALM_LINKS = np.array([0, 1, 2] + [3 * f + k for f in range(1, 5) for k in (1, 2)])
#: Every pair of links on different fingers.
LINK_PAIRS = np.array([(i, j) for i in range(15) for j in range(i + 1, 15) if i // 3 != j // 3])


@dataclass(frozen=True)
class CollisionSettings:
    tolerance: float = 0.001  # m of interpenetration allowed (contact slack)

    def __post_init__(self):
        check_fields(self, SynthesisError, non_negative=("tolerance",))


# --- numpy, vectorised over candidates ---------------------------------------------------------


def _golden_min(f, shape, lo=None, hi=None) -> np.ndarray:
    """min over s ∈ [lo, hi] (default [0, 1]) of a convex f(s) for arrays of problems of ``shape``
    (golden-section search), and f at 0 and 1."""
    lo = np.zeros(shape) if lo is None else lo
    hi = np.ones(shape) if hi is None else hi
    x1, x2 = hi - GOLDEN * (hi - lo), lo + GOLDEN * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(GOLDEN_STEPS):
        left = f1 < f2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        nx1 = np.where(left, hi - GOLDEN * (hi - lo), x2)
        nx2 = np.where(left, x1, lo + GOLDEN * (hi - lo))
        fn = f(np.where(left, nx1, nx2))
        f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
        x1, x2 = nx1, nx2
    return np.minimum(np.minimum(f1, f2), np.minimum(f(np.zeros(shape)), f(np.ones(shape))))


def segment_clearance(solid: Solid, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """min over the segment a→b of the solid's signed distance (...,), for segments (..., 3)."""
    if not solid.convex:    # samples, then the search about the least (as segment_clearance_nb)
        length = np.linalg.norm(b - a, axis=-1).max(initial=0.0)
        n = max(int(math.ceil(length / MESH_SEGMENT_STEP)), 1)
        s = np.linspace(0.0, 1.0, n + 1)
        pts = a[..., None, :] + s[:, None] * (b - a)[..., None, :]
        d = solid.signed_distance(pts)
        arg = d.argmin(axis=-1)
        refined = _golden_min(lambda t: solid.signed_distance(a + t[..., None] * (b - a)), a.shape[:-1],
                             np.maximum(arg - 1, 0) / n, np.minimum(arg + 1, n) / n)
        return np.minimum(d.min(axis=-1), refined)
    return _golden_min(lambda s: solid.signed_distance(a + s[..., None] * (b - a)), a.shape[:-1])


def segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Shortest distance (...,) between segments p0→p1 and q0→q1 (..., 3) (Ericson, RTCD §5.1.9)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("...i,...i", d1, d1)
    e = np.einsum("...i,...i", d2, d2)
    f = np.einsum("...i,...i", d2, r)
    c = np.einsum("...i,...i", d1, r)
    b = np.einsum("...i,...i", d1, d2)
    denom = a * e - b * b
    s = np.where(denom > 1e-18, np.clip((b * f - c * e) / np.where(denom > 1e-18, denom, 1.0), 0, 1), 0.0)
    t = (b * s + f) / np.maximum(e, 1e-18)
    s = np.where(t < 0, np.clip(-c / np.maximum(a, 1e-18), 0, 1), np.where(t > 1, np.clip((b - c) / np.maximum(a, 1e-18), 0, 1), s))
    t = np.clip(t, 0, 1)
    diff = (p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)
    return np.linalg.norm(diff, axis=-1)


def _box_sdf(points, centre, half) -> np.ndarray:
    """Signed distance (...,) of points (..., 3) to an axis-aligned box (centre, half extents)."""
    q = np.abs(points - centre) - half
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


def _box_segment_clearance(a, b, centre, half):
    return _golden_min(lambda s: _box_sdf(a + s[..., None] * (b - a), centre, half), a.shape[:-1])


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
            palm_solid = np.minimum(palm_solid, _box_sdf(local, model.palm_centre, model.palm_half) - solid.radius_m)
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
    other[:, PALM_LINKS] = np.minimum(other[:, PALM_LINKS], _box_segment_clearance(ah, bh, model.palm_centre, model.palm_half) - rho)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * model.palm_half + model.palm_centre
    palm_table = (np.einsum("nij,mj->nmi", R, corners) + t[:, None, :])[..., 2].min(-1)
    return CollisionReport(link_solid, other, palm_solid, palm_table, settings.tolerance)
