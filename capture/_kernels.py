"""Compiled (numba) kernels of the capture stage, beside their callers: depth in millimetres to metres
(encodings.py) and the depth splat of a registration (registration.py). The marker detector's
kernels are in markers/_kernels.py. Every kernel's name ends in ``_nb``.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def millimetres_to_metres_nb(mm):
    """(H, W) uint16 mm → float32 m, NaN for 0, in one pass (three numpy passes cost 3×).
    IEEE division is correctly rounded: each depth is the float32 nearest to mm / 1000."""
    out = np.empty(mm.shape, np.float32)
    nan = np.float32(np.nan)
    k = np.float32(1000.0)
    for i in range(mm.shape[0]):
        for j in range(mm.shape[1]):
            v = mm[i, j]
            out[i, j] = nan if v == 0 else np.float32(v) / k
    return out


@numba.njit(cache=True, nogil=True)
def splat_nb(depth, fx, fy, cx, cy, R, t, gx, gy, gcx, gcy, out):
    h, w = depth.shape
    hc, wc = out.shape
    for v in range(h):
        for u in range(w):
            z = depth[v, u]
            if not (z > 0):            # NaN or no return
                continue
            lo_u, lo_v, hi_u, hi_v = 1e9, 1e9, -1e9, -1e9
            zc = 0.0
            ok = True
            for du in (-0.5, 0.5):     # the pixel's corners
                for dv in (-0.5, 0.5):
                    x, y = (u + du - cx) / fx * z, (v + dv - cy) / fy * z
                    px = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
                    py = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
                    pz = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
                    if pz <= 0:
                        ok = False
                        continue
                    uc, vc = gx * px / pz + gcx, gy * py / pz + gcy
                    lo_u, hi_u = min(lo_u, uc), max(hi_u, uc)
                    lo_v, hi_v = min(lo_v, vc), max(hi_v, vc)
                    zc += 0.25 * pz
            if not ok:
                continue
            # the colour pixels whose centres lie in the footprint [lo, hi) (pixel centres at integers)
            u0, u1 = max(int(np.ceil(lo_u)), 0), min(int(np.ceil(hi_u)) - 1, wc - 1)
            v0, v1 = max(int(np.ceil(lo_v)), 0), min(int(np.ceil(hi_v)) - 1, hc - 1)
            zc32 = np.float32(zc)
            for iv in range(v0, v1 + 1):
                for iu in range(u0, u1 + 1):
                    if zc32 < out[iv, iu]:
                        out[iv, iu] = zc32
