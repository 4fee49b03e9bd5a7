"""Compiled (numba) kernels of the robot stage, beside their callers: the arm's flange pose and
Jacobian (arm.py; its numpy twins ``forward_kinematics`` and ``jacobian``, tested equal), the
closed-loop kinematic inversion's loop (clik.py), and the hand's closing command, stepped every
control period (hand_control.py). Every kernel's name ends in ``_nb``.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numba import njit


class ClikGains(NamedTuple):
    """The CLIK law's gains and damping (clik.py's ClikSettings) and its null-space terms, by name."""

    kp: float                 # position gain, 1/s
    ko: float                 # orientation gain, 1/s
    lam0: float               # damping of the least-squares inverse
    lam_max: float            # its largest value, near singularities
    lam_sigma: float          # σ_min below which the damping grows
    k0: float                 # null-space gain towards the joints' mid range
    centre: np.ndarray        # (7,) the joints' mid range, rad
    inv_range2: np.ndarray    # (7,) 1 / range², 1/rad²


@numba.njit(cache=True, fastmath=False)
def fk_jacobian_nb(q, dh, pose, jac):
    """Numba kernel: flange pose (4, 4) and Jacobian (6, 7) written into ``pose`` and ``jac``.

    q: (7,) rad; dh: (4, 7) from :func:`dh_arrays`.
    """
    zs = np.empty((7, 3))
    ps = np.empty((7, 3))
    t = np.eye(4)
    step = np.zeros((4, 4))
    for i in range(7):
        zs[i, 0] = t[0, 2]
        zs[i, 1] = t[1, 2]
        zs[i, 2] = t[2, 2]
        ps[i, 0] = t[0, 3]
        ps[i, 1] = t[1, 3]
        ps[i, 2] = t[2, 3]
        th = q[i] + dh[3, i]
        ct, st = np.cos(th), np.sin(th)
        ca, sa = np.cos(dh[0, i]), np.sin(dh[0, i])
        step[0, 0] = ct
        step[0, 1] = -st * ca
        step[0, 2] = st * sa
        step[0, 3] = dh[1, i] * ct
        step[1, 0] = st
        step[1, 1] = ct * ca
        step[1, 2] = -ct * sa
        step[1, 3] = dh[1, i] * st
        step[2, 0] = 0.0
        step[2, 1] = sa
        step[2, 2] = ca
        step[2, 3] = dh[2, i]
        step[3, 3] = 1.0
        t = t @ step
    pose[:, :] = t
    for i in range(7):
        rx = t[0, 3] - ps[i, 0]
        ry = t[1, 3] - ps[i, 1]
        rz = t[2, 3] - ps[i, 2]
        jac[0, i] = zs[i, 1] * rz - zs[i, 2] * ry
        jac[1, i] = zs[i, 2] * rx - zs[i, 0] * rz
        jac[2, i] = zs[i, 0] * ry - zs[i, 1] * rx
        jac[3, i] = zs[i, 0]
        jac[4, i] = zs[i, 1]
        jac[5, i] = zs[i, 2]


@numba.njit(cache=True)
def _quat_from_matrix_nb(r):
    """Unit quaternion (x, y, z, w), w ≥ 0, of a rotation matrix (Shepperd's method)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    q = np.empty(4)
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q[3] = 0.25 * s
        q[0] = (r[2, 1] - r[1, 2]) / s
        q[1] = (r[0, 2] - r[2, 0]) / s
        q[2] = (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q[3] = (r[2, 1] - r[1, 2]) / s
        q[0] = 0.25 * s
        q[1] = (r[0, 1] + r[1, 0]) / s
        q[2] = (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q[3] = (r[0, 2] - r[2, 0]) / s
        q[0] = (r[0, 1] + r[1, 0]) / s
        q[1] = 0.25 * s
        q[2] = (r[1, 2] + r[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q[3] = (r[1, 0] - r[0, 1]) / s
        q[0] = (r[0, 2] + r[2, 0]) / s
        q[1] = (r[1, 2] + r[2, 1]) / s
        q[2] = 0.25 * s
    if q[3] < 0.0:
        q = -q
    return q


@numba.njit(cache=True)
def _clik_step_nb(q, pd, qd_quat, vd, wd, g, dh, tool, pose, jac, err, dq):
    """One CLIK step at configuration q with gains g (:class:`ClikGains`): writes dq (7,), err (6,);
    returns (σ_min, |e_p|, angle e_O)."""
    fk_jacobian_nb(q, dh, pose, jac)
    rf = pose[:3, :3]
    lever = np.empty(3)
    rt = np.empty((3, 3))
    for r in range(3):
        lever[r] = rf[r, 0] * tool[0, 3] + rf[r, 1] * tool[1, 3] + rf[r, 2] * tool[2, 3]
        for c in range(3):
            rt[r, c] = rf[r, 0] * tool[0, c] + rf[r, 1] * tool[1, c] + rf[r, 2] * tool[2, c]
    p = pose[:3, 3] + lever
    # tool Jacobian: v_tool = v_flange + ω × lever
    jt = jac.copy()
    for i in range(7):
        w0, w1, w2 = jac[3, i], jac[4, i], jac[5, i]
        jt[0, i] += w1 * lever[2] - w2 * lever[1]
        jt[1, i] += w2 * lever[0] - w0 * lever[2]
        jt[2, i] += w0 * lever[1] - w1 * lever[0]
    qe = _quat_from_matrix_nb(rt)
    if qe[0] * qd_quat[0] + qe[1] * qd_quat[1] + qe[2] * qd_quat[2] + qe[3] * qd_quat[3] < 0.0:
        qe = -qe
    ex, ey, ez, eta = qe[0], qe[1], qe[2], qe[3]
    dx, dy, dz, etd = qd_quat[0], qd_quat[1], qd_quat[2], qd_quat[3]
    eo0 = eta * dx - etd * ex - (dy * ez - dz * ey)
    eo1 = eta * dy - etd * ey - (dz * ex - dx * ez)
    eo2 = eta * dz - etd * ez - (dx * ey - dy * ex)
    for k in range(3):
        err[k] = pd[k] - p[k]
    err[3], err[4], err[5] = eo0, eo1, eo2
    jjt = jt @ jt.T
    eig = np.linalg.eigvalsh(jjt)
    sigma = np.sqrt(max(eig[0], 0.0))
    lam = g.lam0
    if sigma < g.lam_sigma:
        ratio = sigma / g.lam_sigma
        lam = np.sqrt(g.lam0 * g.lam0 + (1.0 - ratio * ratio) * g.lam_max * g.lam_max)
    a = jjt + lam * lam * np.eye(6)
    rhs = np.empty(6)
    for k in range(3):
        rhs[k] = vd[k] + g.kp * err[k]
        rhs[k + 3] = wd[k] + g.ko * err[k + 3]
    dq_task = jt.T @ np.linalg.solve(a, rhs)
    dq0 = -g.k0 * (q - g.centre) * g.inv_range2 / 7.0
    dq_null = dq0 - jt.T @ np.linalg.solve(a, jt @ dq0)
    for i in range(7):
        dq[i] = dq_task[i] + dq_null[i]
    ep = np.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
    s_half = np.sqrt(eo0 * eo0 + eo1 * eo1 + eo2 * eo2)
    angle = 2.0 * np.arcsin(min(s_half, 1.0))
    return sigma, ep, angle


@numba.njit(cache=True)
def clik_loop_nb(q0, pos, quat, vel, omega, dt, dh, tool, g, settle_max, tol_p, tol_o):
    """Run CLIK along the path with gains g (:class:`ClikGains`), then settle at its last pose; returns
    q, dq, σ, |e_p|, e_O angle (M rows)."""
    n = pos.shape[0]
    m = n + settle_max
    q_out = np.empty((m, 7))
    dq_out = np.empty((m, 7))
    sig = np.empty(m)
    ep = np.empty(m)
    eo = np.empty(m)
    pose = np.empty((4, 4))
    jac = np.empty((6, 7))
    err = np.empty(6)
    dq = np.empty(7)
    zero = np.zeros(3)
    q = q0.copy()
    k = 0
    while k < m:
        j = min(k, n - 1)
        vd = vel[j] if k < n else zero
        wd = omega[j] if k < n else zero
        s, a, b = _clik_step_nb(q, pos[j], quat[j], vd, wd, g, dh, tool, pose, jac, err, dq)
        q_out[k] = q
        sig[k], ep[k], eo[k] = s, a, b
        if k >= n - 1 and a <= tol_p and b <= tol_o:
            dq_out[k] = 0.0
            k += 1
            break
        dq_out[k] = dq
        q = q + dt * dq
        k += 1
    return q_out[:k], dq_out[:k], sig[:k], ep[:k], eo[:k]


@njit(cache=True)
def closing_command_nb(dt, q, force, tau, pressing, contact_posture, q_ref, q_ref_out, dq_ref_out, flex, lower, upper, start,
               rate, preshape, t_preshape, closing_speed, grip, release_fraction, touch_force, max_lead,
               closing_duration, all_touched):
    """Steps of :meth:`ClosingCommand.advance`, compiled (the control loop calls it every
    millisecond): updates tau, pressing, contact_posture and q_ref (15,) in place, writes each step's
    q_ref and dq_ref into the rows of q_ref_out / dq_ref_out (steps, 15) and returns all_touched.
    force (15,) N per joint (:meth:`ClosingCommand.joint_forces`). Its arguments stay positional:
    Python calls it every control period, and numba's typing of a NamedTuple of them at each call
    took 9.3 µs per call against 5.9 µs (measured on this machine, 20,000 calls)."""
    n = q.shape[0]
    for step in range(q_ref_out.shape[0]):
        done_all = True
        for f in range(n // 3):
            finger_done = True
            for j in range(3 * f, 3 * f + 3):
                if flex[j] and force[j] > 0 and not np.isfinite(contact_posture[j]):
                    contact_posture[j] = q[j]
                threshold = release_fraction * grip if pressing[j] else grip
                pressing[j] = flex[j] and force[j] >= threshold
                finger_done = finger_done and (force[j] >= touch_force or q_ref[j] >= upper[j]
                                               or q_ref[j] - q[j] >= max_lead[j] or not flex[j])
            done_all = done_all and finger_done
        all_touched = all_touched or done_all or tau.max() > t_preshape + closing_duration / 2
        for j in range(n):
            at_limit = q_ref[j] >= upper[j]
            stalled = q_ref[j] - q[j] >= max_lead[j]
            waiting = force[j] >= touch_force and not all_touched
            advancing = flex[j] and not pressing[j] and not at_limit and not stalled and not waiting
            if advancing:
                tau[j] = tau[j] + dt
            if flex[j]:
                before = min(tau[j], t_preshape)
                beyond = max(tau[j] - t_preshape, 0.0) * closing_speed
                value = start[j] + rate[j] * before + beyond
            else:
                value = preshape[j]
            q_ref[j] = min(max(value, lower[j]), upper[j])
            speed = rate[j] if tau[j] <= t_preshape else closing_speed
            q_ref_out[step, j] = q_ref[j]
            dq_ref_out[step, j] = speed if advancing and q_ref[j] < upper[j] else 0.0
    return all_touched
