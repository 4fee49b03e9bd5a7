"""Labels that cannot lock wrong: a frame's assignment checked for swapped labels.

In the marker-space hand model (:mod:`~synergrasp.estimation.handmodel`) consecutive markers of a
finger are a fixed distance apart, its calibrated segment lengths, whatever the posture. The
assignment matches detections to where the prediction puts the markers; where they crowd (tip ↔
DIP ↔ PIP in a deep flexion, a neighbour's tip beside its own) or the prediction is off, it can
give a finger's detections labels whose consecutive distances contradict those lengths. Fused
under those labels, they bend the finger to explain them, and the next prediction repeats the
mistake.

So the labelling of each long finger's 3-D detections is scored by its chain's length misfit,
Σ ((|Pₖ₊₁ − Pₖ| − Lₖ) / σ)² over consecutive markers both labelled (MCP from its detection, or
from the prediction: it is fixed on the palm), and where it exceeds ``gain``, the candidates are

- every permutation of the detections over the finger's PIP, DIP and tip markers (a detection
  may move to a marker left without one);
- for two neighbouring fingers whose misfits both exceed ``gain`` (an exchange of labels leaves
  neither consistent), the exchange of the detections of any of those levels between them.

The candidate with the lowest misfit among those checking as many distances (a detection moved to
a marker whose neighbours have none escapes the check, it is not explained) replaces the
assignment when it is consistent (misfit at most
``gain``) and lowers the misfit by more than ``gain``: a detection that fits no slot of the finger
(a neighbour's, the thumb's, clutter) is not moved around, it is left to the outlier test after the
update.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import TrackingError
from synergrasp.estimation.handmodel import FINGER_MARKERS, LONG_FINGERS

#: (4, 4) each long finger's MCP, PIP, DIP and tip markers.
CHAINS = np.array([FINGER_MARKERS[f] for f in LONG_FINGERS])
#: (6, 3) the orders of a finger's PIP, DIP and tip slots.
_PERMUTATIONS = np.array(list(itertools.permutations(range(3))))
#: (7, 3) bool: which of the PIP, DIP and tip levels two neighbouring fingers exchange.
_EXCHANGES = np.array([m for m in itertools.product([False, True], repeat=3) if any(m)])


@dataclass(frozen=True)
class SwapSettings:
    """When a swapped labelling is taken (m).

    enabled: whether the assignment is checked at all.
    sigma_m: spread of a marker distance about its segment length (detection noise, and markers
        raised off the bone axis, whose distances change with flexion).
    gain: a finger's misfit above this is a symptom, and a candidate is taken when it is lower by this.
    """

    enabled: bool = True
    sigma_m: float = 0.004
    gain: float = 9.0

    def __post_init__(self):
        check_fields(self, TrackingError, positive=("sigma_m", "gain"))


def chain_misfit(chains: np.ndarray, lengths: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Length misfit of finger chains (..., 4, 3) m (MCP, PIP, DIP, tip; NaN rows unlabelled)
    against segment lengths (..., 3) m: (Σ ((|Pₖ₊₁ − Pₖ| − Lₖ) / σ)² over pairs both labelled,
    how many pairs those are)."""
    d = np.linalg.norm(np.diff(chains, axis=-2), axis=-1)
    return np.nansum(((d - lengths) / sigma) ** 2, axis=-1), np.isfinite(d).sum(axis=-1)


def _chains(points: np.ndarray, slots: np.ndarray, mcp: np.ndarray) -> np.ndarray:
    """(..., 4, 3) chains from slots (..., 3) detection rows of PIP, DIP and tip (−1: none) and the
    MCP positions (..., 3)."""
    padded = np.vstack([points, np.full((1, 3), np.nan)])
    return np.concatenate([mcp[..., None, :], padded[slots]], axis=-2)


def consider_swaps(points: np.ndarray, marker_of: np.ndarray, mcp: np.ndarray, lengths: np.ndarray,
                   s: SwapSettings) -> tuple[np.ndarray, list[int]]:
    """The labelling of this frame's 3-D detections with swapped labels undone.

    points: (N, 3) detections; marker_of: (21,) the row of the detection each marker was assigned
    (−1: none); mcp: (4, 3) each long finger's MCP position (its detection or prediction);
    lengths: (4, 3) the calibrated segment lengths. Returns (marker_of (21,) after the swaps taken,
    the long fingers (0 = index) whose labels changed).
    """
    slots = marker_of[CHAINS[:, 1:]].copy()  # (4, 3)
    misfit, pairs = chain_misfit(_chains(points, slots, mcp), lengths, s.sigma_m)
    if not (misfit > s.gain).any():
        return marker_of, []
    changed = set()
    for f in np.flatnonzero(misfit > s.gain):  # within a finger
        options = slots[f][_PERMUTATIONS]  # (6, 3)
        cost, n = chain_misfit(_chains(points, options, np.broadcast_to(mcp[f], (6, 3))), lengths[f], s.sigma_m)
        cost[n < pairs[f]] = np.inf  # a labelling that checks fewer distances proves less
        if cost.min() <= min(s.gain, misfit[f] - s.gain):
            slots[f] = options[int(np.argmin(cost))]
            misfit[f] = cost.min()
            changed.add(int(f))
    for f in range(3):  # between neighbours
        if min(misfit[f], misfit[f + 1]) <= s.gain:  # an exchange leaves neither finger consistent
            continue
        pair = np.broadcast_to(slots[[f, f + 1]], (len(_EXCHANGES), 2, 3)).copy()
        pair[:, 0][_EXCHANGES], pair[:, 1][_EXCHANGES] = pair[:, 1][_EXCHANGES], pair[:, 0][_EXCHANGES]
        cost, n = chain_misfit(_chains(points, pair, np.broadcast_to(mcp[[f, f + 1]], (len(_EXCHANGES), 2, 3))),
                               lengths[[f, f + 1]], s.sigma_m)
        cost = np.where(n.sum(axis=1) < pairs[f] + pairs[f + 1], np.inf, cost.sum(axis=1))
        if cost.min() <= min(s.gain, misfit[f] + misfit[f + 1] - s.gain):
            best = int(np.argmin(cost))
            slots[[f, f + 1]] = pair[best]
            misfit[[f, f + 1]], pairs[[f, f + 1]] = chain_misfit(_chains(points, pair[best], mcp[[f, f + 1]]), lengths[[f, f + 1]],
                                                                  s.sigma_m)
            changed.update((f, f + 1))
    out = marker_of.copy()
    out[CHAINS[:, 1:]] = slots
    return out, sorted(changed)
