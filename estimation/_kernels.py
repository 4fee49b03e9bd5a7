"""Compiled (numba) kernels of the estimation stage, beside their numpy paths."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def pose_markers_nb(states, ref, base, splay, lengths, dip_ratio, out):
    """:func:`~synergrasp.estimation.handmodel.pose_markers` into out (S, 21, 3) for states (S, ≥23)."""
    n_markers = out.shape[1]
    local = np.empty((n_markers, 3))
    e = np.empty((3, 3))
    for s in range(states.shape[0]):
        x = states[s]
        wx, wy, wz = x[3], x[4], x[5]
        th2 = wx * wx + wy * wy + wz * wz
        th = np.sqrt(th2)
        if th < 1e-8:
            a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
        else:
            a, b = np.sin(th) / th, (1.0 - np.cos(th)) / th2
        # Rodrigues: exp([w]×) = I + a [w]× + b [w]×²
        e[0, 0] = 1.0 - b * (wy * wy + wz * wz)
        e[0, 1] = -a * wz + b * wx * wy
        e[0, 2] = a * wy + b * wx * wz
        e[1, 0] = a * wz + b * wx * wy
        e[1, 1] = 1.0 - b * (wx * wx + wz * wz)
        e[1, 2] = -a * wx + b * wy * wz
        e[2, 0] = -a * wy + b * wx * wz
        e[2, 1] = a * wx + b * wy * wz
        e[2, 2] = 1.0 - b * (wx * wx + wy * wy)
        rot = ref @ e
        q = x[6:]
        local[0, :] = 0.0
        for f in range(5):
            if f == 0:  # thumb: CMC (flex, abd), MCP (flex, abd), IP flex
                ab0, ab1 = q[1], q[1] + q[3]
                ab2 = ab1
                fl0 = q[0]
                fl1 = q[0] + q[2]
                fl2 = fl1 + q[4]
                first = 1
            else:  # long finger: MCP flex, MCP abd, PIP flex; DIP follows PIP
                j = 5 + 3 * (f - 1)
                ab0 = ab1 = ab2 = q[j + 1]
                fl0 = q[j]
                fl1 = q[j] + q[j + 2]
                fl2 = fl1 + q[j + 2] * dip_ratio[f - 1]
                first = 1 + 4 * f
            px, py, pz = base[f, 0], base[f, 1], base[f, 2]
            local[first, 0], local[first, 1], local[first, 2] = px, py, pz
            for k in range(3):
                ab = ab0 if k == 0 else (ab1 if k == 1 else ab2)
                fl = fl0 if k == 0 else (fl1 if k == 1 else fl2)
                psi = splay[f] + ab
                cf = np.cos(fl)
                px += lengths[f, k] * np.cos(psi) * cf
                py += lengths[f, k] * np.sin(fl)
                pz += lengths[f, k] * np.sin(psi) * cf
                local[first + 1 + k, 0], local[first + 1 + k, 1], local[first + 1 + k, 2] = px, py, pz
        for m in range(n_markers):
            for i in range(3):
                out[s, m, i] = rot[i, 0] * local[m, 0] + rot[i, 1] * local[m, 1] + rot[i, 2] * local[m, 2] + x[i]


@numba.njit(cache=True)
def small_mahalanobis_nb(pred, cov, obs, obs_cov, out):
    """:func:`mahalanobis_cost` for d = 2 or 3 by adjugate inverses; out (2, N, M) ← (d², ln det)."""
    d = pred.shape[1]
    s = np.empty((3, 3))
    for n in range(obs.shape[0]):
        for m in range(pred.shape[0]):
            for i in range(d):
                for j in range(d):
                    s[i, j] = cov[m, i, j] + obs_cov[n, i, j]
            if d == 2:
                e0, e1 = obs[n, 0] - pred[m, 0], obs[n, 1] - pred[m, 1]
                det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
                q = (s[1, 1] * e0 * e0 - (s[0, 1] + s[1, 0]) * e0 * e1 + s[0, 0] * e1 * e1) / det
            else:
                e0, e1, e2 = obs[n, 0] - pred[m, 0], obs[n, 1] - pred[m, 1], obs[n, 2] - pred[m, 2]
                c00 = s[1, 1] * s[2, 2] - s[1, 2] * s[2, 1]
                c01 = s[1, 2] * s[2, 0] - s[1, 0] * s[2, 2]
                c02 = s[1, 0] * s[2, 1] - s[1, 1] * s[2, 0]
                det = s[0, 0] * c00 + s[0, 1] * c01 + s[0, 2] * c02
                c10 = s[0, 2] * s[2, 1] - s[0, 1] * s[2, 2]
                c11 = s[0, 0] * s[2, 2] - s[0, 2] * s[2, 0]
                c12 = s[0, 1] * s[2, 0] - s[0, 0] * s[2, 1]
                c20 = s[0, 1] * s[1, 2] - s[0, 2] * s[1, 1]
                c21 = s[0, 2] * s[1, 0] - s[0, 0] * s[1, 2]
                c22 = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
                # eᵀ S⁻¹ e with S⁻¹ = adj(S)/det, adj(S)[i, j] = c[j, i]
                q = (e0 * (c00 * e0 + c10 * e1 + c20 * e2) + e1 * (c01 * e0 + c11 * e1 + c21 * e2)
                     + e2 * (c02 * e0 + c12 * e1 + c22 * e2)) / det
            out[0, n, m] = q
            out[1, n, m] = np.log(det) if det > 0 else np.inf
