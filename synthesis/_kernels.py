"""The compiled (numba) kernels of synthesis's collisions and annealing, one candidate at a time.

Their numpy twins, vectorised over candidates, stay beside the geometry they compute
(objects.py, quality.py, collisions.py, annealing.py); tests/synthesis/test_synthesis_kernels.py checks that both agree. Every kernel's
name ends in ``_nb``. The annealing kernels take the hand, synergies and scene arrays as one
:class:`Kernel` (a NamedTuple, which numba reads field by field) instead of fifteen positional arrays.
The hand's own kernels (forward kinematics, eq. 4, link vs link and link vs palm) are shared with the
database's retargeting: synergrasp/robot_hand/_kernels.py.

Collisions (the geometry is collisions.py's docstring): link vs solid by a golden-section search
along the link's axis (convex solids), link vs link, link vs palm box, palm vs solids at the palm's
surface samples, each skipping pairs whose bounding spheres are more than ``EXACT_WITHIN`` apart
and reporting that lower bound. Annealing (annealing.py's docstring): one candidate's Q or +inf,
Ingber's neighbours, the redraws of colliding neighbours, the kept distinct states, the chain.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from synergrasp.robot_hand._kernels import (
    GOLDEN, GOLDEN_STEPS, box_sdf_nb, checks_palm_nb, forward_nb, pair_clearance_nb, palm_link_clearance_nb, posture_nb,
    rpy_matrix_nb, self_collides_nb,
)
from synergrasp.synthesis._field_kernels import field_sdf_nb
from synergrasp.synthesis.objects import CYLINDER, MESH, SPHERE

#: Clearances skip a solid whose bounding sphere is farther than this (m) and report that lower
#: bound instead: decisions near contact always see exact numbers.
EXACT_WITHIN = 0.005
#: A mesh's clearance along a link is sampled this finely (m), then refined about the least sample
#: (a mesh's distance along a segment need not be convex).
MESH_SEGMENT_STEP = 0.0025
#: Ingber's generating distribution is drawn again for a component that leaves its bounds, at most this often.
BOUND_REDRAWS = 50
#: Each redraw of a colliding neighbour halves the generating temperatures: near contact (where the
#: optimum lies) shorter steps are the ones that stay collision-free.
REDRAW_SHRINK = 0.5


class Kernel(NamedTuple):
    """What the annealing kernels read of one problem (synergrasp/robot_hand/model.py's HandModel arrays, m and rad)."""

    mean: np.ndarray          # (15,) the synergies' mean posture
    eig: np.ndarray           # (2, 15) the first two eigengrasps
    lower: np.ndarray         # (15,) joint limits
    upper: np.ndarray
    base_R: np.ndarray        # the fingers' base rotations and positions in the hand frame
    base_p: np.ndarray
    lengths: np.ndarray       # link lengths
    radius: float             # link capsule radius
    palm_contact: np.ndarray  # (3,) the palm's contact point, hand frame
    palm_centre: np.ndarray   # (3,) palm box centre and half sizes, hand frame
    palm_half: np.ndarray
    palm_samples: np.ndarray  # (M, 3) points covering the palm's surface, hand frame
    solids: np.ndarray        # (n, 8) packed solids, the target first (objects.pack_solids)
    alpha: float              # eq. 2's α (m)
    tol: float                # interpenetration allowed (m)
    free_map: np.ndarray      # (n1, n2) bool: the amplitude grid points where the hand is free of itself (robot_hand/free_region.py)
    free_lo: np.ndarray       # (2,) the grid's first (a1, a2), rad
    free_cell: np.ndarray     # (2,) its spacing, rad


# --- collisions: one candidate --------------------------------------------------------------------


@njit(cache=True)
def _segment_clearance_nb(s, ax, ay, az, bx, by, bz):
    """min over the segment of the packed solid's signed distance: a golden-section search for a
    convex solid; for a mesh, samples every ``MESH_SEGMENT_STEP`` and the search about the least."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    lo, hi = 0.0, 1.0
    best = np.inf
    if int(s[0]) == MESH:
        n = max(int(math.ceil(math.sqrt(dx * dx + dy * dy + dz * dz) / MESH_SEGMENT_STEP)), 1)
        arg = 0
        for i in range(n + 1):
            f = solid_sdf_nb(s, ax + i / n * dx, ay + i / n * dy, az + i / n * dz)[0]
            if f < best:
                best, arg = f, i
        lo, hi = max(arg - 1, 0) / n, min(arg + 1, n) / n
    x1 = hi - GOLDEN * (hi - lo)
    x2 = lo + GOLDEN * (hi - lo)
    f1 = solid_sdf_nb(s, ax + x1 * dx, ay + x1 * dy, az + x1 * dz)[0]
    f2 = solid_sdf_nb(s, ax + x2 * dx, ay + x2 * dy, az + x2 * dz)[0]
    for _ in range(GOLDEN_STEPS):
        if f1 < f2:
            hi = x2
            x2, f2 = x1, f1
            x1 = hi - GOLDEN * (hi - lo)
            f1 = solid_sdf_nb(s, ax + x1 * dx, ay + x1 * dy, az + x1 * dz)[0]
        else:
            lo = x1
            x1, f1 = x2, f2
            x2 = lo + GOLDEN * (hi - lo)
            f2 = solid_sdf_nb(s, ax + x2 * dx, ay + x2 * dy, az + x2 * dz)[0]
    m = min(f1, f2)
    m = min(m, solid_sdf_nb(s, ax, ay, az)[0])
    m = min(m, best)
    return min(m, solid_sdf_nb(s, bx, by, bz)[0])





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
        reach = solid_sdf_nb(sol, mx, my, mz)[0] - half - radius
        if reach > EXACT_WITHIN:
            best = min(best, reach)
        else:
            best = min(best, _segment_clearance_nb(sol, ax, ay, az, bx, by, bz) - radius)
    return best





@njit(cache=True)
def link_other_clearance_nb(seg, k, R, t, radius, palm_centre, palm_half):
    """Clearance of link k against the table, the other fingers' links and (if checked) the palm.

    Exact up to ``EXACT_WITHIN``; beyond, a lower bound.
    """
    best = min(seg[k, 0, 2], seg[k, 1, 2]) - radius
    fk = k // 3
    for j in range(15):
        if j // 3 != fk:
            best = min(best, pair_clearance_nb(seg, k, j, radius, EXACT_WITHIN))
    if checks_palm_nb(k):
        best = min(best, palm_link_clearance_nb(seg, k, R, t, radius, palm_centre, palm_half, EXACT_WITHIN))
    return best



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
            best = min(best, solid_sdf_nb(sol, x, y, z)[0])
        best = min(best, sol[7] + EXACT_WITHIN)
    return best, zmin


@njit(cache=True)
def _collides_nb(seg, R, t, radius, palm_centre, palm_half, palm_samples, solids, tol):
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


# --- annealing: one candidate's evaluation and the sequential chain ------------------------------------


@njit(cache=True)
def _evaluate_nb(x, k, q, R, seg, contacts, normals):
    """Q of one candidate x (8,), or +inf when it collides; k a :class:`Kernel` (scratch arrays q, R,
    seg, contacts, normals)."""
    posture_nb(k.mean, k.eig, x[:2], k.lower, k.upper, q)
    rpy_matrix_nb(x[5], x[6], x[7], R)
    t = x[2:5]
    forward_nb(q, R, t, k.base_R, k.base_p, k.lengths, k.radius, k.palm_contact, seg, contacts, normals)
    if _collides_nb(seg, R, t, k.radius, k.palm_centre, k.palm_half, k.palm_samples, k.solids, k.tol):
        return np.inf
    return quality_nb(k.solids[0], contacts, normals, k.alpha)


@njit(cache=True)
def evaluate_nb(X, k):
    """Q (N,) of candidates X (N, 8), +inf where they collide (the compiled twin of Problem.evaluate)."""
    out = np.empty(X.shape[0])
    q, R, seg = np.empty(15), np.empty((3, 3)), np.empty((15, 2, 3))
    contacts, normals = np.empty((11, 3)), np.empty((11, 3))
    for i in range(X.shape[0]):
        out[i] = _evaluate_nb(X[i], k, q, R, seg, contacts, normals)
    return out


@njit(cache=True)
def _ingber_step_nb(t, u):
    y = t * ((1.0 + 1.0 / t) ** abs(2.0 * u - 1.0) - 1.0)
    return -y if u < 0.5 else y


@njit(cache=True)
def _open_cell_nb(a1, a2, free_map, free_lo, free_cell):
    """False only where all four grid points of the map cell holding (a1, a2) self-collide (outside the map: True)."""
    n1, n2 = free_map.shape
    f1 = (a1 - free_lo[0]) / free_cell[0]
    f2 = (a2 - free_lo[1]) / free_cell[1]
    if not (0.0 <= f1 <= n1 - 1 and 0.0 <= f2 <= n2 - 1):
        return True
    i = min(int(math.floor(f1)), n1 - 2)
    j = min(int(math.floor(f2)), n2 - 2)
    return free_map[i, j] or free_map[i + 1, j] or free_map[i, j + 1] or free_map[i + 1, j + 1]


@njit(cache=True)
def _component_nb(x, lo, hi, i, gen_t):
    """Ingber's draw of component i about x[i], redrawn while it leaves [lo, hi] (clipped after the last)."""
    span = hi[i] - lo[i]
    for _ in range(BOUND_REDRAWS):
        v = x[i] + _ingber_step_nb(gen_t[i], np.random.random()) * span
        if lo[i] <= v <= hi[i]:
            return v
    return min(max(v, lo[i]), hi[i])


@njit(cache=True)
def _neighbour_nb(x, lo, hi, free, gen_t, out, k):
    """Ingber's neighbour of x in out, every free component inside [lo, hi], the amplitudes in the
    set's free region: a pair in a cell that self-collides at all four corners is drawn again (at most
    BOUND_REDRAWS times, then the current pair is kept); the exact collision test decides the rest."""
    for i in range(x.shape[0]):
        out[i] = _component_nb(x, lo, hi, i, gen_t) if free[i] else x[i]
    if not (free[0] or free[1]):
        return
    for _ in range(BOUND_REDRAWS):
        if _open_cell_nb(out[0], out[1], k.free_map, k.free_lo, k.free_cell):
            return
        for i in range(2):
            if free[i]:
                out[i] = _component_nb(x, lo, hi, i, gen_t)
    if not _open_cell_nb(out[0], out[1], k.free_map, k.free_lo, k.free_cell):
        out[0] = x[0]
        out[1] = x[1]


@njit(cache=True)
def _propose_nb(cur, lo, hi, free, gen_t0, decay, max_redraws, cand, k, q, R, seg, contacts, normals):
    """A collision-free neighbour of cur in cand and its Q, or +inf after max_redraws + 1 colliding draws.

    Returns (Q, colliding draws). Each redraw halves the generating temperatures.
    """
    gen_t = gen_t0 * decay
    hits = 0
    for _ in range(max_redraws + 1):
        _neighbour_nb(cur, lo, hi, free, gen_t, cand, k)
        qn = _evaluate_nb(cand, k, q, R, seg, contacts, normals)
        if qn < np.inf:
            return qn, hits
        hits += 1
        gen_t *= REDRAW_SHRINK
    return np.inf, hits


@njit(cache=True)
def _near_nb(x, y, lo, hi, free, min_sep):
    """x and y within ``min_sep`` of each other: max over free variables of |Δ|/range."""
    for d in range(x.shape[0]):
        if free[d] and hi[d] > lo[d] and abs(x[d] - y[d]) > min_sep * (hi[d] - lo[d]):
            return False
    return True


@njit(cache=True)
def _remember_nb(kept_x, kept_q, x, qx, lo, hi, free, min_sep):
    """Keep x (Q qx) among the best distinct candidates kept_x (K, 8), kept_q (K,) (unsorted, +inf empty).

    A kept candidate within ``min_sep`` of x that is at least as good rejects x; otherwise x takes the
    place of every kept one within ``min_sep`` (all worse), or else of the worst kept one when better
    than that. So the kept candidates stay pairwise more than ``min_sep`` apart.
    """
    for i in range(kept_q.shape[0]):
        if kept_q[i] < np.inf and kept_q[i] <= qx and _near_nb(x, kept_x[i], lo, hi, free, min_sep):
            return
    slot = -1
    for i in range(kept_q.shape[0]):
        if kept_q[i] < np.inf and _near_nb(x, kept_x[i], lo, hi, free, min_sep):
            kept_q[i] = np.inf
            if slot < 0:
                slot = i
    if slot < 0:
        slot = 0
        for i in range(kept_q.shape[0]):
            if kept_q[i] > kept_q[slot]:
                slot = i
        if qx >= kept_q[slot]:
            return
    kept_x[slot] = x
    kept_q[slot] = qx


@njit(cache=True)
def _seed_nb(seed):
    np.random.seed(seed)


@njit(cache=True)
def _chain_nb(x0, q0, lo, hi, free, n_iter, t_in, gen_t0, c, dim, max_redraws, energy_scale, seed, keep, min_sep, kernel):
    np.random.seed(seed)
    q, R, seg = np.empty(15), np.empty((3, 3)), np.empty((15, 2, 3))
    contacts, normals = np.empty((11, 3)), np.empty((11, 3))
    cur = x0.copy()
    cur_q = q0
    best = x0.copy()
    best_q = q0
    cand = np.empty_like(x0)
    trace = np.empty(n_iter)
    hits = 0
    accepted = 0
    kept_x = np.zeros((keep, x0.shape[0]))
    kept_q = np.full(keep, np.inf)
    _remember_nb(kept_x, kept_q, x0, q0, lo, hi, free, min_sep)
    for k in range(1, n_iter + 1):
        decay = math.exp(-c * k ** (1.0 / dim))
        temp = t_in * decay
        qn, h = _propose_nb(cur, lo, hi, free, gen_t0, decay, max_redraws, cand, kernel, q, R, seg, contacts, normals)
        hits += h
        if qn < np.inf:
            _remember_nb(kept_x, kept_q, cand, qn, lo, hi, free, min_sep)
            dq = (qn - cur_q) * energy_scale
            if dq <= 0.0 or np.random.random() < math.exp(-dq / temp):
                cur[:] = cand
                cur_q = qn
                accepted += 1
                if qn < best_q:
                    best[:] = cand
                    best_q = qn
        trace[k - 1] = best_q
    return best, best_q, trace, hits, accepted, kept_x, kept_q


@njit(cache=True)
def _propose_batch_nb(cur, lo, hi, free, gen_t0, decay, max_redraws, k):
    """:func:`_propose_nb` for every chain (row of cur): (candidates, Q, colliding draws)."""
    q, R, seg = np.empty(15), np.empty((3, 3)), np.empty((15, 2, 3))
    contacts, normals = np.empty((11, 3)), np.empty((11, 3))
    cand = np.empty_like(cur)
    qn = np.empty(cur.shape[0])
    hits = 0
    for i in range(cur.shape[0]):
        qn[i], h = _propose_nb(cur[i], lo, hi, free, gen_t0, decay, max_redraws, cand[i], k, q, R, seg, contacts, normals)
        hits += h
    return cand, qn, hits


# --- the packed solids' signed distance and eq. 2 (objects.py, quality.py) -----------------------


@njit(cache=True)
def solid_sdf_nb(s, px, py, pz):
    """Signed distance (m) and unit gradient of packed solid ``s`` (8,) at one point; mirrors ``sdf_and_gradient``."""
    vx = px - s[1]
    vy = py - s[2]
    vz = pz - s[3]
    kind = int(s[0])
    if kind == SPHERE:
        r = math.sqrt(vx * vx + vy * vy + vz * vz)
        if r > 1e-12:
            return r - s[4], vx / r, vy / r, vz / r
        return -s[4], 0.0, 0.0, 1.0
    if kind == CYLINDER:
        rho = math.sqrt(vx * vx + vy * vy)
        rx, ry = 1.0, 0.0
        if rho > 1e-12:
            rx, ry = vx / rho, vy / rho
        az = 1.0 if vz >= 0 else -1.0
        dr = rho - s[4]
        dz = abs(vz) - s[5]
        if dr > 0 or dz > 0:
            a = max(dr, 0.0)
            b = max(dz, 0.0)
            o = math.sqrt(a * a + b * b)
            return o, rx * a / o, ry * a / o, az * b / o
        if dr >= dz:
            return dr, rx, ry, 0.0
        return dz, 0.0, 0.0, az
    if kind == MESH:
        return field_sdf_nb(s, px, py, pz)
    qx = abs(vx) - s[4]
    qy = abs(vy) - s[5]
    qz = abs(vz) - s[6]
    sx = 1.0 if vx >= 0 else -1.0
    sy = 1.0 if vy >= 0 else -1.0
    sz = 1.0 if vz >= 0 else -1.0
    if qx > 0 or qy > 0 or qz > 0:
        ax, ay, az2 = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
        o = math.sqrt(ax * ax + ay * ay + az2 * az2)
        return o, sx * ax / o, sy * ay / o, sz * az2 / o
    if qx >= qy and qx >= qz:
        return qx, sx, 0.0, 0.0
    if qy >= qz:
        return qy, 0.0, sy, 0.0
    return qz, 0.0, 0.0, sz


@njit(cache=True)
def quality_nb(target, contacts, normals, alpha):
    """Q of one candidate: target a packed solid's row (objects.pack_solids: (8,), a mesh's wider),
    contacts and normals (C, 3)."""
    q = 0.0
    for i in range(contacts.shape[0]):
        d, gx, gy, gz = solid_sdf_nb(target, contacts[i, 0], contacts[i, 1], contacts[i, 2])
        dist = abs(d)
        if dist > 0:
            # o = -d·g, so ô = -sign(d)·g
            s = -1.0 if d > 0 else 1.0
            cos = s * (normals[i, 0] * gx + normals[i, 1] * gy + normals[i, 2] * gz)
            q += dist / alpha + 1.0 - cos
    return q
