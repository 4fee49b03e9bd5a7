"""Labels that cannot lock wrong: a long finger fitted again from scratch when its symptoms say so.

A filter that took a finger's detections under the wrong labels (tip ↔ DIP ↔ PIP when they crowd,
a neighbour's marker) bends the finger to explain them; its prediction then follows the wrong
state and the next assignment repeats the mistake. While the finger is seen, three symptoms give
it away, frame after frame (:class:`FingerWatch`):

- its assigned markers stay far from where the posterior puts them (``residual_m``);
- detections nobody took lie within its reach (its length + ``near_m`` from its MCP marker):
  the finger may be elsewhere than the filter has it;
- it rests on two joint limits at once (MCP flexion, abduction, PIP flexion) while at least two
  of its markers are assigned: a corner of the joint ranges, where a filter pushed by wrong
  labels ends, not where a hand grasps.

After ``frames`` such frames in a row the finger is fitted again (:func:`refit_finger`),
independently of its state: every posture of a grid over its three joints (the wrist and the
other fingers held) is scored by a robust chamfer distance of its PIP, DIP and tip markers to the
detections not taken by another finger, so every labelling of them is tried at once (the nearest
detection decides), then the best is refined on a finer grid. The fit replaces the finger's
joints only when it explains the detections clearly better (``gain_m2``) or leaves the limits at
no cost.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import TrackingError
from synergrasp.estimation.handmodel import FINGER_MARKERS, JOINT_LIMITS, JOINT_STATES, LONG_FINGERS, STATE_INDEX

#: (4, 3) state indices of each long finger's MCP flexion, MCP abduction and PIP flexion.
FINGER_JOINTS = np.array([[STATE_INDEX[f"{f}_{j}"] for j in ("mcp_flex", "mcp_abd", "pip_flex")] for f in LONG_FINGERS])
#: (4, 4) each long finger's MCP, PIP, DIP and tip markers; (4, 3) the last three.
LONG_MARKERS = np.array([FINGER_MARKERS[f] for f in LONG_FINGERS])
DISTAL_MARKERS = LONG_MARKERS[:, 1:]


@dataclass(frozen=True)
class RefitSettings:
    """When and how a long finger is fitted again (m, rad).

    enabled: whether fingers are watched and fitted again at all.
    residual_m: mean distance of its assigned 3-D detections from its posterior markers that is a symptom.
    near_m: an unassigned 3-D detection within the finger's length + this of its MCP marker is a symptom.
    limit_margin: a joint within this of a limit rests on it.
    frames: symptomatic frames in a row before the finger is fitted again.
    cap_m: the chamfer distance of a marker is capped here (a hidden marker costs cap², whatever the posture).
    step, fine_step: grid steps of the coarse search and of the refinement around its best.
    explain_m, min_explained: a marker this close to a detection is explained; the fit is taken
        only when it explains at least ``min_explained`` of the PIP, DIP and tip markers and more
        than the filter's state does (or as many, to leave two joint limits): a single
        detection fits some posture of any finger nearby, two on a chain of fixed lengths rarely.
    """

    enabled: bool = True
    residual_m: float = 0.006
    near_m: float = 0.012
    limit_margin: float = 0.02
    frames: int = 3
    cap_m: float = 0.015
    step: float = 0.1
    fine_step: float = 0.025
    explain_m: float = 0.006
    min_explained: int = 2

    def __post_init__(self):
        check_fields(self, TrackingError, positive=("residual_m", "near_m", "cap_m", "step", "fine_step", "explain_m"),
                     non_negative=("limit_margin",), at_least={"frames": 1, "min_explained": 1})


def on_two_limits(state: np.ndarray, margin: float) -> np.ndarray:
    """(4,) for the long fingers of a pose state (≥23,): two or more of their three joints within
    ``margin`` rad of a limit."""
    lim = JOINT_LIMITS[FINGER_JOINTS - JOINT_STATES.start]  # (4, 3, 2)
    q = state[FINGER_JOINTS]
    return ((q <= lim[..., 0] + margin) | (q >= lim[..., 1] - margin)).sum(axis=1) >= 2


def _nearest_distance(markers: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(K, n) distance (m) of each of markers (K, n, 3) to the nearest of points (N, 3); inf without points."""
    if not len(points):
        return np.full(markers.shape[:2], np.inf)
    return np.sqrt(((markers[:, :, None, :] - points[None, None]) ** 2).sum(axis=-1).min(axis=2))


def _chamfer_cost(markers: np.ndarray, points: np.ndarray, cap: float) -> np.ndarray:
    """Σ over markers of min(distance to the nearest point, cap)²: markers (K, n, 3), points
    (N, 3) m. Returns (K,) m²."""
    return (np.minimum(_nearest_distance(markers, points), cap) ** 2).sum(axis=1)


def _grid(centre: np.ndarray, half: np.ndarray, step: float, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(K, 3) postures on a grid of ``step`` within centre ± half, clipped to [lo, hi]."""
    axes = [np.unique(np.clip(np.arange(c - h, c + h + 1e-9, step), a, b)) for c, h, a, b in zip(centre, half, lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def refit_finger(markers_of: Callable[[np.ndarray], np.ndarray], state: np.ndarray, finger: int,
                 points: np.ndarray, s: RefitSettings) -> tuple[np.ndarray, int, int]:
    """The posture of long finger ``finger`` (0 = index) that best explains ``points``.

    markers_of: pose states (K, 23) → markers (K, 21, 3) m, camera frame; state: (23,) the
    filter's; points: (N, 3) the detections the finger may take. Returns (MCP flexion, MCP
    abduction, PIP flexion (3,) rad; how many of its PIP, DIP and tip markers it explains; how
    many the state explains).
    """
    idx = FINGER_JOINTS[finger]
    lim = JOINT_LIMITS[idx - JOINT_STATES.start]
    lo, hi = lim[:, 0], lim[:, 1]

    def distal(postures: np.ndarray) -> np.ndarray:
        states = np.tile(state, (len(postures), 1))
        states[:, idx] = postures
        return markers_of(states)[:, DISTAL_MARKERS[finger]]

    coarse = _grid(0.5 * (lo + hi), 0.5 * (hi - lo), s.step, lo, hi)
    fine = _grid(coarse[int(np.argmin(_chamfer_cost(distal(coarse), points, s.cap_m)))], np.full(3, s.step),
                 s.fine_step, lo, hi)
    best = fine[int(np.argmin(_chamfer_cost(distal(fine), points, s.cap_m)))]
    explained = (_nearest_distance(distal(np.stack([best, state[idx]])), points) < s.explain_m).sum(axis=1)
    return best, int(explained[0]), int(explained[1])


class FingerWatch:
    """Per long finger, the symptoms of a wrong lock frame by frame (see the module docstring)."""

    def __init__(self, settings: RefitSettings):
        self.s = settings
        self.count = np.zeros(4, dtype=int)

    def symptoms(self, state: np.ndarray, post: np.ndarray, p3: np.ndarray, rows3: np.ndarray,
                 cols3: np.ndarray) -> np.ndarray:
        """(4,) bool: which long fingers have been symptomatic ``frames`` frames in a row, this
        one included. state (23,), post (21, 3) posterior markers; p3 (N, 3) this frame's 3-D
        detections, rows3 / cols3 the assigned (detection, marker) pairs."""
        s = self.s
        assigned = np.zeros(len(p3), dtype=bool)
        assigned[rows3] = True
        free = p3[~assigned]
        marker_of = np.full(post.shape[0], -1)
        marker_of[cols3] = rows3
        limits = on_two_limits(state, s.limit_margin)
        sick = np.zeros(4, dtype=bool)
        for f in range(4):
            chain = post[LONG_MARKERS[f]]
            reach = np.linalg.norm(np.diff(chain, axis=0), axis=1).sum() + s.near_m
            within = bool(len(free)) and bool((np.linalg.norm(free - chain[0], axis=1) < reach).any())
            own = marker_of[DISTAL_MARKERS[f]]
            seen = own >= 0
            if seen.any():
                sick[f] |= np.linalg.norm(p3[own[seen]] - post[DISTAL_MARKERS[f][seen]], axis=1).mean() > s.residual_m
            sick[f] |= within or (limits[f] and seen.sum() >= 2)
        self.count = np.where(sick, self.count + 1, 0)
        return self.count >= s.frames

    def reset(self, finger: int) -> None:
        self.count[finger] = 0
