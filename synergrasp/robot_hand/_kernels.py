"""The compiled (numba) kernels of the robot hand's model, one posture at a time.

Forward kinematics (model.py's finger model, placed in the world), eq. 4 clamped, the wrist's
roll-pitch-yaw matrix, and the hand's self-collision geometry (self_collision.py's docstring):
segment–segment distances between links, link vs palm box by a golden-section search along the
link's axis, each pair skipped while its bounding spheres are more than a cutoff apart (reporting
that lower bound). Their numpy twins, vectorised over postures, are ``model.forward_hand_frame``,
``rotations.rpy_to_matrix`` and self_collision.py; tests/synthesis/test_synthesis_kernels.py and
tests/database/test_retarget.py check that both agree. Used by synthesis (annealing, closing) and by
the database's kinematic retargeting alike. Every kernel's name ends in ``_nb``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
GOLDEN_STEPS = 16


@njit(cache=True)
def rpy_matrix_nb(r, p, y, out):
    """R = Rz(y) Ry(p) Rx(r) into ``out`` (3, 3); the compiled twin of ``rotations.rpy_to_matrix``."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    out[0, 0] = cy * cp
    out[0, 1] = cy * sp * sr - sy * cr
    out[0, 2] = cy * sp * cr + sy * sr
    out[1, 0] = sy * cp
    out[1, 1] = sy * sp * sr + cy * cr
    out[1, 2] = sy * sp * cr - cy * sr
    out[2, 0] = -sp
    out[2, 1] = cp * sr
    out[2, 2] = cp * cr


@njit(cache=True)
def posture_nb(mean, eig, a, lower, upper, out):
    """Eq. 4 clamped, for one amplitude vector a (K,) into out (15,)."""
    for j in range(mean.shape[0]):
        v = mean[j]
        for k in range(a.shape[0]):
            v += a[k] * eig[k, j]
        out[j] = min(max(v, lower[j]), upper[j])


@njit(cache=True)
def forward_nb(q, R, t, base_R, base_p, lengths, radius, palm_contact, seg, contacts, normals):
    """World link segments seg (15, 2, 3), contacts (11, 3) and normals (11, 3) of one candidate."""
    loc = np.empty(3)
    nrm = np.empty(3)
    for f in range(5):
        qa, mcp, pip = q[3 * f], q[3 * f + 1], q[3 * f + 2]
        ca, sa = math.cos(qa), math.sin(qa)
        px, py, pz = base_p[f, 0], base_p[f, 1], base_p[f, 2]
        for k in range(3):
            phi = mcp + k * pip
            c, s = math.cos(phi), math.sin(phi)
            for i in range(3):
                u = ca * base_R[f, i, 0] + sa * base_R[f, i, 1]
                v = base_R[f, i, 2]
                loc[i] = c * u + s * v
                nrm[i] = -s * u + c * v
            L = lengths[k]
            start = (px, py, pz)
            qx, qy, qz = px + L * loc[0], py + L * loc[1], pz + L * loc[2]
            # the distal capsule's axis stops a radius short of the fingertip (model.HandPose.segments)
            E = L - radius if k == 2 else L
            ex, ey, ez = px + E * loc[0], py + E * loc[1], pz + E * loc[2]
            link = 3 * f + k
            for i in range(3):
                seg[link, 0, i] = R[i, 0] * start[0] + R[i, 1] * start[1] + R[i, 2] * start[2] + t[i]
                seg[link, 1, i] = R[i, 0] * ex + R[i, 1] * ey + R[i, 2] * ez + t[i]
            if k != 1:
                ci = 2 * f + (0 if k == 0 else 1)
                mx = px + 0.5 * L * loc[0] + radius * nrm[0]
                my = py + 0.5 * L * loc[1] + radius * nrm[1]
                mz = pz + 0.5 * L * loc[2] + radius * nrm[2]
                for i in range(3):
                    contacts[ci, i] = R[i, 0] * mx + R[i, 1] * my + R[i, 2] * mz + t[i]
                    normals[ci, i] = R[i, 0] * nrm[0] + R[i, 1] * nrm[1] + R[i, 2] * nrm[2]
            px, py, pz = qx, qy, qz
    for i in range(3):
        contacts[10, i] = R[i, 0] * palm_contact[0] + R[i, 1] * palm_contact[1] + R[i, 2] * palm_contact[2] + t[i]
        normals[10, i] = R[i, 1]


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
def pair_clearance_nb(seg, i, j, radius, cutoff):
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
def palm_link_clearance_nb(seg, k, R, t, radius, palm_centre, palm_half, cutoff):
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
def checks_palm_nb(k):
    """Whether link k is checked against the palm (the thumb's links, the long fingers' medial and distal)."""
    return k < 3 or k % 3 != 0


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
        if checks_palm_nb(i) and palm_link_clearance_nb(seg, i, R, t, radius, palm_centre, palm_half, 0.0) < lim:
            return True
    return False
