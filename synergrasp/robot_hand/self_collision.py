"""The robot hand against itself: finger vs finger and finger vs palm, vectorised over postures.

Geometry (model.py): links are capsules of radius ρ around their axis segments, the palm a box in
the hand frame.

- finger vs finger: segment–segment distance − 2ρ for every pair of links of different fingers;
- finger vs palm: the thumb's links and the long fingers' medial and distal links (the proximal
  links are attached at the palm's edge) against the palm box's exact signed distance, minimised
  along the link by a golden-section search (the box's distance along a segment is convex).

Used by synthesis's collision checks, the amplitude plane's free region (free_region.py) and the
database's retargeting; the compiled twins for one posture are in _kernels.py.
"""

from __future__ import annotations

import numpy as np

from synergrasp.robot_hand._kernels import GOLDEN, GOLDEN_STEPS
from synergrasp.robot_hand.model import FINGERS, HandModel, forward_hand_frame

#: Link indices checked against the palm: the thumb's three links and the long fingers' medial + distal.
PALM_LINKS = np.array([0, 1, 2] + [3 * f + k for f in range(1, 5) for k in (1, 2)])
#: Every pair of links on different fingers.
LINK_PAIRS = np.array([(i, j) for i in range(15) for j in range(i + 1, 15) if i // 3 != j // 3])


def golden_min(f, shape, lo=None, hi=None) -> np.ndarray:
    """min over s ∈ [lo, hi] (default [0, 1]) of a convex f(s) for arrays of problems of ``shape``
    (golden-section search), and f at 0 and 1."""
    lo = np.zeros(shape) if lo is None else lo
    hi = np.ones(shape) if hi is None else hi
    x1, x2 = hi - GOLDEN * (hi - lo), lo + GOLDEN * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(GOLDEN_STEPS):
        left = f1 < f2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        nx1 = np.where(left, hi - GOLDEN * (hi - lo), x2)
        nx2 = np.where(left, x1, lo + GOLDEN * (hi - lo))
        fn = f(np.where(left, nx1, nx2))
        f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
        x1, x2 = nx1, nx2
    return np.minimum(np.minimum(f1, f2), np.minimum(f(np.zeros(shape)), f(np.ones(shape))))


def segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Shortest distance (...,) between segments p0→p1 and q0→q1 (..., 3) (Ericson, RTCD §5.1.9)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("...i,...i", d1, d1)
    e = np.einsum("...i,...i", d2, d2)
    f = np.einsum("...i,...i", d2, r)
    c = np.einsum("...i,...i", d1, r)
    b = np.einsum("...i,...i", d1, d2)
    denom = a * e - b * b
    s = np.where(denom > 1e-18, np.clip((b * f - c * e) / np.where(denom > 1e-18, denom, 1.0), 0, 1), 0.0)
    t = (b * s + f) / np.maximum(e, 1e-18)
    s = np.where(t < 0, np.clip(-c / np.maximum(a, 1e-18), 0, 1), np.where(t > 1, np.clip((b - c) / np.maximum(a, 1e-18), 0, 1), s))
    t = np.clip(t, 0, 1)
    diff = (p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)
    return np.linalg.norm(diff, axis=-1)


def box_sdf(points, centre, half) -> np.ndarray:
    """Signed distance (...,) of points (..., 3) to an axis-aligned box (centre, half extents)."""
    q = np.abs(points - centre) - half
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


def box_segment_clearance(a, b, centre, half):
    """min over the segments a→b (..., 3) of the box's signed distance (...,) (golden-section search)."""
    return golden_min(lambda s: box_sdf(a + s[..., None] * (b - a), centre, half), a.shape[:-1])


def part_names() -> list[str]:
    """Names of the self-collision tests (the columns of :func:`self_clearances`): every finger
    pair ("thumb–index"), then every finger against the palm ("middle–palm")."""
    pairs = [f"{FINGERS[i // 3]}–{FINGERS[j // 3]}" for i, j in LINK_PAIRS]
    return pairs + [f"{FINGERS[k // 3]}–palm" for k in PALM_LINKS]


def self_clearances(hand: HandModel, q: np.ndarray) -> np.ndarray:
    """Clearances (N, 90 + 11) m of postures q (N, 15): link pairs of different fingers, then palm links (hand frame)."""
    seg = forward_hand_frame(hand, np.atleast_2d(np.asarray(q, dtype=float))).segments
    a, b = seg[:, :, 0], seg[:, :, 1]
    i, j = LINK_PAIRS[:, 0], LINK_PAIRS[:, 1]
    pair = segment_distance(a[:, i], b[:, i], a[:, j], b[:, j]) - 2 * hand.radius
    palm = box_segment_clearance(a[:, PALM_LINKS], b[:, PALM_LINKS], hand.palm_centre, hand.palm_half) - hand.radius
    return np.concatenate([pair, palm], axis=1)
