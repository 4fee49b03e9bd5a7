"""The success-aware final choice: of the chain's best distinct states, the best-Q one whose grasp holds.

The annealing minimises eq. 2 alone (docs/conventions.md); eq. 2 rewards contacts near the surface but not
that they oppose each other, so the best-Q state may close to a one-sided grasp (ε = 0) that the
robot cannot lift. The chain keeps its ``keep`` best distinct collision-free states (annealing.py);
here they are closed in Q order (at most ``max_closings``) and the best-Q one whose closed grasp
holds is chosen, a palm grasp before a fingertip grasp:

1. a palm grasp (:func:`_palm_grasp`): the object's centre lies over the palm, behind the line of the
   long fingers' bases, and at least ``min_wrap_fingers`` long fingers touch it with their medial or
   distal links only. Closing, such fingers wrap the object's far side and pull it onto the palm,
   which opposes them; a proximal link that touches pushes it out of the hand instead. Measured on
   the MuJoCo executor (robot stage, 5 s reaches; 240 kept states of the ball and the cylinder from
   three bounds settings, each executed): 30 of the 30 ball states that pass lifted the ball, against
   22 of 98 that fail; for the cylinder 8 of 24 against 4 of 88 (and 19 of 36 palm grasps of the
   default bounds, seeds 1–6): for the cylinder it is a weak test;
2. else a fingertip grasp in force closure, first a cheap filter (no hull): at least
   ``min_contacts`` contacts, one of them on the thumb, and the thumb opposing: some other contact's
   outward object normal makes more than ``opposition_angle`` with the thumb's (contacts on both
   sides of the object); then Ferrari–Canny ε > 0 (epsilon.py), the costly test, on those that pass
   (at most ``max_epsilon`` of them). ε > 0 alone predicts a lift poorly (4 of the 8 such states).

When none holds, the best-Q state is kept and the plan says so in a warning (the planner then
anneals another chain, planner.py).

That is ``rank="rules"``. ``rank="hold"`` ranks by physics instead: every kept state (at most
``max_closings``) is closed and its hold margin computed (hold.py: the multiple of the object's weight
that contact forces within the joint torques and friction cones carry through the disturbance test's
six pushes; one LP for all the states); the states whose margin reaches ``HoldSettings.required``
hold, best margin first (equal margins, e.g. at the cap, in Q order); then the rest in the same
order, marked as not holding. Under either rank each chosen state's margin is reported.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import islice
from typing import Literal

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import SynthesisError
from synergrasp.robot_hand.model import FINGERS, HandModel
from synergrasp.rotations import rpy_to_matrix
from synergrasp.synergies import Synergies
from synergrasp.synthesis.closing import ClosingResult, ClosingSettings, close_hand
from synergrasp.synthesis.epsilon import EpsilonSettings, epsilon_quality
from synergrasp.synthesis.hold import HoldSettings, enveloped, hold_case, hold_margins
from synergrasp.synthesis.objects import Scene
from synergrasp.synthesis.variables import AMPLITUDES, WRIST_RPY, WRIST_XYZ


@dataclass(frozen=True)
class SelectionSettings:
    max_closings: int = 16            # kept states closed at most (~1.7 ms each)
    max_epsilon: int = 3              # ε computed at most this often (~15 ms each)
    min_contacts: int = 3
    opposition_angle: float = math.radians(120.0)  # thumb normal vs another contact's normal, more than this
    min_wrap_fingers: int = 2         # long fingers a palm grasp's medial/distal links must touch with
    rank: Literal["rules", "hold"] = "rules"  # rules (palm grasp, else force closure) | hold (the LP's margin, hold.py)

    def __post_init__(self):
        check_fields(self, SynthesisError, non_negative=("opposition_angle",), at_least={"max_closings": 1, "max_epsilon": 0, "min_contacts": 1, "min_wrap_fingers": 0})


@dataclass
class Selection:
    index: int                  # row of the kept states chosen
    closed: ClosingResult       # its closed grasp
    epsilon: float
    holds: bool                 # rules: a palm grasp, or passed the filter and ε > 0; hold: margin ≥ required
    kind: str                   # "palm", "force closure", "hold" or "none"
    margin: float               # its hold margin (object weights, hold.py)
    closings: int               # states closed
    epsilon_evaluations: int
    closing_cpu_ms: float       # this thread's CPU time in closing (and the filter)
    epsilon_cpu_ms: float       # and in ε
    closing_ms: float           # wall clock of the same
    epsilon_ms: float
    hold_cpu_ms: float          # and in the hold margins' LP
    hold_ms: float


def _thumb_opposes(contacts: list[dict], settings: SelectionSettings = SelectionSettings()) -> bool:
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


def _finger_base_line(hand: HandModel) -> float:
    """The line of the long fingers' bases: their mean X in the hand frame (m; 0.109 for the DLR/HIT II)."""
    return float(hand.base_p[1:, 0].mean())


def _palm_grasp(contacts: list[dict], centre_in_hand: np.ndarray, hand: HandModel,
                settings: SelectionSettings = SelectionSettings()) -> bool:
    """Whether a closed grasp wraps the object onto the palm (module docstring, test 1).

    ``contacts``: closing's [{link, ...}]; ``centre_in_hand`` (3,) m: the object's centre in the hand
    frame.
    """
    if not centre_in_hand[0] <= _finger_base_line(hand):
        return False
    long = [c["link"].split("_") for c in contacts if c["link"].split("_")[0] in FINGERS[1:]]
    if any(part == "proximal" for _, part in long):
        return False
    return len({finger for finger, _ in long}) >= settings.min_wrap_fingers


def _points_normals(closed: ClosingResult) -> tuple[np.ndarray, np.ndarray]:
    points = np.array([c["point"] for c in closed.contacts]).reshape(-1, 3)
    normals = np.array([c["normal"] for c in closed.contacts]).reshape(-1, 3)
    return points, normals


def holding(hand: HandModel, scene: Scene, synergies: Synergies, kept_x: np.ndarray, closing: ClosingSettings,
            epsilon: EpsilonSettings, settings: SelectionSettings = SelectionSettings(), mass: float = 0.0,
            hold: HoldSettings = HoldSettings()) -> Iterator[Selection]:
    """The kept states kept_x (K, 8) (best Q first) in the order of the final choice (module docstring),
    each marked as holding or not; ``mass`` (kg) the object's, for the hold margins. Rules: the palm
    grasps in Q order, then those in force closure in Q order, last the best-Q state, not holding.
    Hold: every state closed, by margin. Lazy where it can be: under the rules a state is closed, and
    its ε computed, only when asked for, so the first item costs what the choice of one state costs.
    The counters and clocks of each item cover all the work done up to it."""
    clock = {"closing": [0.0, 0.0], "epsilon": [0.0, 0.0], "hold": [0.0, 0.0]}
    count = {"closings": 0, "epsilon": 0}

    def timed(key, fn):
        w, c = time.perf_counter(), time.thread_time()
        out = fn()
        clock[key][0] += time.perf_counter() - w
        clock[key][1] += time.thread_time() - c
        return out

    def closed_at(x):
        q = hand.posture(synergies, x[AMPLITUDES] @ np.eye(2, synergies.n_components))
        count["closings"] += 1
        return close_hand(hand, scene, q, rpy_to_matrix(x[WRIST_RPY]), x[WRIST_XYZ], closing)

    def eps_of(closed):
        count["epsilon"] += 1
        return timed("epsilon", lambda: epsilon_quality(*_points_normals(closed), scene.target.centre, epsilon))

    def margins_of(rows):
        cases = []
        for i in rows:
            R, t = rpy_to_matrix(states[i][WRIST_RPY]), states[i][WRIST_XYZ]
            contacts = enveloped(hand, scene.target, R, t, closed_states[i].contacts, hold.envelop_m)
            cases.append(hold_case(hand, closed_states[i].q, R, t, contacts, mass, scene.target.mass_centre))
        return timed("hold", lambda: hold_margins(cases, hold))

    def selection(i, closed, eps, holds, kind, margin):
        return Selection(i, closed, eps, holds, kind, float(margin), count["closings"], count["epsilon"],
                         1e3 * clock["closing"][1], 1e3 * clock["epsilon"][1], 1e3 * clock["closing"][0],
                         1e3 * clock["epsilon"][0], 1e3 * clock["hold"][1], 1e3 * clock["hold"][0])

    centre = np.asarray(scene.target.centre, dtype=float)
    states = kept_x[:max(1, settings.max_closings)]
    closed_states = [None] * len(states)

    def closed_state(i):      # timed itself: called outside the tests' own clocks, so none nest
        if closed_states[i] is None:
            closed_states[i] = timed("closing", lambda: closed_at(states[i]))
        return closed_states[i]

    if settings.rank == "hold":
        for i in range(len(states)):
            closed_state(i)
        margins = margins_of(range(len(states)))
        holds = margins >= hold.required
        # holding states first, then by margin, equal margins in Q order (the row)
        for i in sorted(range(len(states)), key=lambda i: (not holds[i], -margins[i], i)):
            yield selection(i, closed_states[i], eps_of(closed_states[i]), bool(holds[i]),
                            "hold" if holds[i] else "none", margins[i])
        return

    def margin_of(i):
        return margins_of([i])[0]

    # a state whose object centre lies beyond the finger bases is no palm grasp whatever its
    # contacts: it is closed only if the force-closure pass below needs it
    base_line = _finger_base_line(hand)
    palm = set()
    for i, x in enumerate(states):
        centre_in_hand = rpy_to_matrix(x[WRIST_RPY]).T @ (centre - x[WRIST_XYZ])
        if centre_in_hand[0] > base_line:
            continue
        contacts = closed_state(i).contacts
        if timed("closing", lambda: _palm_grasp(contacts, centre_in_hand, hand, settings)):
            palm.add(i)
            yield selection(i, closed_states[i], eps_of(closed_states[i]), True, "palm", margin_of(i))

    def opposes(i):
        contacts = closed_state(i).contacts
        return timed("closing", lambda: _thumb_opposes(contacts, settings))

    for i in islice((i for i in range(len(states)) if i not in palm and opposes(i)), settings.max_epsilon):
        eps = eps_of(closed_states[i])
        if eps > 0:
            yield selection(i, closed_states[i], eps, True, "force closure", margin_of(i))
    closed_state(0)
    yield selection(0, closed_states[0], eps_of(closed_states[0]), False, "none", margin_of(0))
