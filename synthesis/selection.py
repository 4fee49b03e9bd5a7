"""The success-aware final choice: of the chain's best distinct states, the best-Q one whose grasp holds.

The annealing minimises eq. 2 alone (DESIGN.md); eq. 2 rewards contacts near the surface but not
that they oppose each other, so the best-Q state may close to a one-sided grasp (ε = 0) that the
robot cannot lift. The chain keeps its ``keep`` best distinct collision-free states (annealing.py);
here they are closed in Q order (at most ``max_closings``) and the first whose closed grasp holds is
chosen:

1. a cheap filter first (no hull): at least ``min_contacts`` contacts, one of them on the thumb, and
   the thumb opposing: some other contact's outward object normal makes more than
   ``opposition_angle`` with the thumb's (contacts on both sides of the object);
2. then Ferrari–Canny ε > 0 (epsilon.py), the costly test, on those that pass (at most
   ``max_epsilon`` of them).

When none holds, the best-Q state is kept and the plan says so in a warning.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from synergrasp.synthesis.closing import ClosingResult, ClosingSettings, close_hand
from synergrasp.synthesis.epsilon import EpsilonSettings, epsilon_quality
from synergrasp.synthesis.hand import HandModel
from synergrasp.synthesis.objects import Scene
from synergrasp.rotations import rpy_to_matrix
from synergrasp.synergies import Synergies


@dataclass(frozen=True)
class SelectionSettings:
    max_closings: int = 6             # kept states closed at most (~1.7 ms each)
    max_epsilon: int = 3              # ε computed at most this often (~15 ms each)
    min_contacts: int = 3
    opposition_angle: float = math.radians(120.0)  # thumb normal vs another contact's normal, more than this


@dataclass
class Selection:
    index: int                  # row of the kept states chosen
    closed: ClosingResult       # its closed grasp
    epsilon: float
    holds: bool                 # passed the filter and ε > 0
    closings: int               # states closed
    epsilon_evaluations: int
    closing_cpu_ms: float       # this thread's CPU time in closing (and the filter)
    epsilon_cpu_ms: float       # and in ε
    closing_ms: float           # wall clock of the same
    epsilon_ms: float


def thumb_opposes(contacts: list[dict], settings: SelectionSettings = SelectionSettings()) -> bool:
    """The cheap filter: ≥ ``min_contacts`` contacts, one on the thumb, and another on the object's far side.

    ``contacts``: closing's [{link, point, normal (the object's outward normal)}].
    """
    if len(contacts) < settings.min_contacts:
        return False
    thumb = np.array([c["normal"] for c in contacts if c["link"].startswith("thumb")]).reshape(-1, 3)
    others = np.array([c["normal"] for c in contacts if not c["link"].startswith("thumb")]).reshape(-1, 3)
    if not len(thumb) or not len(others):
        return False
    return bool((thumb @ others.T).min() < math.cos(settings.opposition_angle))


def _points_normals(closed: ClosingResult) -> tuple[np.ndarray, np.ndarray]:
    points = np.array([c["point"] for c in closed.contacts]).reshape(-1, 3)
    normals = np.array([c["normal"] for c in closed.contacts]).reshape(-1, 3)
    return points, normals


def choose(hand: HandModel, scene: Scene, synergies: Synergies, kept_x: np.ndarray, closing: ClosingSettings,
           epsilon: EpsilonSettings, settings: SelectionSettings = SelectionSettings()) -> Selection:
    """Close the kept states kept_x (K, 8) (best Q first) until one holds; else keep the first (best Q)."""
    clock = {"closing": [0.0, 0.0], "epsilon": [0.0, 0.0]}

    def timed(key, fn):
        w, c = time.perf_counter(), time.thread_time()
        out = fn()
        clock[key][0] += time.perf_counter() - w
        clock[key][1] += time.thread_time() - c
        return out

    def closed_at(x):
        q = hand.posture(synergies, x[:2] @ np.eye(2, synergies.n_components))
        return close_hand(hand, scene, q, rpy_to_matrix(x[5:8]), x[2:5], closing)

    first = first_eps = chosen = None
    closings = evaluations = 0
    for i, x in enumerate(kept_x[:max(1, settings.max_closings)]):
        closed = timed("closing", lambda: closed_at(x))
        closings += 1
        if first is None:
            first = closed
        if evaluations >= settings.max_epsilon or not timed("closing", lambda: thumb_opposes(closed.contacts, settings)):
            continue
        eps = timed("epsilon", lambda: epsilon_quality(*_points_normals(closed), scene.target.centre, epsilon))
        evaluations += 1
        if i == 0:
            first_eps = eps
        if eps > 0:
            chosen = (i, closed, eps, True)
            break
    if chosen is None:
        if first_eps is None:
            first_eps = timed("epsilon", lambda: epsilon_quality(*_points_normals(first), scene.target.centre, epsilon))
            evaluations += 1
        chosen = (0, first, first_eps, False)
    return Selection(*chosen, closings, evaluations, 1e3 * clock["closing"][1], 1e3 * clock["epsilon"][1],
                     1e3 * clock["closing"][0], 1e3 * clock["epsilon"][0])
