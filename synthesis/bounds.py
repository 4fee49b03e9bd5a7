"""Search bounds of x = (a₁, a₂, x, y, z, roll, pitch, yaw): the paper's Table I, and the reading this project used.

Table I gives the wrist's bounds as functions of the object's centre c = (x_c, y_c, z_c), its radius
r (horizontal half-extent), the hand length ``l_hand`` and the palm width ``h_hand``, read in the
world frame of docs/conventions.md (X reaching, Z up; at zero orientation the palm faces +Y, thumb up).

``paper`` is Table I literally:

    x ∈ [x_c − r − l_hand, x_c + r]
    y ∈ [y_c − 1.5 r, y_c − r/2]
    z ∈ [h_hand/2, z_c + r]
    roll φ, pitch θ ∈ [−15°, 30°], yaw ψ ∈ [−90°, 0°]

``reconstructed`` is the reading the planner was built and measured on before the table was read
literally (every synthesis and robot figure in the README up to issue 13 used it; it stays the
default so those figures stay reproducible):

    x ∈ [x_c − l_hand, x_c]            the wrist up to a hand's length behind the object's centre
    y ∈ [y_c − r − h_hand, y_c − r]    on the object's −Y side, the palm towards it, within a palm width
    z ∈ [h_hand/2, z_top]              at least half a palm width above the table, not above the object
    roll, pitch, yaw ∈ [−π/4, π/4]     about the semi-pronated hand (Case 1)

Its reasons: (1) the hand frame's origin is the flange, 5 mm behind the palm's surface, so at zero
orientation a wrist with y > y_c − r − 5 mm puts the palm inside the object: two thirds of Table I's
y interval for the 3 cm ball (the annealing then has to find the rest by turning the hand); the
reconstruction keeps the wrist up to a palm width off the object's side instead; (2) "not above the object": z_c + r read per
axis, so the upper z bound is the object's top z_top (the lid of the standing cylinder, 0.22 m, not
z_c + r = 0.15 m), which the tall cylinder needs: the DLR/HIT II's thumb base stands 6 cm out of the
palm, so it holds the cylinder near its top with the thumb over the lid; (3) the orientation ranges
were taken symmetric about the semi-pronated start (±45°), since the paper's φ, θ, ψ conventions
cannot be fully recovered from its text (docs/conventions.md).

The amplitudes are bounded by the synergy file's ``amplitude_limits`` (the paper's ±2).

``wide`` is the paper's Case 2 (issue #8): the positions as in ``reconstructed``, the orientations
widened to roll φ ∈ [−70°, 65°], pitch θ ∈ [−15°, 30°], yaw ψ ∈ [−90°, 90°].

Case 1, the hand–object distance d along the reaching direction X (``distance``): the gap between
the palm's leading edge (the front face of the palm box, ``l_palm`` = 0.105 m ahead of the wrist
along hand X, just behind the finger bases) and the object's near surface x_c − r, with the hand at
zero orientation. The wrist's x interval becomes x_d ± ``DISTANCE_BAND`` around
x_d = x_c − r − l_palm − d (the wrist where that gap is exactly d), replacing the mode's x interval;
y, z and the orientations stay as the mode gives them. The paper's 3, 5 and 8 cm give bands that do
not overlap. ``distance=None`` is the mode's interval as it is.

The z interval's two rules can disagree for an object lower than half a palm width (the 5 cm
cube: z_top = 0.0500 m < h_hand/2 = 0.0501 m). "Not into the table" is the physical one (at zero
orientation a lower wrist puts the palm's edge below the table top), "not above the object" a
search range, so the interval becomes the point h_hand/2: the wrist at the
lowest height that keeps the palm off the table; the other variables stay free. Any other empty
interval is an error naming the variable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from synergrasp.errors import SynthesisError
from synergrasp.synthesis.objects import Solid

VARIABLES = ("a1", "a2", "x", "y", "z", "roll", "pitch", "yaw")
MODES = ("paper", "reconstructed", "wide")
RECONSTRUCTED_ANGLE = math.pi / 4
#: Table I's orientation bounds (rad): roll, pitch, yaw.
PAPER_ANGLES = tuple((math.radians(lo), math.radians(hi)) for lo, hi in ((-15.0, 30.0), (-15.0, 30.0), (-90.0, 0.0)))
#: Case 2's orientation bounds (rad): roll, pitch, yaw.
WIDE_ANGLES = tuple((math.radians(lo), math.radians(hi)) for lo, hi in ((-70.0, 65.0), (-15.0, 30.0), (-90.0, 90.0)))
#: Half width (m) of the wrist's x interval about the position that sets a Case 1 hand–object distance.
DISTANCE_BAND = 0.01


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


def table_one(target: Solid, l_hand: float, h_hand: float, amplitude_limits: np.ndarray, mode: str = "reconstructed",
              distance: float | None = None, l_palm: float = 0.105) -> Bounds:
    """The bounds for grasping ``target``; amplitude_limits (≥2, 2) rad, the first two are used.

    ``distance`` (m, ≥ 0): Case 1's hand–object distance along X (module docstring); ``l_palm`` (m) the
    palm's leading edge ahead of the wrist along hand X.
    """
    if mode not in MODES:
        raise SynthesisError(f"unknown bounds {mode!r}; choose paper, reconstructed or wide")
    limits = np.asarray(amplitude_limits, dtype=float)
    if limits.ndim != 2 or limits.shape[0] < 2 or limits.shape[1] != 2:
        raise SynthesisError("synthesis needs two eigengrasps with amplitude limits")
    xc, yc, zc = (float(v) for v in target.centre)
    r = float(target.radius)
    if mode == "paper":
        pos = [(xc - r - l_hand, xc + r), (yc - 1.5 * r, yc - r / 2), (h_hand / 2, zc + r)]
        ang = list(PAPER_ANGLES)
    else:
        pos = [(xc - l_hand, xc), (yc - r - h_hand, yc - r), (h_hand / 2, float(target.top))]
        ang = [(-RECONSTRUCTED_ANGLE, RECONSTRUCTED_ANGLE)] * 3 if mode == "reconstructed" else list(WIDE_ANGLES)
    if distance is not None:
        if not (math.isfinite(distance) and distance >= 0):
            raise SynthesisError(f"the hand–object distance must be a finite number ≥ 0 m, got {distance}")
        x_d = xc - r - l_palm - distance
        farthest = xc - r - l_palm + DISTANCE_BAND - pos[0][0]  # the band still touches Table I's x interval
        if x_d + DISTANCE_BAND < pos[0][0]:
            raise SynthesisError(f"a hand–object distance of {distance:g} m puts the wrist at x = {x_d:.3f} m, beyond "
                                 f"Table I's x interval [{pos[0][0]:.3f}, {pos[0][1]:.3f}] m: at most {farthest:.3f} m")
        pos[0] = (x_d - DISTANCE_BAND, x_d + DISTANCE_BAND)
    pos[2] = (pos[2][0], max(pos[2]))     # an object lower than h_hand/2: z is the point h_hand/2 (docstring)
    lower = np.array([limits[0, 0], limits[1, 0]] + [p[0] for p in pos] + [a[0] for a in ang])
    upper = np.array([limits[0, 1], limits[1, 1]] + [p[1] for p in pos] + [a[1] for a in ang])
    for name, lo, hi in zip(VARIABLES, lower, upper):
        if lo > hi:
            raise SynthesisError(f"Table I bounds ({mode}) are empty for {name}: lower {lo:.4f} > upper {hi:.4f}")
    return Bounds(lower, upper, mode)
