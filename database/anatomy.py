"""Checks where human hand data enters: joint angles outside the human hand model's anatomical limits.

A glove's calibration or a model hand's synergy can put a joint where no hand goes (the West–Hogan
glove's thumb rotation reaches 2.48 rad against the model's 1.20). Such postures are counted per
joint and reported (a one-line warning and the import's record); with ``clip`` they are clipped
into the limits (:func:`synergrasp.estimation.handmodel.clip_joints`) before anything is mapped.
Unmeasured (NaN) joints are not counted.
"""

from __future__ import annotations

import numpy as np

from synergrasp.estimation.handmodel import JOINT_LIMITS, JOINT_NAMES, clip_joints

#: Slack (rad) before an angle counts as outside: the limits' own rounding.
SLACK = 1e-6


def _out_of_limits(human: np.ndarray) -> dict[str, dict]:
    """{joint: {count, worst}} of postures (N, 17) rad outside the anatomical limits; worst = the farthest value (rad)."""
    h = np.atleast_2d(np.asarray(human, dtype=float))
    with np.errstate(invalid="ignore"):
        below = h < JOINT_LIMITS[:, 0] - SLACK
        above = h > JOINT_LIMITS[:, 1] + SLACK
    out = {}
    for k, name in enumerate(JOINT_NAMES):
        bad = below[:, k] | above[:, k]
        if bad.any():
            excess = np.where(below[:, k], JOINT_LIMITS[k, 0] - h[:, k], h[:, k] - JOINT_LIMITS[k, 1])
            worst = h[np.nanargmax(np.where(bad, excess, -np.inf)), k]
            out[name] = {"count": int(bad.sum()), "worst": float(worst), "limits": JOINT_LIMITS[k].tolist()}
    return dict(sorted(out.items(), key=lambda kv: -kv[1]["count"]))


def describe(counts: dict[str, dict], n: int, clipped: bool, top: int = 4) -> str:
    """One line: 'thumb_cmc_flex in 91 of 140 postures (up to 2.48 rad, limits -0.35..1.20), ...'."""
    parts = [f"{name} in {c['count']} of {n} (up to {c['worst']:.2f} rad, limits {c['limits'][0]:.2f}..{c['limits'][1]:.2f})"
             for name, c in list(counts.items())[:top]]
    more = len(counts) - top
    tail = f" and {more} more joints" if more > 0 else ""
    action = "clipped into the limits (--clip)" if clipped else "kept as recorded (--clip clips them)"
    return f"angles outside the anatomical limits: {', '.join(parts)}{tail}; {action}"


def checked(human: np.ndarray, clip: bool) -> tuple[np.ndarray, dict[str, dict]]:
    """(the postures, clipped into the limits when ``clip`` (NaN kept), their out-of-limit counts before clipping)."""
    h = np.asarray(human, dtype=float)
    counts = _out_of_limits(h)
    return (clip_joints(h) if clip else h), counts
