"""Collisions of the hand: with the object and its stand, with the table, and between fingers.

Geometry (hand.py): links are capsules of radius ρ around their axis segments; the palm is a box,
checked exactly against spheres and elsewhere at points covering its surface 10 mm apart (a 40 mm
cylinder can sink at most ~0.6 mm between them). A pair "collides" when it interpenetrates by more
than ``tolerance`` (1 mm by default), the same slack the closing command allows.

- link vs solid: the clearance is min over the axis of sdf − ρ. For a convex solid the sdf along a
  segment is convex, so a golden-section search finds that minimum to micrometres; non-convex meshes
  are sampled every 5 mm instead.
- link vs table (z = 0): the lowest end of the axis minus ρ; the palm box by its corners.
- finger vs finger: segment–segment distance − 2ρ for every pair of links of different fingers.
- finger vs palm: the thumb's links and the long fingers' medial and distal links (the proximal
  links are attached at the palm's edge) against the palm box's exact signed distance.

The numpy functions are vectorised over candidates (meshes, tests); the ``*_nb`` functions are
their compiled twins for one candidate (the annealing chains, closing). Both skip pairs whose
bounding spheres are more than ``EXACT_WITHIN`` apart and then report that lower bound (numpy only
for meshes, where exact queries are slow): every clearance within 5 mm of contact is exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from synergrasp.synthesis.hand import HandModel, HandPose
from synergrasp.synthesis.objects import SPHERE, Scene, Solid, Sphere, solid_sdf

GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
GOLDEN_STEPS = 16
MESH_SAMPLE_SPACING = 0.005
#: Clearances skip a solid whose bounding sphere is farther than this (m) and report that lower
#: bound instead: decisions near contact always see exact numbers.
EXACT_WITHIN = 0.005
#: Link indices checked against the palm: the thumb's three links and the long fingers' medial + distal.
PALM_LINKS = np.array([0, 1, 2] + [3 * f + k for f in range(1, 5) for k in (1, 2)])
#: Every pair of links on different fingers.
LINK_PAIRS = np.array([(i, j) for i in range(15) for j in range(i + 1, 15) if i // 3 != j // 3])


@dataclass(frozen=True)
class CollisionSettings:
    tolerance: float = 0.001  # m of interpenetration allowed (contact slack)


# --- numpy, vectorised over candidates ---------------------------------------------------------


def near_signed_distance(solid: Solid, points: np.ndarray) -> np.ndarray:
    """The solid's signed distance (...,) where within ``EXACT_WITHIN`` of its bounding sphere; beyond,
    the lower bound |p − c| − R (saves the slow exact queries of meshes)."""
    lower = np.linalg.norm(points - solid.centre, axis=-1) - solid.bounding_radius
    near = lower <= EXACT_WITHIN
    if near.any():
        lower[near] = solid.signed_distance(points[near])
    return lower


def golden_min(f, shape) -> np.ndarray:
    """min over s ∈ [0, 1] of a convex f(s) for arrays of problems of ``shape`` (golden-section search)."""
    lo, hi = np.zeros(shape), np.ones(shape)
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
    if not solid.convex:
        length = np.linalg.norm(b - a, axis=-1).max(initial=0.0)
        n = max(2, int(math.ceil(length / MESH_SAMPLE_SPACING)) + 1)
        s = np.linspace(0.0, 1.0, n)
        pts = a[..., None, :] + s[:, None] * (b - a)[..., None, :]
        return near_signed_distance(solid, pts).min(axis=-1)
    return golden_min(lambda s: solid.signed_distance(a + s[..., None] * (b - a)), a.shape[:-1])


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


def box_sdf(points, centre, half) -> np.ndarray:
    """Signed distance (...,) of points (..., 3) to an axis-aligned box (centre, half extents)."""
    q = np.abs(points - centre) - half
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


def _box_segment_clearance(a, b, centre, half):
    return golden_min(lambda s: box_sdf(a + s[..., None] * (b - a), centre, half), a.shape[:-1])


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
            palm_solid = np.minimum(palm_solid, near_signed_distance(solid, palm_world).min(-1))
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


# --- compiled twins for one candidate ------------------------------------------------------------


@njit(cache=True)
def segment_clearance_nb(s, ax, ay, az, bx, by, bz):
    """min over the segment of the packed convex solid's signed distance (golden-section search)."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    lo, hi = 0.0, 1.0
    x1 = hi - GOLDEN * (hi - lo)
    x2 = lo + GOLDEN * (hi - lo)
    f1 = solid_sdf(s, ax + x1 * dx, ay + x1 * dy, az + x1 * dz)[0]
    f2 = solid_sdf(s, ax + x2 * dx, ay + x2 * dy, az + x2 * dz)[0]
    for _ in range(GOLDEN_STEPS):
        if f1 < f2:
            hi = x2
            x2, f2 = x1, f1
            x1 = hi - GOLDEN * (hi - lo)
            f1 = solid_sdf(s, ax + x1 * dx, ay + x1 * dy, az + x1 * dz)[0]
        else:
            lo = x1
            x1, f1 = x2, f2
            x2 = lo + GOLDEN * (hi - lo)
            f2 = solid_sdf(s, ax + x2 * dx, ay + x2 * dy, az + x2 * dz)[0]
    m = min(f1, f2)
    m = min(m, solid_sdf(s, ax, ay, az)[0])
    return min(m, solid_sdf(s, bx, by, bz)[0])


@njit(cache=True)
def box_sdf_nb(px, py, pz, centre, half):
    qx = abs(px - centre[0]) - half[0]
    qy = abs(py - centre[1]) - half[1]
    qz = abs(pz - centre[2]) - half[2]
    ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
    return math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(qx, max(qy, qz)), 0.0)


@njit(cache=True)
def box_segment_clearance_nb(ax, ay, az, bx, by, bz, centre, half):
    dx, dy, dz = bx - ax, by - ay, bz - az
    lo, hi = 0.0, 1.0
    x1 = hi - GOLDEN * (hi - lo)
    x2 = lo + GOLDEN * (hi - lo)
    f1 = box_sdf_nb(ax + x1 * dx, ay + x1 * dy, az + x1 * dz, centre, half)
    f2 = box_sdf_nb(ax + x2 * dx, ay + x2 * dy, az + x2 * dz, centre, half)
    for _ in range(GOLDEN_STEPS):
        if f1 < f2:
            hi = x2
            x2, f2 = x1, f1
            x1 = hi - GOLDEN * (hi - lo)
            f1 = box_sdf_nb(ax + x1 * dx, ay + x1 * dy, az + x1 * dz, centre, half)
        else:
            lo = x1
            x1, f1 = x2, f2
            x2 = lo + GOLDEN * (hi - lo)
            f2 = box_sdf_nb(ax + x2 * dx, ay + x2 * dy, az + x2 * dz, centre, half)
    m = min(min(f1, f2), box_sdf_nb(ax, ay, az, centre, half))
    return min(m, box_sdf_nb(bx, by, bz, centre, half))


@njit(cache=True)
def segment_distance_nb(seg, i, j):
    """Shortest distance between link axes i and j of seg (15, 2, 3)."""
    d1x, d1y, d1z = seg[i, 1, 0] - seg[i, 0, 0], seg[i, 1, 1] - seg[i, 0, 1], seg[i, 1, 2] - seg[i, 0, 2]
    d2x, d2y, d2z = seg[j, 1, 0] - seg[j, 0, 0], seg[j, 1, 1] - seg[j, 0, 1], seg[j, 1, 2] - seg[j, 0, 2]
    rx, ry, rz = seg[i, 0, 0] - seg[j, 0, 0], seg[i, 0, 1] - seg[j, 0, 1], seg[i, 0, 2] - seg[j, 0, 2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    c = d1x * rx + d1y * ry + d1z * rz
    b = d1x * d2x + d1y * d2y + d1z * d2z
    denom = a * e - b * b
    s = 0.0
    if denom > 1e-18:
        s = min(max((b * f - c * e) / denom, 0.0), 1.0)
    t = (b * s + f) / max(e, 1e-18)
    if t < 0:
        s = min(max(-c / max(a, 1e-18), 0.0), 1.0)
    elif t > 1:
        s = min(max((b - c) / max(a, 1e-18), 0.0), 1.0)
    t = min(max(t, 0.0), 1.0)
    ex = rx + s * d1x - t * d2x
    ey = ry + s * d1y - t * d2y
    ez = rz + s * d1z - t * d2z
    return math.sqrt(ex * ex + ey * ey + ez * ez)


@njit(cache=True)
def link_solid_clearance_nb(seg, k, radius, solids):
    """Clearance of link k against every packed solid (m). Exact up to ``EXACT_WITHIN``; beyond, a lower bound."""
    best = np.inf
    ax, ay, az = seg[k, 0, 0], seg[k, 0, 1], seg[k, 0, 2]
    bx, by, bz = seg[k, 1, 0], seg[k, 1, 1], seg[k, 1, 2]
    mx, my, mz = 0.5 * (ax + bx), 0.5 * (ay + by), 0.5 * (az + bz)
    half = 0.5 * math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
    for s in range(solids.shape[0]):
        sol = solids[s]
        reach = math.sqrt((mx - sol[1]) ** 2 + (my - sol[2]) ** 2 + (mz - sol[3]) ** 2) - half - radius - sol[7]
        if reach > EXACT_WITHIN:
            best = min(best, reach)
            continue
        # the sdf is 1-Lipschitz: its value at the midpoint bounds it along the segment
        reach = solid_sdf(sol, mx, my, mz)[0] - half - radius
        if reach > EXACT_WITHIN:
            best = min(best, reach)
        else:
            best = min(best, segment_clearance_nb(sol, ax, ay, az, bx, by, bz) - radius)
    return best


@njit(cache=True)
def _pair_clearance_nb(seg, i, j, radius, cutoff):
    """Clearance of links i and j, or a lower bound above ``cutoff`` (bounding spheres apart)."""
    mx = 0.5 * (seg[i, 0, 0] + seg[i, 1, 0] - seg[j, 0, 0] - seg[j, 1, 0])
    my = 0.5 * (seg[i, 0, 1] + seg[i, 1, 1] - seg[j, 0, 1] - seg[j, 1, 1])
    mz = 0.5 * (seg[i, 0, 2] + seg[i, 1, 2] - seg[j, 0, 2] - seg[j, 1, 2])
    li = math.sqrt((seg[i, 1, 0] - seg[i, 0, 0]) ** 2 + (seg[i, 1, 1] - seg[i, 0, 1]) ** 2 + (seg[i, 1, 2] - seg[i, 0, 2]) ** 2)
    lj = math.sqrt((seg[j, 1, 0] - seg[j, 0, 0]) ** 2 + (seg[j, 1, 1] - seg[j, 0, 1]) ** 2 + (seg[j, 1, 2] - seg[j, 0, 2]) ** 2)
    bound = math.sqrt(mx * mx + my * my + mz * mz) - 0.5 * (li + lj) - 2 * radius
    if bound > cutoff:
        return bound
    return segment_distance_nb(seg, i, j) - 2 * radius


@njit(cache=True)
def _palm_link_clearance_nb(seg, k, R, t, radius, palm_centre, palm_half, cutoff):
    """Clearance of link k against the palm box, or a lower bound above ``cutoff``."""
    ax = R[0, 0] * (seg[k, 0, 0] - t[0]) + R[1, 0] * (seg[k, 0, 1] - t[1]) + R[2, 0] * (seg[k, 0, 2] - t[2])
    ay = R[0, 1] * (seg[k, 0, 0] - t[0]) + R[1, 1] * (seg[k, 0, 1] - t[1]) + R[2, 1] * (seg[k, 0, 2] - t[2])
    az = R[0, 2] * (seg[k, 0, 0] - t[0]) + R[1, 2] * (seg[k, 0, 1] - t[1]) + R[2, 2] * (seg[k, 0, 2] - t[2])
    bx = R[0, 0] * (seg[k, 1, 0] - t[0]) + R[1, 0] * (seg[k, 1, 1] - t[1]) + R[2, 0] * (seg[k, 1, 2] - t[2])
    by = R[0, 1] * (seg[k, 1, 0] - t[0]) + R[1, 1] * (seg[k, 1, 1] - t[1]) + R[2, 1] * (seg[k, 1, 2] - t[2])
    bz = R[0, 2] * (seg[k, 1, 0] - t[0]) + R[1, 2] * (seg[k, 1, 1] - t[1]) + R[2, 2] * (seg[k, 1, 2] - t[2])
    half = 0.5 * math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
    # the box's sdf is 1-Lipschitz: its value at the midpoint bounds it along the whole segment
    bound = box_sdf_nb(0.5 * (ax + bx), 0.5 * (ay + by), 0.5 * (az + bz), palm_centre, palm_half) - half - radius
    if bound > cutoff:
        return bound
    return box_segment_clearance_nb(ax, ay, az, bx, by, bz, palm_centre, palm_half) - radius


@njit(cache=True)
def checks_palm(k):
    """Whether link k is checked against the palm (the thumb's links, the long fingers' medial and distal)."""
    return k < 3 or k % 3 != 0


@njit(cache=True)
def link_other_clearance_nb(seg, k, R, t, radius, palm_centre, palm_half):
    """Clearance of link k against the table, the other fingers' links and (if checked) the palm.

    Exact up to ``EXACT_WITHIN``; beyond, a lower bound.
    """
    best = min(seg[k, 0, 2], seg[k, 1, 2]) - radius
    fk = k // 3
    for j in range(15):
        if j // 3 != fk:
            best = min(best, _pair_clearance_nb(seg, k, j, radius, EXACT_WITHIN))
    if checks_palm(k):
        best = min(best, _palm_link_clearance_nb(seg, k, R, t, radius, palm_centre, palm_half, EXACT_WITHIN))
    return best


@njit(cache=True)
def self_collides_nb(seg, R, t, radius, palm_centre, palm_half, tol):
    """Finger–finger or finger–palm interpenetration beyond ``tol`` (each pair tested once).

    Pairs whose bounding spheres (about the link midpoints) are apart are skipped without a
    segment–segment distance.
    """
    lim = -tol
    mid = np.empty((15, 3))
    half = np.empty(15)
    for i in range(15):
        for d in range(3):
            mid[i, d] = 0.5 * (seg[i, 0, d] + seg[i, 1, d])
        half[i] = 0.5 * math.sqrt((seg[i, 1, 0] - seg[i, 0, 0]) ** 2 + (seg[i, 1, 1] - seg[i, 0, 1]) ** 2
                                  + (seg[i, 1, 2] - seg[i, 0, 2]) ** 2)
    for i in range(15):
        for j in range(3 * (i // 3 + 1), 15):
            reach = half[i] + half[j] + 2 * radius
            d2 = (mid[i, 0] - mid[j, 0]) ** 2 + (mid[i, 1] - mid[j, 1]) ** 2 + (mid[i, 2] - mid[j, 2]) ** 2
            if d2 < reach * reach and segment_distance_nb(seg, i, j) - 2 * radius < lim:
                return True
        if checks_palm(i) and _palm_link_clearance_nb(seg, i, R, t, radius, palm_centre, palm_half, 0.0) < lim:
            return True
    return False


@njit(cache=True)
def palm_clearances_nb(R, t, palm_centre, palm_half, palm_samples, solids):
    """(palm against solids, lowest palm corner z) of one candidate.

    Spheres are exact (box sdf at the centre − r); other solids use the surface samples, skipping
    those out of reach of the solid's bounding sphere (tested in the hand frame).
    """
    cx = R[0, 0] * palm_centre[0] + R[0, 1] * palm_centre[1] + R[0, 2] * palm_centre[2] + t[0]
    cy = R[1, 0] * palm_centre[0] + R[1, 1] * palm_centre[1] + R[1, 2] * palm_centre[2] + t[1]
    cz = R[2, 0] * palm_centre[0] + R[2, 1] * palm_centre[1] + R[2, 2] * palm_centre[2] + t[2]
    diag = math.sqrt(palm_half[0] ** 2 + palm_half[1] ** 2 + palm_half[2] ** 2)
    zmin = cz - (abs(R[2, 0]) * palm_half[0] + abs(R[2, 1]) * palm_half[1] + abs(R[2, 2]) * palm_half[2])
    best = np.inf
    for s in range(solids.shape[0]):
        sol = solids[s]
        reach = math.sqrt((cx - sol[1]) ** 2 + (cy - sol[2]) ** 2 + (cz - sol[3]) ** 2) - diag - sol[7]
        if reach > EXACT_WITHIN:
            best = min(best, reach)
            continue
        # the solid's centre in the hand frame
        lx = R[0, 0] * (sol[1] - t[0]) + R[1, 0] * (sol[2] - t[1]) + R[2, 0] * (sol[3] - t[2])
        ly = R[0, 1] * (sol[1] - t[0]) + R[1, 1] * (sol[2] - t[1]) + R[2, 1] * (sol[3] - t[2])
        lz = R[0, 2] * (sol[1] - t[0]) + R[1, 2] * (sol[2] - t[1]) + R[2, 2] * (sol[3] - t[2])
        if int(sol[0]) == SPHERE:
            best = min(best, box_sdf_nb(lx, ly, lz, palm_centre, palm_half) - sol[4])
            continue
        cut = (sol[7] + EXACT_WITHIN) ** 2
        for m in range(palm_samples.shape[0]):
            p = palm_samples[m]
            if (p[0] - lx) ** 2 + (p[1] - ly) ** 2 + (p[2] - lz) ** 2 > cut:
                continue
            x = R[0, 0] * p[0] + R[0, 1] * p[1] + R[0, 2] * p[2] + t[0]
            y = R[1, 0] * p[0] + R[1, 1] * p[1] + R[1, 2] * p[2] + t[1]
            z = R[2, 0] * p[0] + R[2, 1] * p[1] + R[2, 2] * p[2] + t[2]
            best = min(best, solid_sdf(sol, x, y, z)[0])
        best = min(best, sol[7] + EXACT_WITHIN)
    return best, zmin


@njit(cache=True)
def collides_nb(seg, R, t, radius, palm_centre, palm_half, palm_samples, solids, tol):
    """True when one candidate interpenetrates anything by more than ``tol``; cheapest tests first."""
    lim = -tol
    for k in range(15):
        if min(seg[k, 0, 2], seg[k, 1, 2]) - radius < lim:
            return True
    for k in range(15):
        if link_solid_clearance_nb(seg, k, radius, solids) < lim:
            return True
    pc, pz = palm_clearances_nb(R, t, palm_centre, palm_half, palm_samples, solids)
    if pz < lim or pc < lim:
        return True
    return self_collides_nb(seg, R, t, radius, palm_centre, palm_half, tol)
