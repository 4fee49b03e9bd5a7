"""Where in the amplitude plane the hand is free of itself: a grid map, once per synergy set.

Shared: the database stores a set's ``self_collision_fraction``, synthesis draws starts and
neighbours from the map.

The planner searches the first two eigengrasp amplitudes (a₁, a₂) inside the set's amplitude limits.
A set made elsewhere may put much of that box where the fingers pass through each other or the
palm (the hand alone, far from anything). This module maps the box on a ``resolution`` ×
``resolution`` grid of postures (eq. 4, clamped into the joint limits; further eigengrasps at 0),
checks every grid posture for finger–finger and finger–palm interpenetration beyond the collision
tolerance (self_collision.py's geometry, the hand frame), and keeps:

- ``free`` (n, n): which grid points are free (a₁ along the first axis);
- ``fraction``: the share of the box that self-collides (the synergies file's
  ``self_collision_fraction``);
- ``culprits``: for each colliding pair of parts ("thumb–index", "middle–palm"), the share of the
  box where it collides, worst first (what a warning or an error names).

Starts are drawn from the free grid points (uniform within a cell around each), so a set whose box
is mostly self-colliding still gives the annealing a start. Neighbours are drawn in the free region
too: an amplitude pair that falls in a cell whose four grid points all self-collide is drawn again
before any collision test (:meth:`FreeRegion.open`, compiled as synthesis's ``_kernels._open_cell_nb``), so a
chain in a mostly self-colliding set does not spend its redraws, and their halved steps, on
postures known to collide. Cells with a free corner pass to the exact collision test, which still
decides (the search space is unchanged; only draws known to collide are skipped).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synergrasp.robot_hand.model import HandModel, hand_model
from synergrasp.robot_hand.self_collision import part_names, self_clearances
from synergrasp.synergies import Synergies

RESOLUTION = 41
#: Above this share of the amplitude box self-colliding, a set is reported with a warning naming the parts.
WARN_FRACTION = 0.5


@dataclass(frozen=True)
class FreeRegion:
    """The self-collision map of an amplitude box: grid a1 (n,), a2 (n,) rad; free (n, n)."""

    a1: np.ndarray
    a2: np.ndarray
    free: np.ndarray
    culprits: tuple[tuple[str, float], ...]

    @property
    def fraction(self) -> float:
        """Share of the box (grid points) where the hand collides with itself."""
        return float(1.0 - self.free.mean())

    @property
    def empty(self) -> bool:
        return not bool(self.free.any())

    def sample(self, rng: np.random.Generator, n: int, lower: np.ndarray | None = None,
               upper: np.ndarray | None = None) -> np.ndarray:
        """n amplitude pairs (n, 2): uniform in a cell about random free grid points, clipped to [lower, upper]."""
        ok = np.argwhere(self.free)
        if lower is not None:
            pts = np.stack([self.a1[ok[:, 0]], self.a2[ok[:, 1]]], axis=1)
            ok = ok[np.all((pts >= np.asarray(lower) - self.cell / 2) & (pts <= np.asarray(upper) + self.cell / 2), axis=1)]
        if len(ok) == 0:
            raise ValueError("no free grid point inside the bounds")
        pick = ok[rng.integers(len(ok), size=n)]
        a = np.stack([self.a1[pick[:, 0]], self.a2[pick[:, 1]]], axis=1) + rng.uniform(-0.5, 0.5, (n, 2)) * self.cell
        lo = np.array([self.a1[0], self.a2[0]]) if lower is None else np.asarray(lower)
        hi = np.array([self.a1[-1], self.a2[-1]]) if upper is None else np.asarray(upper)
        return np.clip(a, lo, hi)

    def empty_within(self, lower, upper) -> bool:
        """No free grid point within half a cell of the box [lower, upper] (2,) rad."""
        pts = np.argwhere(self.free)
        a = np.stack([self.a1[pts[:, 0]], self.a2[pts[:, 1]]], axis=1)
        inside = np.all((a >= np.asarray(lower) - self.cell / 2) & (a <= np.asarray(upper) + self.cell / 2), axis=1)
        return not bool(inside.any())

    def open(self, a) -> np.ndarray:
        """(N,) bool: the amplitude pairs a (N, 2) rad outside the map or in a cell with a free corner."""
        a = np.atleast_2d(np.asarray(a, dtype=float))
        n1, n2 = self.free.shape
        f = (a - np.array([self.a1[0], self.a2[0]])) / self.cell
        inside = np.all((f >= 0) & (f <= np.array([n1 - 1, n2 - 1])), axis=1)
        i = np.clip(np.floor(f[:, 0]).astype(int), 0, n1 - 2)
        j = np.clip(np.floor(f[:, 1]).astype(int), 0, n2 - 2)
        corner = self.free[i, j] | self.free[i + 1, j] | self.free[i, j + 1] | self.free[i + 1, j + 1]
        return ~inside | corner

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(free map (n1, n2) bool, first grid point (2,), spacing (2,)): what the compiled neighbour reads."""
        return np.ascontiguousarray(self.free), np.array([self.a1[0], self.a2[0]]), self.cell

    @property
    def cell(self) -> np.ndarray:
        """Grid spacing (2,) rad."""
        return np.array([np.ptp(self.a1), np.ptp(self.a2)]) / max(len(self.a1) - 1, 1)

    def describe(self, top: int = 3) -> str:
        """'thumb–index 62 %, index–palm 40 %' of the box (the worst ``top``)."""
        return ", ".join(f"{name} {100 * share:.0f} %" for name, share in self.culprits[:top]) or "none"


def map_free_region(synergies: Synergies, hand: HandModel | None = None, limits: np.ndarray | None = None,
                    resolution: int = RESOLUTION, tolerance: float = 0.001) -> FreeRegion:
    """The self-collision map of the first two eigengrasps over ``limits`` (2, 2) rad (default: the set's)."""
    hand = hand or hand_model()
    box = np.asarray(synergies.amplitude_limits[:2] if limits is None else limits, dtype=float)
    a1 = np.linspace(box[0, 0], box[0, 1], resolution)
    a2 = np.linspace(box[1, 0], box[1, 1], resolution)
    grid = np.stack(np.meshgrid(a1, a2, indexing="ij"), axis=-1).reshape(-1, 2)
    amplitudes = np.zeros((len(grid), synergies.n_components))
    amplitudes[:, :2] = grid
    clear = self_clearances(hand, hand.posture(synergies, amplitudes))
    hit = clear < -tolerance
    names = part_names()
    share: dict[str, float] = {}
    for name in dict.fromkeys(names):
        columns = [k for k, n in enumerate(names) if n == name]
        s = float(hit[:, columns].any(axis=1).mean())
        if s > 0:
            share[name] = s
    culprits = tuple(sorted(share.items(), key=lambda kv: -kv[1]))
    return FreeRegion(a1, a2, ~hit.any(axis=1).reshape(resolution, resolution), culprits)


_CACHE: dict[tuple, FreeRegion] = {}


def free_region(synergies: Synergies, hand: HandModel | None = None, tolerance: float = 0.001) -> FreeRegion:
    """:func:`map_free_region` of a set, computed once per set (keyed by its numbers) and tolerance."""
    key = (synergies.mean.tobytes(), synergies.eigengrasps[:2].tobytes(), synergies.amplitude_limits[:2].tobytes(),
           float(tolerance))
    if key not in _CACHE:
        _CACHE[key] = map_free_region(synergies, hand, tolerance=tolerance)
    return _CACHE[key]
