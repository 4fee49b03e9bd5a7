"""Pairing colour and depth images by nearest timestamp, within half a frame period."""

from __future__ import annotations

import numpy as np

DEFAULT_PERIOD_S = 1.0 / 30.0


def frame_period_ns(stamps: np.ndarray) -> float:
    """The median spacing (ns) of sorted stamps, or 1/30 s when there are too few to tell."""
    steps = np.diff(stamps)
    steps = steps[steps > 0]
    return float(np.median(steps)) if len(steps) else DEFAULT_PERIOD_S * 1e9


def pair_nearest(color_ns: np.ndarray, depth_ns: np.ndarray, tolerance_ns: float) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one nearest-stamp pairs of two sorted stamp arrays.

    color_ns: (C,), depth_ns: (D,) int64 ns, both sorted. Each colour image takes its nearest depth
    image when they are at most ``tolerance_ns`` apart; a depth image claimed by several colour images
    goes to the nearest one. Returns (colour indices, depth indices), (P,) each, increasing.
    """
    if len(color_ns) == 0 or len(depth_ns) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    right = np.clip(np.searchsorted(depth_ns, color_ns), 0, len(depth_ns) - 1)
    left = np.clip(right - 1, 0, len(depth_ns) - 1)
    d_left = np.abs(color_ns - depth_ns[left])
    d_right = np.abs(depth_ns[right] - color_ns)
    nearest = np.where(d_left <= d_right, left, right)
    gap = np.minimum(d_left, d_right)
    ok = gap <= tolerance_ns
    c_idx = np.flatnonzero(ok)
    d_idx, gap = nearest[ok], gap[ok]
    # Keep, for each depth image, only its closest colour image.
    order = np.lexsort((gap, d_idx))
    first = np.ones(len(order), dtype=bool)
    first[1:] = d_idx[order][1:] != d_idx[order][:-1]
    keep = np.sort(order[first])
    return c_idx[keep], d_idx[keep]
