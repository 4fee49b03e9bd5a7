"""Search bounds of x = (a₁, a₂, x, y, z, roll, pitch, yaw): the seed's Table I.

Table I gives the wrist's bounds as functions of the object's centre c = (x_c, y_c, z_c), its radius
r (horizontal half-extent), the hand length ``l_hand`` and the palm width ``h_hand``, read in the
world frame of DESIGN.md (X reaching, Z up; at zero orientation the palm faces +Y, thumb up):

    x ∈ [x_c − l_hand, x_c]            the wrist up to a hand's length behind the object's centre
    y ∈ [y_c − r − h_hand, y_c − r]    on the object's −Y side, the palm towards it, within a palm width
    z ∈ [h_hand/2, z_c + r]            at least half a palm width above the table, not above the object
    roll, pitch, yaw ∈ [−π/4, π/4]     about the semi-pronated hand (Case 1)

The amplitudes are bounded by the synergy file's ``amplitude_limits`` (the seed's ±2).

``wide`` is the seed's Case 2: roll and yaw over the whole circle, pitch over [−π/2, π/2]; since the
palm may then face any way, the wrist may sit on any side of the object, a hand's length beyond its
surface (x, y ∈ c ± (r + l_hand), z ∈ [0, top + l_hand]). With ``paper`` an empty interval is an
error naming the variable (e.g. a small object lying low leaves z_c + r < h_hand/2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from synergrasp.errors import SynthesisError
from synergrasp.synthesis.objects import Solid

VARIABLES = ("a1", "a2", "x", "y", "z", "roll", "pitch", "yaw")
MODES = ("paper", "wide")
PAPER_ANGLE = math.pi / 4


@dataclass(frozen=True)
class Bounds:
    lower: np.ndarray  # (8,) VARIABLES order; m and rad
    upper: np.ndarray
    mode: str

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Whether each x (..., 8) lies inside (closed)."""
        x = np.asarray(x, dtype=float)
        return np.all((x >= self.lower - 1e-12) & (x <= self.upper + 1e-12), axis=-1)

    def clip(self, x: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(x, dtype=float), self.lower, self.upper)

    def to_dict(self) -> dict:
        return {"mode": self.mode, **{v: [float(lo), float(hi)] for v, lo, hi in zip(VARIABLES, self.lower, self.upper)}}


def table_one(target: Solid, l_hand: float, h_hand: float, amplitude_limits: np.ndarray, mode: str = "paper") -> Bounds:
    """The bounds for grasping ``target``; amplitude_limits (≥2, 2) rad, the first two are used."""
    if mode not in MODES:
        raise SynthesisError(f"unknown bounds {mode!r}; choose paper or wide")
    limits = np.asarray(amplitude_limits, dtype=float)
    if limits.ndim != 2 or limits.shape[0] < 2 or limits.shape[1] != 2:
        raise SynthesisError("synthesis needs two eigengrasps with amplitude limits")
    xc, yc, zc = (float(v) for v in target.centre)
    r = float(target.radius)
    if mode == "paper":
        pos = [(xc - l_hand, xc), (yc - r - h_hand, yc - r), (h_hand / 2, zc + r)]
        ang = [(-PAPER_ANGLE, PAPER_ANGLE)] * 3
    else:
        reach = r + l_hand
        pos = [(xc - reach, xc + reach), (yc - reach, yc + reach), (0.0, target.top + l_hand)]
        ang = [(-math.pi, math.pi), (-math.pi / 2, math.pi / 2), (-math.pi, math.pi)]
    lower = np.array([limits[0, 0], limits[1, 0]] + [p[0] for p in pos] + [a[0] for a in ang])
    upper = np.array([limits[0, 1], limits[1, 1]] + [p[1] for p in pos] + [a[1] for a in ang])
    for name, lo, hi in zip(VARIABLES, lower, upper):
        if lo > hi:
            raise SynthesisError(f"Table I bounds ({mode}) are empty for {name}: lower {lo:.4f} > upper {hi:.4f}")
    return Bounds(lower, upper, mode)
