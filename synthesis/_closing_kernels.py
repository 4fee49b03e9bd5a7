"""Compiled (numba) kernels of the closing (closing.py's docstring), one posture at a time.

The fingers flex in steps until a link touches (bisected to the contact) or stops at a joint limit;
every step's clearances are the collision kernels' (_kernels.py) and the hand's
(synergrasp/robot_hand/_kernels.py). The numpy path for any scene (meshes too) is closing.py's
``_close``; tests/synthesis/test_synthesis_kernels.py checks that both close alike. Every kernel's name ends
in ``_nb``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from synergrasp.robot_hand._kernels import forward_nb
from synergrasp.synthesis._kernels import link_other_clearance_nb, link_solid_clearance_nb, palm_clearances_nb, solid_sdf_nb

#: Points along a link's axis searched for the one nearest the object.
PROBES = 41


class Placement(NamedTuple):
    """What the closing kernels read of one hand placement (a NamedTuple, which numba reads field by field)."""

    R: np.ndarray             # (3, 3) the hand's orientation in the world
    t: np.ndarray             # (3,) its origin, m
    base_R: np.ndarray        # the fingers' base rotations and positions, hand frame (robot_hand/model.py's HandModel)
    base_p: np.ndarray
    lengths: np.ndarray       # link lengths, m
    radius: float             # link capsule radius, m
    palm_contact: np.ndarray  # (3,) the palm's contact point, hand frame
    palm_centre: np.ndarray   # (3,) palm box centre and half sizes, hand frame
    palm_half: np.ndarray
    palm_samples: np.ndarray  # (M, 3) points covering the palm's surface, hand frame
    target: np.ndarray        # (1, 8) the object, packed (objects.pack_solids)
    obstacles: np.ndarray     # (n, 8) its obstacles, packed
    seg: np.ndarray           # (15, 2, 3) scratch: the links' axes, world
    contacts: np.ndarray      # (11, 3) scratch: contact points, world
    normals: np.ndarray       # (11, 3) scratch: their normals


@njit(cache=True)
def clearances_nb(q, p, finger, out):
    """Rows of out (3, 15) at posture q (15,) of placement p (:class:`Placement`): each link against
    the target, the obstacles, everything else; returns the palm's.

    With ``finger`` ≥ 0 only that finger's links are computed (the others read +inf), and not the
    palm (+inf): a finger's step needs neither, and the palm's surface samples cost the most.
    """
    forward_nb(q, p.R, p.t, p.base_R, p.base_p, p.lengths, p.radius, p.palm_contact, p.seg, p.contacts, p.normals)
    for k in range(15):
        if finger >= 0 and k // 3 != finger:
            out[0, k] = out[1, k] = out[2, k] = np.inf
            continue
        out[0, k] = link_solid_clearance_nb(p.seg, k, p.radius, p.target)
        out[1, k] = link_solid_clearance_nb(p.seg, k, p.radius, p.obstacles)
        out[2, k] = link_other_clearance_nb(p.seg, k, p.R, p.t, p.radius, p.palm_centre, p.palm_half)
    if finger >= 0:
        return np.inf
    return palm_clearances_nb(p.R, p.t, p.palm_centre, p.palm_half, p.palm_samples, p.target)[0]


@njit(cache=True)
def _advance_nb(q, finger, j0, j1, goal0, goal1, step, tol, bisections, p, out):
    """closing.py's ``_advance`` compiled: joints j0 (and j1 ≥ 0) of ``finger`` towards goal0 (goal1)
    in placement p (:class:`Placement`). Returns (posture, touching mask (3,) over the finger's links,
    other-blocked mask (3,))."""
    first = 1 if (j0 % 3 == 2 and (j1 < 0 or j1 % 3 == 2)) else 0
    a0 = q[j0] + min(max(goal0 - q[j0], -step), step)
    a1 = q[j1] + min(max(goal1 - q[j1], -step), step) if j1 >= 0 else 0.0
    trial = q.copy()
    touch = np.zeros(3, np.bool_)
    other = np.zeros(3, np.bool_)

    def blocked(s, touch, other):
        trial[j0] = q[j0] + s * (a0 - q[j0])
        if j1 >= 0:
            trial[j1] = q[j1] + s * (a1 - q[j1])
        clearances_nb(trial, p, finger, out)
        hit = False
        for k in range(first, 3):
            link = 3 * finger + k
            touch[k] = out[0, link] <= 0.0 or out[1, link] <= 0.0
            other[k] = out[2, link] < -tol
            hit = hit or touch[k] or other[k]
        return hit

    if not blocked(1.0, touch, other):
        return trial.copy(), touch, other
    free, stop = 0.0, 1.0
    t_mid, o_mid = np.zeros(3, np.bool_), np.zeros(3, np.bool_)
    for _ in range(bisections):
        mid = 0.5 * (free + stop)
        if blocked(mid, t_mid, o_mid):
            stop = mid
            touch[:], other[:] = t_mid, o_mid
        else:
            free = mid
    res = q.copy()
    res[j0] = q[j0] + free * (a0 - q[j0])
    if j1 >= 0:
        res[j1] = q[j1] + free * (a1 - q[j1])
    return res, touch, other


@njit(cache=True)
def close_nb(q, upper, goal, p, out, step, max_steps, bisections, tol):
    """closing.py's ``_close`` compiled, in placement p (:class:`Placement`); goal NaN: no thumb opposition."""
    if not np.isnan(goal):
        for _ in range(max_steps):
            q, touch, other = _advance_nb(q, 0, 0, -1, goal, 0.0, step, tol, bisections, p, out)
            if touch.any() or other.any() or abs(q[0] - goal) < 1e-12:
                break
    n = len(q) // 3
    moving = np.full(n, 2)  # joints still driven: 2 = mcp and pip, 1 = pip alone, 0 = none
    for _ in range(max_steps):
        before = q.copy()
        for f in range(n):
            if moving[f] == 0:
                continue
            mcp, pip = 3 * f + 1, 3 * f + 2
            if moving[f] == 2:
                q, touch, _ = _advance_nb(q, f, mcp, pip, upper[mcp], upper[pip], step, tol, bisections, p, out)
            else:
                q, touch, _ = _advance_nb(q, f, pip, -1, upper[pip], 0.0, step, tol, bisections, p, out)
            if touch.any():
                # the object stops the proximal link's mcp, or the whole finger at a medial or distal link
                moving[f] = 1 if (touch[0] and not touch[1] and not touch[2] and moving[f] == 2) else 0
            elif q[pip] >= upper[pip] and (moving[f] == 1 or q[mcp] >= upper[mcp]):
                moving[f] = 0
            # blocked by another finger, the palm or the table: wait, that finger may move on
        same = True
        for i in range(len(q)):
            if q[i] != before[i]:
                same = False
        if same:
            break
    return q


@njit(cache=True)
def contact_points_nb(seg, links, palm_points, solid):
    """:func:`_contacts`' surface points and normals (n, 3) compiled: per link the probe along its
    axis nearest the packed solid, then the palm's sample nearest it (when palm_points is not empty)."""
    n = len(links) + (1 if len(palm_points) else 0)
    surface, normal = np.empty((n, 3)), np.empty((n, 3))
    for i in range(n):
        best, bx, by, bz = np.inf, 0.0, 0.0, 0.0
        count = PROBES if i < len(links) else len(palm_points)
        for j in range(count):
            if i < len(links):
                a, b, u = seg[links[i], 0], seg[links[i], 1], j / (PROBES - 1)
                px, py, pz = a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1]), a[2] + u * (b[2] - a[2])
            else:
                px, py, pz = palm_points[j, 0], palm_points[j, 1], palm_points[j, 2]
            d = solid_sdf_nb(solid, px, py, pz)[0]
            if d < best:
                best, bx, by, bz = d, px, py, pz
        d, gx, gy, gz = solid_sdf_nb(solid, bx, by, bz)
        surface[i, 0], surface[i, 1], surface[i, 2] = bx - d * gx, by - d * gy, bz - d * gz
        normal[i, 0], normal[i, 1], normal[i, 2] = gx, gy, gz
    return surface, normal
