"""What real hands and rigs vary beyond the generator's defaults, and the seeds that keep tuning honest.

A session's :class:`Rig` (frozen, JSON-able) replaces the generator's defaults with

- a hand shape (:class:`HandShape`): an overall scale and, on top of it, a length factor per finger
  and per segment and a splay offset per finger (hands differ in proportions, not only in size);
  paper markers 8–12 mm across raised 5–12 mm above the bone axis (the joint's rotation centre lies
  that deep under the marker, so a marker on a flexed knuckle slides over it: the tracker's
  marker-space model is no longer exact);
- a camera pose (:class:`CameraPose`): from overhead to 60° oblique, 0.5–1.2 m from the work area,
  with a short-range depth sensor (valid from 0.28 m);
- a calibration posture that is not perfectly flat (small flexions and abductions) and a table
  whose edges may lie inside the view (the floor shows beyond them).

Seeds. :data:`TUNING_SEEDS` are the only seeds any tuning of the detector or the tracker may look
at; :data:`HELD_OUT_SEEDS` (disjoint) are drawn by the broad benchmark only
(``synergrasp bench track --study broad``). A rig and its session seed come from the same seed, so
a held-out seed gives a hand, a camera and a session no tuning run has seen.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from synergrasp.errors import SynergraspError
from synergrasp.estimation.handmodel import FINGERS, JOINT_NAMES, HandGeometry

#: Seeds tuning may use (detector and tracker settings were chosen on the default sessions and these).
TUNING_SEEDS: tuple[int, ...] = tuple(range(1000, 1100))
#: Seeds only the broad benchmark draws; never used to choose a setting.
HELD_OUT_SEEDS: tuple[int, ...] = tuple(range(7000, 7100))
_SALT = 0xB20AD


@dataclass(frozen=True)
class Variation:
    """Ranges of what varies (m, deg, rad): uniform draws between the pairs' ends."""

    hand_scale: tuple[float, float] = (0.85, 1.15)
    finger_scale: tuple[float, float] = (0.88, 1.12)
    segment_jitter: float = 0.06
    splay_jitter_rad: float = 0.05
    marker_diameter_m: tuple[float, float] = (0.008, 0.012)
    marker_height_m: tuple[float, float] = (0.005, 0.012)
    camera_tilt_deg: tuple[float, float] = (0.0, 60.0)   # from looking straight down
    camera_distance_m: tuple[float, float] = (0.5, 1.2)
    camera_azimuth_deg: tuple[float, float] = (-110.0, -70.0)
    min_depth_m: float = 0.28
    calibration_flex_rad: float = 0.08
    calibration_abd_rad: float = 0.05
    table_front_m: tuple[float, float] = (-0.30, -0.14)   # y of the table's camera-side edge (default −0.55)
    table_left_m: tuple[float, float] = (-0.40, -0.20)    # x of its edge behind the forearm (default −0.50)


@dataclass(frozen=True)
class HandShape:
    """One hand: scale, per-finger (thumb first) and per-segment length factors, splay offsets (rad),
    marker diameter and height above the bone axis (m)."""

    scale: float
    finger_scale: tuple[float, ...]
    segment_scale: tuple[float, ...]
    splay_offset: tuple[float, ...]
    marker_diameter_m: float
    marker_height_m: float

    def geometry(self) -> HandGeometry:
        """The hand model of this shape (lengths in the reference hand's proportions × the factors)."""
        g = HandGeometry.reference().scaled(self.scale)
        seg = np.asarray(self.segment_scale, float).reshape(5, 3) * np.asarray(self.finger_scale, float)[:, None]
        splay = np.asarray(self.splay_offset, float)
        return replace(g, thumb_lengths=g.thumb_lengths * seg[0], lengths=g.lengths * seg[1:],
                       thumb_splay=float(g.thumb_splay + splay[0]), splay=g.splay + splay[1:])


@dataclass(frozen=True)
class CameraPose:
    """Where the camera looks from: tilt from straight down (deg), distance to the work area (m),
    azimuth about the vertical (deg, −90: on the task frame's −Y side)."""

    tilt_deg: float
    distance_m: float
    azimuth_deg: float


@dataclass(frozen=True)
class Rig:
    """One session's hand, camera, calibration posture (17 joints, rad) and table edges (m)."""

    hand: HandShape
    camera: CameraPose
    calibration_joints: tuple[float, ...]
    table_front_m: float
    table_left_m: float
    min_depth_m: float

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Rig":
        try:
            hand = HandShape(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["hand"].items()})
            rest = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k not in ("hand", "camera")}
            return cls(hand=hand, camera=CameraPose(**d["camera"]), **rest)
        except (KeyError, TypeError) as exc:
            raise SynergraspError(f"not a rig record: {exc}") from None


def _rng(seed: int, kind: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([_SALT, kind, int(seed) & 0xFFFFFFFF]))


def draw_hand(seed: int, v: Variation = Variation()) -> HandShape:
    """A hand shape drawn from ``seed``."""
    r = _rng(seed, 1)
    return HandShape(
        scale=float(r.uniform(*v.hand_scale)),
        finger_scale=tuple(float(x) for x in r.uniform(*v.finger_scale, len(FINGERS))),
        segment_scale=tuple(float(x) for x in 1.0 + r.uniform(-1, 1, 15) * v.segment_jitter),
        splay_offset=tuple(float(x) for x in r.uniform(-1, 1, len(FINGERS)) * v.splay_jitter_rad),
        marker_diameter_m=float(r.uniform(*v.marker_diameter_m)),
        marker_height_m=float(r.uniform(*v.marker_height_m)),
    )


def _draw_camera(seed: int, v: Variation = Variation(), tilt_deg: tuple[float, float] | None = None) -> CameraPose:
    """A camera pose drawn from ``seed`` (tilt within ``tilt_deg`` when given, else the full range)."""
    r = _rng(seed, 2)
    lo, hi = tilt_deg or v.camera_tilt_deg
    return CameraPose(float(r.uniform(lo, hi)), float(r.uniform(*v.camera_distance_m)), float(r.uniform(*v.camera_azimuth_deg)))


def _draw_rig(seed: int, hand: HandShape, camera: CameraPose, v: Variation = Variation()) -> Rig:
    """A session's rig: the given hand and camera, a calibration posture and table edges from ``seed``."""
    r = _rng(seed, 3)
    q = np.zeros(len(JOINT_NAMES))
    for i, name in enumerate(JOINT_NAMES):
        if name.endswith("_abd"):
            q[i] = r.uniform(-1, 1) * v.calibration_abd_rad
        elif name.endswith("pip_flex"):
            q[i] = r.uniform(0.0, 1.0) * v.calibration_flex_rad   # a finger cannot over-extend at the PIP
        else:
            # the fingers rest on the table: an MCP barely flexes into it, it may lift off it
            q[i] = r.uniform(-1.0, 0.5) * v.calibration_flex_rad
    return Rig(hand, camera, tuple(float(x) for x in q), float(r.uniform(*v.table_front_m)),
               float(r.uniform(*v.table_left_m)), v.min_depth_m)


#: The broad study's camera conditions: tilt ranges (deg) from straight down.
CAMERA_CONDITIONS: dict[str, tuple[float, float]] = {"overhead": (2.0, 20.0), "mid": (20.0, 40.0), "oblique": (40.0, 60.0)}


def broad_rigs(grasps: list[str], objects: list[str], hands: int = 3,
               seeds: tuple[int, ...] = HELD_OUT_SEEDS) -> list[tuple[str, str, str, str, int, Rig]]:
    """Every grasp type on every object, each with one of ``hands`` hand shapes and one of the
    camera conditions, cycling so that any three sessions in a row see three hands and three
    cameras and every nine see every hand with every camera: (grasp, object, hand name,
    camera name, session seed, rig) per session. Everything is drawn from ``seeds`` (held out)."""
    cams = list(CAMERA_CONDITIONS)
    need = hands + len(cams) + len(grasps) * len(objects)
    if len(seeds) < need:
        raise SynergraspError(f"the broad study needs {need} seeds, got {len(seeds)}")
    shapes = [draw_hand(seeds[i]) for i in range(hands)]
    poses = [_draw_camera(seeds[hands + i], tilt_deg=CAMERA_CONDITIONS[c]) for i, c in enumerate(cams)]
    out = []
    k = 0
    for grasp in grasps:
        for obj in objects:
            h, c = k % hands, (k + k // hands) % len(cams)
            seed = seeds[hands + len(cams) + k]
            out.append((grasp, obj, f"hand_{h + 1}", cams[c], seed, _draw_rig(seed, shapes[h], poses[c])))
            k += 1
    return out
