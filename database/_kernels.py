"""Compiled kernels of the kinematic retargeting (retarget.py): one posture's bounded Levenberg–Marquardt solve.

The cost is the sum of squared residuals, all in metres except the regularisation (rad):

- ``w_tip[f] · (tip_f(q) − tip_target[f])`` for the five fingertips (the hand frame, m);
- ``w_pair[j] · ((tip_j(q) − tip_thumb(q)) − pair_target[j])`` for the four thumb→finger vectors;
- ``√reg · (q − q_ref)`` (keeps the solve near the warm start where the targets leave joints free);
- ``√w_col · (margin − clearance)`` for every finger–finger link pair and finger–palm link whose
  clearance (surface to surface) is below ``margin``: the self-collision penalty.

Fingertip Jacobians are analytic (synergrasp/robot_hand/model.py's finger model: link k along cos φ_k u + sin φ_k v with
φ_k = mcp + k·pip, u turned by the abduction); the few active collision terms are differentiated
numerically. Steps are projected onto the joint limits.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from synergrasp.robot_hand._kernels import forward_nb, pair_clearance_nb, palm_link_clearance_nb, segment_distance_nb

#: Residual rows: 15 fingertip, 12 thumb→finger, 15 regularisation, then up to 90 link pairs + 11 palm links.
N_FIXED = 42
N_ROWS = N_FIXED + 101  # the collision rows: len(ROW_LINKS)
FD_STEP = 1e-6


class RobotHand(NamedTuple):
    """The robot hand's arrays the solve reads (synergrasp/robot_hand/model.py's HandModel), hand frame, m and rad."""

    lower: np.ndarray         # (15,) joint limits
    upper: np.ndarray
    base_R: np.ndarray        # (5, 3, 3) finger base frames
    base_p: np.ndarray        # (5, 3) finger base origins
    lengths: np.ndarray       # (3,) link lengths
    radius: float             # link capsule radius
    palm_contact: np.ndarray  # (3,)
    palm_centre: np.ndarray   # (3,) palm box centre and half sizes
    palm_half: np.ndarray


class Cost(NamedTuple):
    """The cost's weights (module docstring) and the solve's stopping rule (retarget.py's RetargetSettings)."""

    w_tip: np.ndarray         # (5,) fingertip weights
    reg: float                # regularisation towards the warm start
    w_col: float              # self-collision penalty weight
    margin: float             # clearance below which the penalty acts, m
    max_iter: int             # Levenberg–Marquardt iterations at most
    tol: float                # rad: an accepted step moving no joint more than this ends the solve


@njit(cache=True)
def tips_nb(q, base_R, base_p, lengths, tips, jac):
    """Fingertips tips (5, 3) of posture q (15,) in the hand frame and d tip_f / d(abd, mcp, pip)_f in jac (5, 3, 3)."""
    for f in range(5):
        qa, mcp, pip = q[3 * f], q[3 * f + 1], q[3 * f + 2]
        ca, sa = math.cos(qa), math.sin(qa)
        for i in range(3):
            tips[f, i] = base_p[f, i]
            jac[f, i, 0] = 0.0
            jac[f, i, 1] = 0.0
            jac[f, i, 2] = 0.0
        for k in range(3):
            phi = mcp + k * pip
            c, s = math.cos(phi), math.sin(phi)
            L = lengths[k]
            for i in range(3):
                u = ca * base_R[f, i, 0] + sa * base_R[f, i, 1]
                du = -sa * base_R[f, i, 0] + ca * base_R[f, i, 1]
                v = base_R[f, i, 2]
                tips[f, i] += L * (c * u + s * v)
                n = -s * u + c * v
                jac[f, i, 0] += L * c * du
                jac[f, i, 1] += L * n
                jac[f, i, 2] += L * k * n


def _row_links() -> np.ndarray:
    """(101, 2) the links of each clearance row: a pair (i, j) of different fingers, or (k, -1) for link k against the palm."""
    rows = [(i, j) for i in range(15) for j in range(3 * (i // 3 + 1), 15)]
    rows += [(k, -1) for k in range(15) if k < 3 or k % 3 != 0]
    return np.array(rows, dtype=np.int64)


#: Clearance row → its links (compile-time constants of the kernels).
ROW_LINKS = _row_links()
N_CLEAR = len(ROW_LINKS)
EYE = np.eye(3)
ORIGIN = np.zeros(3)


@njit(cache=True)
def _row_clearance_nb(seg, m, radius, palm_centre, palm_half, cutoff):
    """Clearance (m) of row m at link segments seg (15, 2, 3), hand frame; a lower bound above ``cutoff``."""
    i, j = ROW_LINKS[m, 0], ROW_LINKS[m, 1]
    if j >= 0:
        return pair_clearance_nb(seg, i, j, radius, cutoff)
    return palm_link_clearance_nb(seg, i, EYE, ORIGIN, radius, palm_centre, palm_half, cutoff)


@njit(cache=True)
def _clearances_nb(q, base_R, base_p, lengths, radius, palm_contact, palm_centre, palm_half, cutoff, out):
    """Clearances (m) of the 90 link pairs of different fingers, then the 11 palm links, into out (101,); rows above
    ``cutoff`` may hold a lower bound."""
    seg = np.empty((15, 2, 3))
    contacts = np.empty((11, 3))
    normals = np.empty((11, 3))
    forward_nb(q, EYE, ORIGIN, base_R, base_p, lengths, radius, palm_contact, seg, contacts, normals)
    for m in range(N_CLEAR):
        out[m] = _row_clearance_nb(seg, m, radius, palm_centre, palm_half, cutoff)


@njit(cache=True)
def _residuals_nb(q, q_ref, tip_target, pair_target, w_pair, c, hand, work, r, J, active, with_jacobian):
    """Cost r·r; residuals r (N_ROWS,) with inactive collision rows 0; with_jacobian, J (N_ROWS, 15) and the active
    collision rows in ``active`` (their count returned second). c: :class:`Cost`; hand: :class:`RobotHand`."""
    w_tip, reg, w_col, margin = c.w_tip, c.reg, c.w_col, c.margin
    base_R, base_p, lengths, radius = hand.base_R, hand.base_p, hand.lengths, hand.radius
    palm_contact, palm_centre, palm_half = hand.palm_contact, hand.palm_centre, hand.palm_half
    seg, contacts, normals, probe, tips, tjac, mid, half, here = work
    tips_nb(q, base_R, base_p, lengths, tips, tjac)
    for f in range(5):
        for i in range(3):
            r[3 * f + i] = w_tip[f] * (tips[f, i] - tip_target[f, i])
    for j in range(1, 5):
        row = 15 + 3 * (j - 1)
        for i in range(3):
            r[row + i] = w_pair[j - 1] * (tips[j, i] - tips[0, i] - pair_target[j - 1, i])
    sr = math.sqrt(reg)
    for k in range(15):
        r[27 + k] = sr * (q[k] - q_ref[k])
    sc = math.sqrt(w_col)
    forward_nb(q, EYE, ORIGIN, base_R, base_p, lengths, radius, palm_contact, seg, contacts, normals)
    # each link's midpoint and half length: pairs whose bounding spheres are apart skip the exact distance
    for k in range(15):
        for d in range(3):
            mid[k, d] = 0.5 * (seg[k, 0, d] + seg[k, 1, d])
        half[k] = 0.5 * lengths[k % 3]
    n_active = 0
    for m in range(N_CLEAR):
        i, j = ROW_LINKS[m, 0], ROW_LINKS[m, 1]
        if j >= 0:
            d2 = (mid[i, 0] - mid[j, 0]) ** 2 + (mid[i, 1] - mid[j, 1]) ** 2 + (mid[i, 2] - mid[j, 2]) ** 2
            reach = half[i] + half[j] + 2 * radius + 2 * margin
            c = 2 * margin if d2 >= reach * reach else segment_distance_nb(seg, i, j) - 2 * radius
        else:
            c = palm_link_clearance_nb(seg, i, EYE, ORIGIN, radius, palm_centre, palm_half, 2 * margin)
        r[N_FIXED + m] = sc * (margin - c) if c < margin else 0.0
        # rows within a margin beyond the wall are linearised too: a solve resting on the wall slides along it
        # instead of stepping through it (a hinge has no gradient where it is exactly 0)
        if c < 2 * margin:
            active[n_active] = m
            n_active += 1
    if with_jacobian:
        J[:, :] = 0.0
        for f in range(5):
            for i in range(3):
                for a in range(3):
                    J[3 * f + i, 3 * f + a] = w_tip[f] * tjac[f, i, a]
        for j in range(1, 5):
            row = 15 + 3 * (j - 1)
            for i in range(3):
                for a in range(3):
                    J[row + i, 3 * j + a] = w_pair[j - 1] * tjac[j, i, a]
                    J[row + i, a] = -w_pair[j - 1] * tjac[0, i, a]
        for k in range(15):
            J[27 + k, k] = sr
        if n_active:
            for n in range(n_active):
                here[n] = _row_clearance_nb(seg, active[n], radius, palm_centre, palm_half, np.inf)
            # numerical derivatives of the active rows only, one joint at a time (a row moves with its links' fingers)
            for k in range(15):
                probe[k] = q[k]
            for k in range(15):
                f = k // 3
                hit = False
                for n in range(n_active):
                    i, j = ROW_LINKS[active[n], 0], ROW_LINKS[active[n], 1]
                    if i // 3 == f or (j >= 0 and j // 3 == f):
                        hit = True
                        break
                if not hit:
                    continue
                probe[k] = q[k] + FD_STEP
                forward_nb(probe, EYE, ORIGIN, base_R, base_p, lengths, radius, palm_contact, seg, contacts, normals)
                probe[k] = q[k]
                for n in range(n_active):
                    m = active[n]
                    i, j = ROW_LINKS[m, 0], ROW_LINKS[m, 1]
                    if i // 3 == f or (j >= 0 and j // 3 == f):
                        moved = _row_clearance_nb(seg, m, radius, palm_centre, palm_half, np.inf)
                        J[N_FIXED + m, k] = -sc * (moved - here[n]) / FD_STEP
    return r @ r, n_active


@njit(cache=True)
def _normal_equations_nb(J, r, active, n_active, H, g):
    """H = JᵀJ, g = Jᵀr over the fixed rows and the active collision rows only."""
    H[:, :] = 0.0
    g[:] = 0.0
    n_rows = N_FIXED + n_active
    for idx in range(n_rows):
        row = idx if idx < N_FIXED else N_FIXED + active[idx - N_FIXED]
        for a in range(15):
            ja = J[row, a]
            if ja == 0.0:
                continue
            g[a] += ja * r[row]
            for b in range(a, 15):
                H[a, b] += ja * J[row, b]
    for a in range(15):
        for b in range(a):
            H[a, b] = H[b, a]


@njit(cache=True)
def _cholesky_solve_nb(A, b, x):
    """x = A⁻¹ b for a symmetric positive definite A (15, 15) (A is overwritten by its factor)."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        A[j, j] = math.sqrt(max(s, 1e-300))
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / A[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= A[i, k] * x[k]
        x[i] = s / A[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= A[k, i] * x[k]
        x[i] = s / A[i, i]


@njit(cache=True)
def _solve_nb(q0, q_ref, tip_target, pair_target, w_pair, c, hand, out):
    """Retarget one posture: LM from q0 (15,) within the hand's joint limits, for the :class:`Cost` c and
    :class:`RobotHand` hand; the solution into out (15,). Returns the final cost.

    Stops when an accepted step moves no joint more than ``tol`` (rad) and lowers the cost by < 1e-4 of it, or no
    damping finds a lower cost.
    """
    work = (np.empty((15, 2, 3)), np.empty((11, 3)), np.empty((11, 3)), np.empty(15), np.empty((5, 3)), np.empty((5, 3, 3)),
            np.empty((15, 3)), np.empty(15), np.empty(N_CLEAR))
    r = np.empty(N_ROWS)
    rn = np.empty(N_ROWS)
    J = np.empty((N_ROWS, 15))
    active = np.empty(N_CLEAR, dtype=np.int64)
    scratch = np.empty(N_CLEAR, dtype=np.int64)
    H = np.empty((15, 15))
    A = np.empty((15, 15))
    g = np.empty(15)
    gm = np.empty(15)
    held = np.empty(15, dtype=np.bool_)
    dq = np.empty(15)
    lower, upper, max_iter, tol = hand.lower, hand.upper, c.max_iter, c.tol
    q = np.minimum(np.maximum(q0, lower), upper)
    qn = np.empty(15)
    cost, n_active = _residuals_nb(q, q_ref, tip_target, pair_target, w_pair, c, hand, work, r, J, active, True)
    mu = 1e-3
    for _ in range(max_iter):
        _normal_equations_nb(J, r, active, n_active, H, g)
        improved = False
        cn = cost
        for _ in range(10):
            # joints held at a limit by the gradient leave the step (projected Newton's active set)
            for a in range(15):
                held[a] = (q[a] <= lower[a] and g[a] > 0.0) or (q[a] >= upper[a] and g[a] < 0.0)
                gm[a] = 0.0 if held[a] else g[a]
            for a in range(15):
                for b in range(15):
                    A[a, b] = 0.0 if held[a] or held[b] else H[a, b]
                A[a, a] = 1.0 if held[a] else H[a, a] * (1.0 + mu) + 1e-12
            _cholesky_solve_nb(A, gm, dq)
            for a in range(15):
                qn[a] = min(max(q[a] - dq[a], lower[a]), upper[a])
            cn, _ = _residuals_nb(qn, q_ref, tip_target, pair_target, w_pair, c, hand, work, rn, J, scratch, False)
            if cn < cost:
                improved = True
                break
            mu *= 4.0
        if not improved:
            break
        step = 0.0
        for a in range(15):
            step = max(step, abs(qn[a] - q[a]))
        q[:] = qn
        mu = max(mu / 3.0, 1e-9)
        done = (step < tol and cost - cn < 1e-4 * cost) or cost - cn < 1e-9 * cost
        cost, n_active = _residuals_nb(q, q_ref, tip_target, pair_target, w_pair, c, hand, work, r, J, active, True)
        if done:
            break
    out[:] = q
    return cost


@njit(cache=True)
def solve_many_nb(q_start, chain, tip_target, pair_target, w_pair, c, hand, out, costs):
    """Retarget N postures (tip_target (N, 5, 3), pair_target (N, 4, 3), w_pair (N, 4)) into out (N, 15), for the
    :class:`Cost` c and :class:`RobotHand` hand.

    ``chain``: each posture warm-starts from (and is regularised towards) the previous solution (a
    trajectory); otherwise every posture starts from its own row of q_start (N, 15).
    """
    q = np.empty(15)
    for n in range(tip_target.shape[0]):
        start = out[n - 1] if chain and n > 0 else q_start[n]
        costs[n] = _solve_nb(start, start, tip_target[n], pair_target[n], w_pair[n], c, hand, q)
        out[n] = q
