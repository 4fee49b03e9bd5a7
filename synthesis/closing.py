"""The closing-finger command: from the preshape, the fingers flex together until they touch or are stopped.

1. Opposition: the thumb first turns its abduction towards the angle whose flexion plane passes
   through the object's core (:func:`_opposition_abduction`), as far as it is free to.
2. Closing, all five fingers together (the thumb included), in rounds: each finger advances its
   ``mcp`` and ``pip`` joints by ``step`` rad towards their upper limits (the distal joint follows
   ``pip``). A blocked step is bisected, so a link stops where it first touches the object or an
   obstacle (clearance 0: nothing interpenetrates the object) or would interpenetrate another finger,
   the palm or the table by more than the tolerance. A proximal link touching the object stops the
   ``mcp``; ``pip`` goes on alone (the distal links wrap on), as an underactuated finger would; a
   medial or distal link touching stops the finger. A finger held up by another finger, the palm
   or the table waits and goes on when that finger has moved away; closing ends when a round moves
   nothing.

A link touches when its clearance to the object is within ``contact_distance`` (1 mm). The closing
runs compiled (_closing_kernels.py) for every scene packed for the kernels; :func:`_close` is its numpy path.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import SynthesisError
from synergrasp.robot_hand.model import FINGERS, LINK_NAMES, HandModel
from synergrasp.synthesis._closing_kernels import PROBES, Placement, clearances_nb, close_nb, contact_points_nb
from synergrasp.synthesis.collisions import CollisionSettings, check, segment_clearance
from synergrasp.synthesis.objects import Scene, Solid, pack_solids


@dataclass(frozen=True)
class ClosingSettings:
    contact_distance: float = 0.001   # m: a link this close to the object touches it
    step: float = 0.05                # rad: every moving joint advances this much per round
    max_steps: int = 64               # rounds (enough for the whole joint range at ``step``)
    bisections: int = 10              # refinement of a blocked step (step / 2**bisections ≈ 0.003°)
    oppose_thumb: bool = True         # first turn the thumb's abduction to face the object
    collision: CollisionSettings = field(default_factory=CollisionSettings)

    def __post_init__(self):
        check_fields(self, SynthesisError, positive=("contact_distance", "step"), at_least={"max_steps": 1, "bisections": 0})


@dataclass
class ClosingResult:
    q: np.ndarray               # (15,) closed posture, rad
    link_clearance: np.ndarray  # (15,) clearance of each link to the object (m)
    palm_clearance: float       # palm box to the object (m)
    contacts: list[dict]        # [{link, point (world, on the object's surface), normal (object's outward)}]


class _Clearances:
    """Clearances of one hand placement: (target (15,), obstacles (15,), other (15,), palm to target)."""

    def __init__(self, hand: HandModel, scene: Scene, R: np.ndarray, t: np.ndarray):
        self.hand, self.scene, self.R, self.t = hand, scene, np.ascontiguousarray(R), np.ascontiguousarray(t)
        self.compiled = True    # every solid, a mesh too (its distance field), is packed for the kernels
        if self.compiled:
            self.target = pack_solids([scene.target])
            self.obstacles = pack_solids(scene.obstacles)
            self.seg, self.contacts, self.normals = np.empty((15, 2, 3)), np.empty((11, 3)), np.empty((11, 3))
            #: what the closing kernels read of this placement
            self.placement = Placement(self.R, self.t, hand.base_R, hand.base_p, hand.lengths, hand.radius,
                                       hand.palm_contact, hand.palm_centre, hand.palm_half, hand.palm_samples,
                                       self.target, self.obstacles, self.seg, self.contacts, self.normals)

    def __call__(self, q: np.ndarray, finger: int = -1):
        """Clearances at posture q; with ``finger`` ≥ 0 only that finger's links are exact (others +inf),
        and the palm's is +inf on the compiled path."""
        h = self.hand
        if not self.compiled:
            pose = h.forward_placed(q, self.R, self.t)
            seg = self.seg = pose.segments[0]
            target = segment_clearance(self.scene.target, seg[:, 0], seg[:, 1]) - h.radius
            obst = np.full(15, np.inf)
            for s in self.scene.obstacles:
                obst = np.minimum(obst, segment_clearance(s, seg[:, 0], seg[:, 1]) - h.radius)
            # the links against the stand are ``obst`` above; this check gives the rest (fingers, palm,
            # table: scene-independent) and the palm's clearance to the target alone (palm contacts)
            rep = check(h, pose, Scene(self.scene.name, self.scene.target, ()))
            return target, obst, rep.link_other[0], float(rep.palm_solid[0])
        out = np.empty((3, 15))
        palm = clearances_nb(q, self.placement, finger, out)
        return out[0], out[1], out[2], palm


def _blocked_links(clear, links, tol) -> tuple[np.ndarray, np.ndarray]:
    """Masks over ``links``: touching the object or an obstacle; interpenetrating the rest beyond ``tol``."""
    target, obst, other, _ = clear
    return (target[links] <= 0.0) | (obst[links] <= 0.0), other[links] < -tol


def _advance(q, finger, joints, goal, step, measure, settings):
    """Move ``joints`` of ``finger`` from q towards ``goal`` by at most ``step`` rad each, until blocked.

    Returns (posture, touching links, links blocked by the hand or the table): the furthest free
    posture on the way (found by bisection when the full step is blocked) and the links that block
    the next bit of motion.
    """
    # the links these joints move: all three for abd and mcp, the medial and distal for pip alone
    first = 1 if np.all(joints % 3 == 2) else 0
    links = np.arange(3 * finger + first, 3 * finger + 3)
    target = q[joints] + np.clip(goal - q[joints], -step, step)

    def at(s):
        out = q.copy()
        out[joints] = q[joints] + s * (target - q[joints])
        return out

    tol = settings.collision.tolerance
    touch, other = _blocked_links(measure(at(1.0), finger), links, tol)
    if not (touch.any() or other.any()):
        return at(1.0), links[:0], links[:0]
    free, stop = 0.0, 1.0
    for _ in range(settings.bisections):
        mid = 0.5 * (free + stop)
        t_mid, o_mid = _blocked_links(measure(at(mid), finger), links, tol)
        if t_mid.any() or o_mid.any():
            stop, touch, other = mid, t_mid, o_mid
        else:
            free = mid
    return at(free), links[touch], links[other]


def _opposition_abduction(hand: HandModel, target: Solid, R: np.ndarray, t: np.ndarray) -> float:
    """The thumb abduction (rad, within its limits) whose flexion plane passes through the object's core.

    The core is the object's surface point nearest the thumb base pushed inwards along the normal by
    the object's radius (a sphere's centre, the point on a cylinder's axis level with the thumb).
    Abduction turns the finger direction u = cos(a)·x_b + sin(a)·y_b about the palmar axis z_b; the
    plane spanned by u and z_b holds the core c (thumb-base frame) where tan(a) = (c·y_b)/(c·x_b).
    """
    base = R @ hand.base_p[0] + t
    surface = target.closest_point(base[None])[0]
    core = surface - target.radius * target.normal(surface[None])[0]
    c = R.T @ (core - t) - hand.base_p[0]
    xb, yb = hand.base_R[0][:, 0], hand.base_R[0][:, 1]
    return float(np.clip(np.arctan2(c @ yb, c @ xb), hand.lower[0], hand.upper[0]))


def close_hand(hand: HandModel, scene: Scene, q0: np.ndarray, R: np.ndarray, t: np.ndarray,
               settings: ClosingSettings = ClosingSettings()) -> ClosingResult:
    """Close every finger from the preshape q0 (15,) with the hand at rotation R (3, 3), origin t (3,)."""
    measure = _Clearances(hand, scene, R, t)
    q = hand.clamp(q0).copy()
    goal = _opposition_abduction(hand, scene.target, R, t) if settings.oppose_thumb else np.nan
    if measure.compiled:
        q = close_nb(q, hand.upper, goal, measure.placement, np.empty((3, 15)), settings.step, settings.max_steps,
                     settings.bisections, settings.collision.tolerance)
    else:
        q = _close(hand, q, goal, measure, settings)
    target, _, _, palm = measure(q)
    contacts = _contacts(hand, scene, measure.seg, measure.R, measure.t, target, palm, settings.contact_distance,
                         measure.target if measure.compiled else None)
    return ClosingResult(q, target, palm, contacts)


def _close(hand: HandModel, q: np.ndarray, goal: float, measure, settings: ClosingSettings) -> np.ndarray:
    """The closing of the module docstring for any scene (meshes); ``_closing_kernels.close_nb`` is the same
    compiled for analytic ones (tests hold them equal)."""
    if not np.isnan(goal):
        goal = np.array([goal])
        for _ in range(settings.max_steps):
            q, touch, other = _advance(q, 0, np.array([0]), goal, settings.step, measure, settings)
            if len(touch) or len(other) or abs(q[0] - goal[0]) < 1e-12:
                break
    # the joints each finger still drives: mcp and pip, then pip alone once the proximal link touches
    moving = [np.array([3 * f + 1, 3 * f + 2]) for f in range(len(FINGERS))]
    for _ in range(settings.max_steps):
        before = q.copy()
        for f, joints in enumerate(moving):
            if not len(joints):
                continue
            q, touch, _ = _advance(q, f, joints, hand.upper[joints], settings.step, measure, settings)
            if len(touch):
                # the object stops the proximal link's mcp, or the whole finger at a medial or distal link
                moving[f] = joints[1:] if np.all(touch == 3 * f) and len(joints) == 2 else joints[:0]
            elif np.all(q[joints] >= hand.upper[joints]):
                moving[f] = joints[:0]
            # blocked by another finger, the palm or the table: wait, that finger may move on
        if np.array_equal(q, before):
            break
    return q


def _contacts(hand, scene, seg, R, t, target, palm, distance, packed=None) -> list[dict]:
    """The touching links' contacts: the object's surface point nearest each link axis, and its normal.
    seg: (15, 2, 3) the links' axes (world) as the last clearances saw them; R, t: the hand's placement;
    packed: the target as a compiled solid (analytic scenes), None for the numpy path."""
    links = np.flatnonzero(target <= distance)
    names = [LINK_NAMES[k] for k in links]
    palm_points = (R @ hand.palm_samples.T).T + t if palm <= distance else np.empty((0, 3))
    if len(palm_points):
        names.append("palm")
    if not names:
        return []
    if packed is not None:
        surface, g = contact_points_nb(seg, links, palm_points, packed[0])
    else:
        s = np.linspace(0.0, 1.0, PROBES)[None, :, None]
        probes = [seg[links, 0][:, None, :] + s * (seg[links, 1] - seg[links, 0])[:, None, :]]
        if len(palm_points):
            probes.append(palm_points[None])
        nearest = np.concatenate([p[np.arange(len(p)), np.argmin(scene.target.signed_distance(p), axis=1)]
                                  for p in probes if len(p)])
        d, g = scene.target.sdf_and_gradient(nearest)
        surface = nearest - d[:, None] * g
    return [{"link": n, "point": p.tolist(), "normal": v.tolist()} for n, p, v in zip(names, surface, g)]


