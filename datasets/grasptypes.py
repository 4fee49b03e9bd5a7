"""The grasp-type catalogue: for each grasp type and object, the human posture and wrist pose.

Nothing here is a table of angles per object. A grasp type says how the hand meets the object
(which hand point goes where, with which hand orientation) and how each finger closes; the
object's own geometry (its analytic signed distance, :mod:`synergrasp.synthesis.objects`) then
decides where each finger stops, as a real hand closing on it would:

- ``power``: semi-pronated hand (fingers forward, palm towards the object, thumb up), the palm
  against the object's side, every finger and the thumb wrapping until they touch.
- ``tridigital``: the same approach with the palm held off the object; thumb, index and middle
  close on it with their distal segments, ring and little curl loosely.
- ``lateral``: palm down, the fingers curled; the object sits against the radial (thumb) side of
  the index's middle phalanx near its top, and the thumb closes onto it.

Each finger closes along a straight path in its joints from an open posture to a closed one, in two
stages (all its joints, then only the distal ones once the proximal bone touches), and stops just
before its skin (:mod:`synergrasp.datasets.handskin`) would enter the object, its stand or the
table. The preshape is a point part-way along the same paths, so it never touches the object.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from synergrasp.datasets.handskin import PART_FOREARM, HandSkin, bone_radii, finger_axes, skin
from synergrasp.errors import SynergraspError
from synergrasp.estimation.handmodel import FINGERS, JOINT_LIMITS, JOINT_NAMES, HandGeometry, clip_joints, markers_in_hand
from synergrasp.rotations import rpy_to_matrix
from synergrasp.synthesis.objects import Scene, catalogue_scene

GRASP_TYPES: tuple[str, ...] = ("power", "tridigital", "lateral")

#: Joint indices of each finger (JOINT_NAMES order) and which of them are "distal" (second stage).
FINGER_JOINTS: dict[str, list[int]] = {
    "thumb": [0, 1, 2, 3, 4],
    **{f: [JOINT_NAMES.index(f"{f}_mcp_flex"), JOINT_NAMES.index(f"{f}_mcp_abd"), JOINT_NAMES.index(f"{f}_pip_flex")]
       for f in FINGERS[1:]},
}
_DISTAL = {"thumb": [2, 4], **{f: [JOINT_NAMES.index(f"{f}_pip_flex")] for f in FINGERS[1:]}}


def _posture(thumb, index, middle, ring, little) -> np.ndarray:
    """A (17,) posture from per-finger tuples: thumb (cmc_flex, cmc_abd, mcp_flex, mcp_abd, ip),
    long fingers (mcp_flex, mcp_abd, pip_flex)."""
    return np.array(list(thumb) + list(index) + list(middle) + list(ring) + list(little), dtype=float)


@dataclass(frozen=True)
class GraspStyle:
    """How one grasp type meets an object (hand frame, m and rad).

    rpy: hand orientation in the world at the grasp (before the per-trial jitter); objects lower
    than ``low_object_m`` are approached from above (palm down) with ``rpy_low``.
    open, closed: (17,) the ends of every finger's closing path; ``via`` (17,) an optional waypoint
    between them (the thumb swings in the hand plane before it flexes).
    reach: per finger, the fraction of its path it may travel (1 = until contact or the end).
    palm_gap: the object's near surface stands this far off the hand's contact point (m).
    preshape_fraction: where on the path the preshape sits, as a fraction of the grasp's travel.
    """

    name: str
    rpy: tuple[float, float, float]
    open: np.ndarray
    closed: np.ndarray
    via: np.ndarray | None = None
    reach: dict[str, float] = field(default_factory=lambda: {f: 1.0 for f in FINGERS})
    palm_gap: float = 0.0
    preshape_fraction: float = 0.4
    rpy_low: tuple[float, float, float] = (-np.pi / 2, 0.0, 0.0)
    low_object_m: float = 0.08


_OPEN = ((0.0, 0.10, 0.05), (0.0, 0.0, 0.05), (0.0, -0.08, 0.05), (0.0, -0.15, 0.05))
STYLES: dict[str, GraspStyle] = {
    "power": GraspStyle(
        "power",
        rpy=(0.0, 0.0, 0.0),
        open=_posture((-0.2, 0.35, 0.0, 0.0, 0.05), *_OPEN),
        via=_posture((-0.2, -0.45, 0.1, -0.1, 0.1), *_OPEN),
        closed=_posture((1.1, -0.45, 0.9, -0.2, 1.2), (1.55, 0.0, 1.75), (1.55, 0.0, 1.75), (1.55, 0.0, 1.75), (1.55, 0.0, 1.75)),
    ),
    "tridigital": GraspStyle(
        "tridigital",
        rpy=(0.0, 0.0, 0.0),
        open=_posture((0.3, 0.35, 0.0, 0.0, 0.0), *_OPEN),
        via=_posture((0.4, -0.25, 0.1, 0.0, 0.1), *_OPEN),
        closed=_posture((1.2, -0.3, 0.6, 0.0, 0.7), (1.3, -0.05, 1.4), (1.3, 0.0, 1.4), (1.2, -0.05, 1.4), (1.2, -0.1, 1.4)),
        reach={"thumb": 1.0, "index": 1.0, "middle": 1.0, "ring": 0.55, "little": 0.55},
        palm_gap=0.02,
    ),
    "lateral": GraspStyle(
        "lateral",
        rpy=(-np.pi / 2, 0.0, 0.0),
        open=_posture((0.1, 0.45, 0.0, 0.0, 0.0), (0.3, 0.0, 0.4), (0.3, 0.0, 0.4), (0.3, 0.0, 0.4), (0.3, 0.0, 0.4)),
        closed=_posture((0.55, -0.45, 0.5, 0.0, 0.9), (1.35, 0.0, 1.6), (1.4, 0.0, 1.6), (1.45, 0.0, 1.6), (1.5, 0.0, 1.6)),
        preshape_fraction=0.5,
        low_object_m=0.0,
    ),
}


@dataclass(frozen=True)
class GraspTarget:
    """One grasp of one object by one hand.

    posture: (17,) rad at the grasp; preshape: (17,) rad, the open hand before closing.
    wrist_object: (4, 4) the hand frame in the object frame (world axes, origin at the object's centre).
    contacts: finger → whether it touches the object (or its stand) at the grasp.
    """

    grasp_type: str
    object: str
    posture: np.ndarray
    preshape: np.ndarray
    wrist_object: np.ndarray
    contacts: dict[str, bool]


def _object_distance(points: np.ndarray, scene: Scene) -> np.ndarray:
    """Signed distance (...,) m of world points (..., 3) to the nearest of the scene's solids."""
    d = np.full(points.shape[:-1], np.inf)
    for solid in scene.solids():
        d = np.minimum(d, solid.signed_distance(points))
    return d


def _scene_clearance(points: np.ndarray, scene: Scene) -> np.ndarray:
    """Distance (...,) m of world points (..., 3) to the solids and the table (z = 0)."""
    return np.minimum(points[..., 2], _object_distance(points, scene))


class _Closer:
    """Closes fingers of one hand at one wrist pose against one scene."""

    def __init__(self, geometry: HandGeometry, skin_dims: HandSkin, wrist: np.ndarray, scene: Scene, steps: int = 64):
        self.geometry, self.skin, self.wrist, self.scene, self.steps = geometry, skin_dims, wrist, scene, steps
        self.radii = bone_radii(skin_dims)

    def _clearance(self, postures: np.ndarray, finger: int) -> np.ndarray:
        """(N, 3) clearance of the finger's 3 bones for N postures (m; negative = penetrating)."""
        axes = finger_axes(postures, self.geometry, self.skin)[:, 3 * finger:3 * finger + 3]
        world = axes @ self.wrist[:3, :3].T + self.wrist[:3, 3]
        return _scene_clearance(world, self.scene).min(axis=-1) - self.radii[3 * finger:3 * finger + 3]

    def _sweep(self, q: np.ndarray, joints: list[int], target: np.ndarray, finger: int) -> tuple[np.ndarray, np.ndarray]:
        """Move ``joints`` of q from their value to ``target`` until just before penetration."""
        s = np.linspace(0.0, 1.0, self.steps)
        path = np.repeat(q[None], self.steps, axis=0)
        path[:, joints] = q[joints] + s[:, None] * (target - q[joints])
        clear = self._clearance(path, finger)
        bad = np.nonzero(clear.min(axis=1) < 0.0)[0]
        k = self.steps - 1 if bad.size == 0 else max(bad[0] - 1, 0)
        return path[k], clear[k]

    def close(self, style: GraspStyle) -> tuple[np.ndarray, dict[str, bool]]:
        """Each finger sweeps all its joints together (the thumb along ``via`` then ``closed``) until
        its skin would enter the scene; when only its first bone touches, its distal joints go on.
        A thumb that touches nothing is then put onto the object."""
        q = style.open.copy()
        for f, finger in enumerate(FINGERS):
            joints = FINGER_JOINTS[finger]
            stops = [style.closed] if style.via is None else [style.via, style.closed]
            for k, stop in enumerate(stops):
                end = stop[joints] if k < len(stops) - 1 else q[joints] + style.reach[finger] * (stop[joints] - q[joints])
                q, clear = self._sweep(q, joints, end, f)
                if clear.min() < 0.003:
                    break
            if clear[0] < 0.003 and clear[1:].min() >= 0.003:
                distal = _DISTAL[finger]
                q, clear = self._sweep(q, distal, style.closed[distal], f)
        if not self.touching(q, 0):
            q = self._thumb_onto_object(q, style)
        return q, {finger: self.touching(q, f) for f, finger in enumerate(FINGERS)}

    def touching(self, q: np.ndarray, finger: int, tolerance: float = 0.004) -> bool:
        """Whether the finger's skin is within ``tolerance`` m of the object or its stand."""
        axes = finger_axes(q, self.geometry, self.skin)[3 * finger:3 * finger + 3]
        world = axes @ self.wrist[:3, :3].T + self.wrist[:3, 3]
        near = _object_distance(world, self.scene).min(axis=-1) - self.radii[3 * finger:3 * finger + 3]
        return bool(near.min() < tolerance)

    def _thumb_onto_object(self, q: np.ndarray, style: GraspStyle) -> np.ndarray:
        """The thumb posture nearest the style's closed thumb that puts its distal bone on the object
        without any thumb bone entering the scene (a grid over the thumb's joints); q unchanged if none."""
        lo, hi = JOINT_LIMITS[:5, 0], JOINT_LIMITS[:5, 1]
        grid = np.stack(np.meshgrid(
            np.linspace(lo[0], hi[0], 12), np.linspace(lo[1], hi[1], 12), np.linspace(0.0, 0.9, 4),
            [0.0], np.linspace(0.0, 1.2, 4), indexing="ij"), -1).reshape(-1, 5)
        cand = np.repeat(q[None], len(grid), axis=0)
        cand[:, :5] = grid
        clear = self._clearance(cand, 0)
        axes = finger_axes(cand, self.geometry, self.skin)[:, 2] @ self.wrist[:3, :3].T + self.wrist[:3, 3]
        pad = _object_distance(axes, self.scene).min(axis=-1) - self.radii[2]
        ok = (clear.min(axis=1) >= 0.0) & (pad < 0.003)
        if not ok.any():
            return q
        cost = np.abs(grid - style.closed[:5]).sum(axis=1)
        return cand[np.nonzero(ok)[0][np.argmin(cost[ok])]]

    def clear_fraction(self, start: np.ndarray, end: np.ndarray, fraction: float) -> float:
        """The largest f ≤ fraction such that start + f·(end − start) keeps every finger out of the scene."""
        fs = np.linspace(fraction, 0.0, 9)
        path = start[None] + fs[:, None] * (end - start)[None]
        ok = np.ones(len(fs), bool)
        for f in range(len(FINGERS)):
            ok &= self._clearance(path, f).min(axis=1) >= 0.0
        return float(fs[np.argmax(ok)]) if ok.any() else 0.0


def _hand_contact_point(style: GraspStyle, geometry: HandGeometry, skin_dims: HandSkin,
                        object_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The hand point (3,) that meets the object and the direction (3,) from it to the object, hand frame.

    A power grasp puts the palm on the object with its centre just short of the finger bases, so
    the proximal phalanges wrap it whatever its size.
    """
    palm_x = geometry.mcp[1, 0]
    t = skin_dims.palm_thickness
    if style.name == "power":
        x = max(0.5 * palm_x, palm_x - 0.3 * object_radius)
        return np.array([x, t, 0.0]), np.array([0.0, 1.0, 0.0])
    if style.name == "tridigital":
        reach = 0.3 * geometry.lengths[1].sum()
        return np.array([palm_x + reach, t + style.palm_gap, 0.5 * geometry.mcp[0, 2]]), np.array([0.0, 1.0, 0.0])
    # lateral: the radial side of the curled index's middle phalanx.
    m = markers_in_hand(style.closed, geometry)
    mid = 0.5 * (m[6] + m[7])
    return mid + np.array([0.0, skin_dims.finger_radius[1], skin_dims.finger_radius[1]]), np.array([0.0, 0.0, 1.0])


def _contact_height(style: GraspStyle, scene: Scene) -> float:
    target = scene.target
    if style.name == "lateral":
        return max(target.bottom, target.top - 0.02)
    return float(target.centre[2])


def grasp_target(
    grasp_type: str,
    object_name: str,
    geometry: HandGeometry,
    skin_dims: HandSkin | None = None,
    rng: np.random.Generator | None = None,
    jitter_m: float = 0.004,
    jitter_rad: float = 0.06,
) -> GraspTarget:
    """The grasp of ``object_name`` (catalogue, default placement) of type ``grasp_type``.

    geometry: the subject's hand; skin_dims: its skin (default: the reference skin scaled like the
    hand, by the ratio of hand lengths). rng: when given, the wrist pose is jittered by up
    to ``jitter_m`` along the object's surface and ``jitter_rad`` in orientation (trial-to-trial
    variation), and the fingers close on the object from there.
    """
    if grasp_type not in STYLES:
        raise SynergraspError(f"unknown grasp type {grasp_type!r}; the catalogue has {', '.join(GRASP_TYPES)}")
    scene = catalogue_scene(object_name)
    style = STYLES[grasp_type]
    if skin_dims is None:
        skin_dims = HandSkin().scaled(_hand_scale_of(geometry))
    from_above = scene.target.top < style.low_object_m
    rot = rpy_to_matrix(np.array(style.rpy_low if from_above else style.rpy))
    shift = np.zeros(3)
    if rng is not None:
        rot = rpy_to_matrix(rng.uniform(-jitter_rad, jitter_rad, 3)) @ rot
        shift = rng.uniform(-jitter_m, jitter_m, 3)
    contact_hand, towards = _hand_contact_point(style, geometry, skin_dims, scene.target.radius)
    n_world = rot @ towards
    shift -= (shift @ n_world) * n_world  # slide along the surface only: never into the object
    centre = scene.target.centre
    probe = np.array([centre[0], centre[1], _contact_height(style, scene)]) - n_world
    surface = scene.target.closest_point(probe)
    wrist = np.eye(4)
    wrist[:3, :3] = rot
    wrist[:3, 3] = surface - rot @ contact_hand + shift
    for _ in range(4):
        closer = _Closer(geometry, skin_dims, wrist, scene)
        posture, contacts = closer.close(style)
        low = _lowest_skin_point(posture, geometry, skin_dims, wrist)
        if low >= 0.003:
            break
        wrist[2, 3] += 0.003 - low
    posture = clip_joints(posture)
    fraction = closer.clear_fraction(style.open, posture, style.preshape_fraction)
    preshape = clip_joints(style.open + fraction * (posture - style.open))
    wrist_object = wrist.copy()
    wrist_object[:3, 3] -= centre
    return GraspTarget(grasp_type, object_name, posture, preshape, wrist_object, contacts)


def _lowest_skin_point(posture: np.ndarray, geometry: HandGeometry, skin_dims: HandSkin, wrist: np.ndarray) -> float:
    """Lowest z (m) of the hand's skin (not the forearm) in the world."""
    prim = skin(posture, geometry, skin_dims).transformed(wrist)
    hand = prim.parts != PART_FOREARM
    z = prim.capsules[hand, :, 2] - prim.radii[hand, None]
    return float(min(z.min(), prim.triangles[..., 2].min()))


def _hand_scale_of(geometry: HandGeometry) -> float:
    """The hand's size relative to the reference hand (ratio of hand lengths)."""
    return geometry.hand_length / HandGeometry.reference().hand_length
