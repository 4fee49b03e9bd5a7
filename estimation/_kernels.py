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
