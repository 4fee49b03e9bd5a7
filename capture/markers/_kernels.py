"""Compiled (numba) kernels of the marker detector: the per-pixel and per-blob loops that
vectorised numpy would run several times slower (:mod:`synergrasp.capture.markers.blobs` calls them).
Every kernel's name ends in ``_nb``."""

from __future__ import annotations

import numba
import numpy as np

from synergrasp.capture.color_model import SAT_STEP

@numba.njit(cache=True, nogil=True)
def moment_nb(lab, k, px, py, prob, sat):
    """(7, k): area, cx, cy, length, aspect, fill, colour of :func:`_moments`, in one pass over the
    pixels and one over the blobs."""
    acc = np.zeros((10, k))
    for i in range(len(lab)):
        j = lab[i]
        x, y, p = float(px[i]), float(py[i]), prob[i]
        w = p * (sat[i] / 255.0)
        acc[0, j] += 1.0
        acc[1, j] += w
        acc[2, j] += w * x
        acc[3, j] += w * y
        acc[4, j] += x
        acc[5, j] += y
        acc[6, j] += x * x
        acc[7, j] += y * y
        acc[8, j] += x * y
        acc[9, j] += p
    out = np.empty((7, k))
    for j in range(k):
        area = acc[0, j]
        n = max(area, 1.0)
        sw = acc[1, j] if acc[1, j] > 0 else 1e-12
        mx, my = acc[4, j] / n, acc[5, j] / n
        cxx = acc[6, j] / n - mx * mx + 1.0 / 12.0
        cyy = acc[7, j] / n - my * my + 1.0 / 12.0
        cxy = acc[8, j] / n - mx * my
        half_tr = 0.5 * (cxx + cyy)
        disc = np.sqrt(max(half_tr * half_tr - (cxx * cyy - cxy * cxy), 0.0))
        lam1, lam2 = half_tr + disc, max(half_tr - disc, 1e-6)
        out[0, j] = area
        out[1, j] = acc[2, j] / sw
        out[2, j] = acc[3, j] / sw
        out[3, j] = 4.0 * np.sqrt(lam1)
        out[4, j] = np.sqrt(lam1 / lam2)
        out[5, j] = area / (4.0 * np.pi * np.sqrt(lam1 * lam2))
        out[6, j] = acc[9, j] / n
    return out


@numba.njit(cache=True, nogil=True)
def classify_nb(hsv, lut, lo, hi, level, mask, pmap):
    h, w = hsv.shape[0], hsv.shape[1]
    x0, y0, x1, y1 = w, h, -1, -1
    for y in range(h):
        for x in range(w):
            hue, sat, val = hsv[y, x, 0], hsv[y, x, 1], hsv[y, x, 2]
            if lo[0] <= hue <= hi[0] and lo[1] <= sat <= hi[1] and lo[2] <= val <= hi[2]:
                p = lut[hue, sat // SAT_STEP]
                pmap[y, x] = p
                if p >= level:
                    mask[y, x] = 1
                    x0, x1, y0, y1 = min(x0, x), max(x1, x), min(y0, y), y
    return x0, y0, x1, y1


@numba.njit(cache=True, nogil=True)
def gather_nb(labels, pmap, hsv, depth, has_depth, offset):
    """The pixels of labelled blobs in row-major order: x, y (int32), blob index (label − 1 +
    offset), hue, saturation (uint8), colour probability (0–1) and depth (float32, NaN without)."""
    h, w = labels.shape
    n = 0
    for y in range(h):
        for x in range(w):
            if labels[y, x] > 0:
                n += 1
    px, py = np.empty(n, np.int32), np.empty(n, np.int32)
    lab = np.empty(n, np.intp)
    hue, sat = np.empty(n, np.uint8), np.empty(n, np.uint8)
    prob, d = np.empty(n), np.empty(n, np.float32)
    i = 0
    for y in range(h):
        for x in range(w):
            label = labels[y, x]
            if label > 0:
                px[i], py[i], lab[i] = x, y, label - 1 + offset
                hue[i], sat[i] = hsv[y, x, 0], hsv[y, x, 1]
                prob[i] = pmap[y, x] / 255.0
                d[i] = depth[y, x] if has_depth else np.nan
                i += 1
    return px, py, lab, hue, sat, prob, d


@numba.njit(cache=True, nogil=True)
def weak_box_sums_nb(pmap, boxes, strong):
    """Per box (x, y, w, h) grown by 2 px: the sum and the number of probabilities below ``strong``
    (direct sums over the small boxes, cheaper than two integral images of the whole mosaic)."""
    h, w = pmap.shape
    k = boxes.shape[0]
    total, count = np.zeros(k), np.zeros(k)
    for i in range(k):
        for y in range(max(boxes[i, 1] - 2, 0), min(boxes[i, 1] + boxes[i, 3] + 2, h)):
            for x in range(max(boxes[i, 0] - 2, 0), min(boxes[i, 0] + boxes[i, 2] + 2, w)):
                p = pmap[y, x]
                if p < strong:
                    total[i] += p
                    count[i] += 1.0
    return total, count


@numba.njit(cache=True, nogil=True)
def surface_depth_nb(group, values, k, lo, hi, band):
    out = np.full(k, np.nan)
    counts = np.zeros(k + 1, np.intp)
    for i in range(len(values)):
        v = values[i]
        if lo <= v <= hi:  # False for NaN
            counts[group[i] + 1] += 1
    start = np.cumsum(counts)
    fill = start[:-1].copy()
    vals = np.empty(start[-1])
    for i in range(len(values)):
        v = values[i]
        if lo <= v <= hi:
            vals[fill[group[i]]] = v
            fill[group[i]] += 1
    for j in range(k):
        a, b = start[j], start[j + 1]
        if b == a:
            continue
        g = np.sort(vals[a:b])
        near = g[int((b - a - 1) * 0.1)] + band
        end = np.searchsorted(g, near, side="right")
        q = end // 4
        out[j] = g[q:end - q].mean()
    return out


@numba.njit(cache=True, nogil=True)
def occluded_nb(depth, u, v, radius, z, band, lo, hi, directions):
    h, w = depth.shape
    out = np.zeros(len(u))
    for i in range(len(u)):
        if not np.isfinite(z[i]):
            continue
        valid = front = 0
        for k in range(directions.shape[0]):
            su = min(max(np.rint(u[i] + radius[i] * directions[k, 0]), 0), w - 1)
            sv = min(max(np.rint(v[i] + radius[i] * directions[k, 1]), 0), h - 1)
            d = depth[int(sv), int(su)]
            if lo <= d <= hi:
                valid += 1
                if d < z[i] - band:
                    front += 1
        out[i] = front / max(valid, 1)
    return out


@numba.njit(cache=True, nogil=True)
def suppress_nb(uv, score, radius):
    order = np.argsort(-score, kind="mergesort")  # best first, ties in input order
    n = len(order)
    keep = np.ones(n, np.bool_)
    r2 = radius * radius
    for a in range(n):
        i = order[a]
        if not keep[i]:
            continue
        for b in range(a + 1, n):
            j = order[b]
            if keep[j] and (uv[i, 0] - uv[j, 0]) ** 2 + (uv[i, 1] - uv[j, 1]) ** 2 < r2:
                keep[j] = False
    return np.flatnonzero(keep)
