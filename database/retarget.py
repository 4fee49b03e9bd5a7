"""Kinematic retargeting of human grasp postures onto the DLR/HIT Hand II (DexPilot-style).

Joint angles of a 17-joint human hand do not mean the same on a robot hand 1.2× larger whose thumb
base stands 6 cm out of the palm (mapping.py's joint-by-joint rule is kept as ``--mapping joint``).
This module maps what the hand does instead:

1. The human posture goes through the human hand model's forward kinematics
   (:func:`synergrasp.estimation.handmodel.markers_in_hand`): the subject's calibrated geometry
   when the grasp comes from a session, else :func:`default_geometry` (the reference hand scaled to
   ``hand_length``, 0.19 m: an adult's median). Glove and published layouts reach the 17 joints
   through mapping.py's documented joint map (unmeasured joints at 0).
2. Targets, in the hand frame both hands share (X along the fingers, Y out of the palm, Z towards
   the thumb): each fingertip relative to the palm point (the centre of the four long fingers'
   bases) and the four thumb→finger vectors, scaled by the ratio of the hands' sizes (palm point →
   middle fingertip, flat: robot 0.115 m over the human's). A thumb→finger pair closer than
   ``pinch_distance`` (3 cm, DexPilot's ε) is a pinch: its target shrinks to the two distal
   capsules just touching and its weight rises to ``pinch_weight``.
3. The robot joints minimise the weighted squared distance to the targets within the robot's joint
   limits, with a penalty on self-collision (link pairs of different fingers, and the finger links
   the palm can meet, closer than ``collision_margin``): a bounded Levenberg–Marquardt solve
   compiled with numba (_kernels.py), warm-started from the joint mapping, or along a trajectory
   from the previous frame's solution (``chain``).

The hand size only decides which human pairs are pinches (the targets are ratios of sizes), so a
default hand costs nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from synergrasp.database._kernels import Cost, RobotHand, solve_many_nb, tips_nb
from synergrasp.database.mapping import human_to_robot
from synergrasp.errors import DatabaseError
from synergrasp.estimation.handmodel import FINGER_MARKERS, FINGERS, HandGeometry, markers_in_hand

MAPPINGS = ("kinematic", "joint")
#: An adult hand's median length (wrist to middle fingertip, m): the default for glove data and published sets.
DEFAULT_HAND_LENGTH = 0.19
TIP_MARKERS = [FINGER_MARKERS[f][-1] for f in FINGERS]
BASE_MARKERS_ALL = [FINGER_MARKERS[f][0] for f in FINGERS]


@dataclass(frozen=True)
class RetargetSettings:
    """Weights (1/m for vectors, 1/rad for the regularisation) and the solve's limits."""

    pinch_distance: float = 0.03      # m between human thumb and finger tips: a pinch (DexPilot's ε)
    pair_range: float = 0.08          # m: a thumb→finger vector's weight falls from full at the pinch distance to 0 here
    pinch_weight: float = 20.0        # of a pinch pair's residual, against 1 for a tip
    pair_weight: float = 1.0
    tip_weight: float = 1.0
    pinch_gap: float = 0.001          # m between the robot's distal capsules that a pinch aims at
    regularisation: float = 1e-5      # m² per rad² towards the warm start
    collision_weight: float = 1e4     # of the penalty residual per m inside the margin
    collision_margin: float = 0.002   # m of clearance below which the penalty acts
    max_iterations: int = 15
    tolerance: float = 1e-3           # rad: stop when a step moves no joint further
    hand_length: float = DEFAULT_HAND_LENGTH

    def __post_init__(self) -> None:
        positive = ("pinch_distance", "pinch_weight", "pair_weight", "tip_weight", "collision_weight", "hand_length")
        for name in positive:
            if not getattr(self, name) > 0:
                raise DatabaseError(f"retargeting: {name} must be > 0, got {getattr(self, name)}")
        if not self.pair_range > self.pinch_distance:
            raise DatabaseError("retargeting: pair_range must exceed pinch_distance")
        if self.max_iterations < 1:
            raise DatabaseError("retargeting: max_iterations must be ≥ 1")


def default_geometry(hand_length: float = DEFAULT_HAND_LENGTH) -> HandGeometry:
    """The reference hand scaled to ``hand_length`` (m, wrist to middle fingertip, flat)."""
    ref = HandGeometry.reference()
    return ref.scaled(hand_length / ref.hand_length)


@lru_cache(maxsize=1)
def _robot():
    from synergrasp.robot_hand.model import hand_model

    hand = hand_model()
    palm = hand.base_p[1:].mean(axis=0)
    tips = robot_tips(np.zeros(15), hand)
    return hand, palm, float(tips[2, 0] - palm[0])


def robot_tips(q: np.ndarray, hand=None) -> np.ndarray:
    """Robot fingertips (..., 5, 3) in the hand frame (m) of postures q (..., 15) rad."""
    hand = hand or _robot()[0]
    q = np.asarray(q, dtype=float)
    flat = q.reshape(-1, 15)
    out = np.empty((len(flat), 5, 3))
    jac = np.empty((5, 3, 3))
    for n, row in enumerate(flat):
        tips_nb(np.ascontiguousarray(row), hand.base_R, hand.base_p, hand.lengths, out[n], jac)
    return out.reshape(q.shape[:-1] + (5, 3))


def _rest_frames(directions: np.ndarray, palmar: np.ndarray) -> np.ndarray:
    """Frames (5, 3, 3), columns (finger direction, palmar direction, their cross product)."""
    return np.stack([directions, palmar, np.cross(directions, palmar)], axis=-1)


def _human_frame(geometry: HandGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(the human finger bases (5, 3), the maps (5, 3, 3) of a human base→tip vector to the robot's, the robot bases (5, 3)).

    Each finger's map turns the human finger's rest frame (its direction in the flat hand, the palm
    normal) onto the robot finger's (its direction at zero joints, its flexion direction) and scales
    by the finger lengths' ratio: flat goes to flat, flexion to flexion, splay to abduction. The
    thumb is treated like the others, from its base (the human CMC, the robot's thumb base 6 cm out
    of the palm); its opposition comes from the thumb→finger vectors.
    """
    hand = _robot()[0]
    flat = markers_in_hand(np.zeros(17), geometry)
    bases = flat[BASE_MARKERS_ALL]
    human_dirs = flat[TIP_MARKERS] - bases
    lengths = np.linalg.norm(human_dirs, axis=-1)
    human = _rest_frames(human_dirs / lengths[:, None], np.broadcast_to([0.0, 1.0, 0.0], (5, 3)))
    robot = _rest_frames(hand.base_R[:, :, 0], hand.base_R[:, :, 2])
    maps = np.einsum("fij,fkj->fik", robot, human) * (hand.lengths.sum() / lengths)[:, None, None]
    return bases, maps, hand.base_p


def human_targets(human: np.ndarray, geometry: HandGeometry) -> np.ndarray:
    """The robot fingertip targets (..., 5, 3) in the robot's hand frame (m): each human fingertip
    from its base, mapped by ``_human_frame``, placed at the robot finger's base; human (..., 17) rad."""
    bases, maps, robot_bases = _human_frame(geometry)
    markers = markers_in_hand(np.nan_to_num(np.asarray(human, dtype=float)), geometry)
    return robot_bases + np.einsum("fij,...fj->...fi", maps, markers[..., TIP_MARKERS, :] - bases)


def thumb_finger_distances(human: np.ndarray, geometry: HandGeometry) -> np.ndarray:
    """(..., 4) human thumb tip to index, middle, ring and little tips (m, the human's own size)."""
    tips = markers_in_hand(np.nan_to_num(np.asarray(human, dtype=float)), geometry)[..., TIP_MARKERS, :]
    return np.linalg.norm(tips[..., 1:, :] - tips[..., :1, :], axis=-1)


def _pair_weights(distance: np.ndarray, settings: RetargetSettings) -> np.ndarray:
    """Weights (...) of thumb→finger vectors at human distances (m): pinch_weight for a pinch, then
    pair_weight falling linearly to 0 at ``pair_range`` (far pairs say little of opposition, and a
    thumb that cannot reach its own target must not drag the fingers after it)."""
    ramp = np.clip((settings.pair_range - distance) / (settings.pair_range - settings.pinch_distance), 0.0, 1.0)
    return np.where(distance <= settings.pinch_distance, settings.pinch_weight, settings.pair_weight * ramp)


def retarget(human: np.ndarray, geometry: HandGeometry | None = None, settings: RetargetSettings | None = None,
             chain: bool = False, start: np.ndarray | None = None) -> np.ndarray:
    """Robot postures (N, 15) rad inside the robot's limits for human postures (N, 17) rad (NaN = unmeasured, 0).

    ``chain``: the postures are a trajectory; each solve starts from the previous solution. Else each
    starts from ``start`` (N, 15), by default the joint mapping of its own posture.
    """
    settings = settings or RetargetSettings()
    geometry = geometry or default_geometry(settings.hand_length)
    h = np.atleast_2d(np.asarray(human, dtype=float))
    if h.ndim != 2 or h.shape[1] != 17:
        raise DatabaseError(f"retargeting needs human postures (N, 17), got {h.shape}")
    if np.any(np.isinf(h)):
        raise DatabaseError("retargeting: a human joint angle is infinite")
    h = np.nan_to_num(h)
    hand = _robot()[0]
    tip_target = np.ascontiguousarray(human_targets(h, geometry))
    pair = tip_target[:, 1:] - tip_target[:, :1]
    distance = thumb_finger_distances(h, geometry)
    pinched = distance <= settings.pinch_distance
    touch = 2 * hand.radius + settings.pinch_gap
    norm = np.maximum(np.linalg.norm(pair, axis=-1, keepdims=True), 1e-9)
    pair_target = np.ascontiguousarray(np.where(pinched[..., None], pair / norm * touch, pair))
    w_pair = _pair_weights(distance, settings)
    q_start = np.ascontiguousarray(human_to_robot(h) if start is None else np.atleast_2d(np.asarray(start, dtype=float)))
    out, costs = _solve(q_start, chain, tip_target, pair_target, w_pair, settings)
    if not chain:
        # a pinch has local minima (the thumb passing the wrong side of a curled finger): solve pinches from
        # two more starts, mid-range and thumb mid-range with the fingers open, and keep the lowest cost
        many = np.flatnonzero(pinched.any(axis=1))
        mid = (hand.lower + hand.upper) / 2
        for alternative in (mid, np.where(np.arange(15) < 3, mid, hand.lower)):
            if many.size == 0:
                break
            q_alt, c_alt = _solve(np.ascontiguousarray(np.broadcast_to(alternative, (many.size, 15))), False,
                                  tip_target[many], pair_target[many], w_pair[many], settings)
            better = c_alt < costs[many]
            out[many[better]], costs[many[better]] = q_alt[better], c_alt[better]
    return out


def _solve(q_start, chain, tip_target, pair_target, w_pair, settings):
    hand = _robot()[0]
    out = np.empty((len(tip_target), 15))
    costs = np.empty(len(tip_target))
    cost = Cost(np.full(5, settings.tip_weight), settings.regularisation, settings.collision_weight,
                settings.collision_margin, settings.max_iterations, settings.tolerance)
    robot = RobotHand(hand.lower, hand.upper, hand.base_R, hand.base_p, hand.lengths, hand.radius, hand.palm_contact,
                      hand.palm_centre, hand.palm_half)
    solve_many_nb(q_start, bool(chain), np.ascontiguousarray(tip_target), np.ascontiguousarray(pair_target),
                  np.ascontiguousarray(w_pair), cost, robot, out, costs)
    return out, costs


def map_human(human: np.ndarray, mapping: str = "kinematic", geometry: HandGeometry | None = None,
              settings: RetargetSettings | None = None) -> np.ndarray:
    """Human postures (..., 17) → robot postures (..., 15) by ``mapping`` (kinematic | joint)."""
    if mapping not in MAPPINGS:
        raise DatabaseError(f"unknown mapping {mapping!r}; use kinematic or joint")
    h = np.asarray(human, dtype=float)
    if mapping == "joint":
        return human_to_robot(h)
    return retarget(h.reshape(-1, 17), geometry, settings).reshape(h.shape[:-1] + (15,))


def thumb_share(eigengrasps: np.ndarray, joint_names: list[str]) -> float:
    """The thumb joints' share of the first two eigengrasps' squared norm (0..1)."""
    e = np.asarray(eigengrasps, dtype=float)[:2]
    thumb = np.array([n.startswith("thumb") for n in joint_names])
    return float((e[:, thumb] ** 2).sum() / (e**2).sum())
