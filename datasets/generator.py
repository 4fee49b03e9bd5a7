"""Synthetic reach-and-grasp sessions with known truth.

A session (defaults: 640×480 at 30 fps, 4.5 s): a camera 0.7–0.9 m from the table looking down at
it at 50–62°, a textured table, floor and walls, the object (on its stand for the balls), optionally
a blue distractor box or cup, and the subject's right hand (size 0.85–1.15 of the reference hand,
skin tone per subject) carrying the 21 blue paper markers. The motion:

1. calibration: the hand flat on the table, palm down, fingers forward, all joints zero — by
   definition the task frame's rpy (−90°, 0, 0), wrist above the task origin — held
   ``calibration_s`` (≥ 1 s);
2. reach: a minimum-jerk wrist path (position lerp plus a lift, orientation slerp) to the grasp
   pose of the grasp-type catalogue, the joints preshaping from zero on the way;
3. closing from the preshape to the grasp posture, minimum-jerk;
4. hold.

Colour frames show shadows (the solids' and the hand's, on the table) and motion blur (the hand
averaged over ``exposure_s``; depth stays sharp). Frames are rendered by
:mod:`synergrasp.datasets.render` and written on a background thread.

Everything random (camera pose, placements, lighting, noise) comes from one numpy Generator seeded
by the spec, so a spec gives the same session every time. The truth (docs/formats.md; see
:mod:`synergrasp.datasets.truth`) is written beside the MCAP.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterator, Literal

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.datasets.grasptypes import GRASP_TYPES, grasp_target
from synergrasp.datasets.handskin import PART_FOREARM, HandSkin, skin
from synergrasp.datasets.render import FrameRenderer
from synergrasp.datasets.scene import Surface, render_static
from synergrasp.datasets.sensor import SensorFields, SensorModel, apply_sensor
from synergrasp.datasets.truth import truth_path, truth_table, write_truth
from synergrasp.datasets.variation import CameraPose, Rig
from synergrasp.errors import SynergraspError
from synergrasp.estimation.handmodel import FINGER_MARKERS, FINGERS, JOINT_NAMES, N_MARKERS, HandGeometry
from synergrasp.rotations import matrix_to_rpy, pose_matrix
from synergrasp.synthesis.objects import CATALOGUE, Box, Cylinder, Sphere, catalogue_scene

HAND_SCALE_RANGE = (0.85, 1.15)
#: Skin albedo (linear RGB in [0, 1]) from light to dark; a subject's tone lies between them.
SKIN_LIGHT = np.array([0.88, 0.68, 0.57])
SKIN_DARK = np.array([0.42, 0.28, 0.20])
#: Albedo of the named objects (none of them blue); unknown names get a grey.
OBJECT_COLORS = {
    "ball": (0.85, 0.30, 0.12), "tennis_ball": (0.78, 0.85, 0.22), "cylinder": (0.30, 0.62, 0.32),
    "can": (0.75, 0.75, 0.72), "bottle": (0.35, 0.55, 0.40), "box": (0.66, 0.50, 0.33), "cube": (0.80, 0.20, 0.22),
}
STAND_COLOR = (0.55, 0.55, 0.58)
_SUBJECT_SALT = 0x5EB7EC7


@dataclass
class SessionSpec:
    """One session to generate.

    hand_scale: None draws it from the subject (0.85–1.15, the same for every session of that
    subject). marker_dropout: each marker is left out of the colour image with this probability
    per frame (visible = False). hidden_finger: this finger's markers are left out for
    ``GeneratorSettings.hidden_finger_s`` during the reach. rig: a hand, camera, calibration
    posture and table of :mod:`synergrasp.datasets.variation` in place of the defaults (its hand's
    scale replaces ``hand_scale``).
    """

    subject: int
    object: str
    grasp_type: str
    trial: int
    seed: int
    hand_scale: float | None = None
    distractors: bool = True
    marker_dropout: float = 0.0
    hidden_finger: str | None = None
    rig: Rig | None = None

    @property
    def name(self) -> str:
        return f"s{self.subject:02d}_{self.object}_{self.grasp_type}_t{self.trial:02d}"


@dataclass(frozen=True)
class GeneratorSettings:
    """Image, timing, scene, lighting and sensor settings of generated sessions (m, s, deg)."""

    width: int = 640
    height: int = 480
    fps: float = 30.0
    fx: float = 570.3          # Xtion at 640×480; scaled with the width
    fy: float = 570.3
    calibration_s: float = 1.2
    reach_s: float = 1.5
    close_s: float = 0.6
    hold_s: float = 1.2
    reach_lift_m: float = 0.06
    camera_distance_m: tuple[float, float] = (0.72, 0.90)
    camera_elevation_deg: tuple[float, float] = (50.0, 62.0)
    camera_azimuth_deg: tuple[float, float] = (-102.0, -78.0)  # −90: on the task frame's −Y side
    camera_roll_deg: float = 2.0
    look_at: tuple[float, float, float] = (0.15, 0.06, 0.04)
    look_at_jitter_m: float = 0.03
    object_at: tuple[float, float] = (0.30, 0.12)
    object_jitter_m: float = 0.02
    ambient: float = 0.45
    light_drift: float = 0.04       # amplitude of the slow global gain drift
    light_step: float = 0.08        # largest mid-session gain change
    white_balance: float = 0.03     # per-channel gain spread per session
    hidden_finger_s: float = 0.5
    exposure_s: float = 0.01        # colour motion blur: the hand seen over this exposure (0: none)
    marker_rgb: tuple[float, float, float] = (0.10, 0.28, 0.86)
    distractor_rgb: tuple[float, float, float] = (0.12, 0.30, 0.82)
    start_stamp_ns: int = 1_700_000_000_000_000_000
    compression: Literal["lz4", "zstd", "none"] | None = None  # None: the writer's default (capture/writer.py)
    skin: HandSkin = field(default_factory=HandSkin)
    sensor: SensorModel = field(default_factory=SensorModel)

    def __post_init__(self):
        check_fields(self, SynergraspError, positive=("fps", "fx", "fy", "calibration_s", "reach_s", "close_s", "hold_s", "camera_distance_m"),
              non_negative=("reach_lift_m", "camera_roll_deg", "look_at_jitter_m", "object_jitter_m", "light_drift", "light_step",
                            "white_balance", "hidden_finger_s", "exposure_s"),
              fractions=("ambient",), intervals=("camera_distance_m", "camera_elevation_deg", "camera_azimuth_deg"),
              at_least={"width": 1, "height": 1})

    @property
    def duration_s(self) -> float:
        return self.calibration_s + self.reach_s + self.close_s + self.hold_s

    @property
    def frames(self) -> int:
        return int(round(self.duration_s * self.fps))

    def intrinsics(self):
        from synergrasp.capture.camera import Intrinsics

        k = self.width / 640.0
        return Intrinsics(self.width, self.height, self.fx * k, self.fy * k, (self.width - 1) / 2, (self.height - 1) / 2)


@dataclass
class GeneratedSession:
    name: str
    mcap: Path
    truth: Path
    frames: int = 0


def subject_traits(subject: int) -> tuple[float, np.ndarray]:
    """A subject's own hand scale (0.85–1.15) and skin albedo (3,), the same in every session."""
    rng = np.random.default_rng([_SUBJECT_SALT, int(subject)])
    scale = rng.uniform(*HAND_SCALE_RANGE)
    tone = rng.uniform(0.0, 1.0)
    albedo = SKIN_LIGHT + tone * (SKIN_DARK - SKIN_LIGHT) + rng.uniform(-0.03, 0.03, 3)
    return float(scale), np.clip(albedo, 0.0, 1.0)


def _session_rng(spec: SessionSpec) -> np.random.Generator:
    words = [spec.seed, spec.subject, spec.trial, zlib.crc32(spec.object.encode()), zlib.crc32(spec.grasp_type.encode())]
    return np.random.default_rng(np.random.SeedSequence([int(w) & 0xFFFFFFFF for w in words]))


def _min_jerk(x: np.ndarray) -> np.ndarray:
    """The minimum-jerk profile 10x³ − 15x⁴ + 6x⁵ of x clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def _camera_pose(settings: GeneratorSettings, rng: np.random.Generator, given: CameraPose | None = None) -> np.ndarray:
    """(4, 4) camera → task transform of a camera looking at the work area from above its −Y side
    (distance, elevation and azimuth from ``given`` when it is given; the same draws either way)."""
    look = np.asarray(settings.look_at) + rng.uniform(-1, 1, 3) * settings.look_at_jitter_m
    dist = rng.uniform(*settings.camera_distance_m)
    el, az = np.radians(rng.uniform(*settings.camera_elevation_deg)), np.radians(rng.uniform(*settings.camera_azimuth_deg))
    if given is not None:
        dist, el, az = given.distance_m, np.radians(90.0 - given.tilt_deg), np.radians(given.azimuth_deg)
    pos = look + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    z = (look - pos) / dist
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    roll = np.radians(rng.uniform(-1, 1) * settings.camera_roll_deg)
    x, y = np.cos(roll) * x + np.sin(roll) * y, -np.sin(roll) * x + np.cos(roll) * y
    out = np.eye(4)
    out[:3, :3] = np.stack([x, y, z], axis=1)
    out[:3, 3] = pos
    return out


def _surface(solid, albedo, texture="speckle") -> Surface:
    if isinstance(solid, Sphere):
        return Surface("sphere", (solid.centre, solid.radius_m), albedo, texture)
    if isinstance(solid, Cylinder):
        return Surface("cylinder", (solid.centre, solid.radius_m, solid.height), albedo, texture)
    if isinstance(solid, Box):
        return Surface("box", (solid.centre, solid.size), albedo, texture)
    raise SynergraspError(f"the renderer cannot draw a {solid.kind}")


def _room(edges: tuple[float, float] | None = None) -> list[Surface]:
    """Table (top at z = 0; by default 1.3 × 1.1 m around the work area, else with its camera-side
    edge at y = ``edges[0]`` and its edge behind the forearm at x = ``edges[1]``), floor and walls."""
    centre, size = (0.15, 0.0, -0.015), (1.3, 1.1, 0.03)
    if edges is not None:
        (front, left), (x1, y1) = edges, (0.80, 0.55)
        centre, size = (0.5 * (left + x1), 0.5 * (front + y1), -0.015), (x1 - left, y1 - front, 0.03)
    return [
        Surface("box", (centre, size), (0.62, 0.45, 0.30), "wood"),
        Surface("plane", ((0.0, 0.0, 1.0), -0.74), (0.55, 0.55, 0.52), "tiles"),
        Surface("plane", ((0.0, -1.0, 0.0), -1.4), (0.80, 0.78, 0.70), "wall"),
        Surface("plane", ((-1.0, 0.0, 0.0), -1.6), (0.74, 0.76, 0.72), "wall"),
        Surface("plane", ((1.0, 0.0, 0.0), -1.3), (0.74, 0.76, 0.72), "wall"),
    ]


def _distractor(rng: np.random.Generator, settings: GeneratorSettings, object_xy: np.ndarray) -> Surface:
    """A blue box or cup on the table, behind the object or on the camera's side, clear of the reach."""
    if rng.random() < 0.5:
        xy = np.array([rng.uniform(0.10, 0.45), object_xy[1] + rng.uniform(0.14, 0.22)])
    else:
        xy = np.array([rng.uniform(-0.05, 0.40), rng.uniform(-0.30, -0.18)])
    if rng.random() < 0.5:
        size = np.array([rng.uniform(0.04, 0.07), rng.uniform(0.04, 0.07), rng.uniform(0.03, 0.06)])
        return _surface(Box(size, [xy[0], xy[1], size[2] / 2]), settings.distractor_rgb)
    h = rng.uniform(0.07, 0.10)
    return _surface(Cylinder(rng.uniform(0.03, 0.04), h, [xy[0], xy[1], h / 2]), settings.distractor_rgb)


def _gain(t: np.ndarray, settings: GeneratorSettings, rng: np.random.Generator) -> np.ndarray:
    """(N, 3) per-frame, per-channel lighting gain: white balance × slow drift × a possible step."""
    wb = 1.0 + rng.uniform(-1, 1, 3) * settings.white_balance
    period, phase = rng.uniform(2.0, 5.0), rng.uniform(0, 2 * np.pi)
    drift = 1.0 + settings.light_drift * np.sin(2 * np.pi * t / period + phase)
    step = rng.uniform(-1, 1) * settings.light_step * (rng.random() < 0.5)
    t_step = rng.uniform(0.3, 0.8) * t[-1] if len(t) else 0.0
    change = 1.0 + step / (1.0 + np.exp(-(t - t_step) / 0.08))
    return (drift * change)[:, None] * wb[None, :]


@dataclass
class Motion:
    """The hand's path through a session: calibration hold, minimum-jerk reach with preshaping,
    closing, hold. ``at(t)`` gives hand poses in the task frame (N, 4, 4) and joints (N, 17)."""

    start: np.ndarray      # (4, 4) calibration pose of the hand in the task frame
    goal: np.ndarray       # (4, 4) grasp pose
    preshape: np.ndarray   # (17,)
    posture: np.ndarray    # (17,)
    t_reach: float
    reach_s: float
    close_s: float
    lift_m: float
    rest: np.ndarray = field(default_factory=lambda: np.zeros(len(JOINT_NAMES)))  # (17,) calibration posture

    @property
    def phases(self) -> dict:
        t_close = self.t_reach + self.reach_s
        return {"calibration_end_s": self.t_reach, "reach_end_s": t_close, "close_end_s": t_close + self.close_s}

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from scipy.spatial.transform import Rotation, Slerp

        t = np.asarray(t, float)
        tau = np.clip((t - self.t_reach) / self.reach_s, 0.0, 1.0)
        s = _min_jerk(tau)
        pos = self.start[:3, 3] + s[:, None] * (self.goal[:3, 3] - self.start[:3, 3])
        pos[:, 2] += self.lift_m * 16.0 * tau**2 * (1.0 - tau) ** 2
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([self.start[:3, :3], self.goal[:3, :3]])))
        poses = np.repeat(np.eye(4)[None], len(t), axis=0)
        poses[:, :3, :3] = slerp(s).as_matrix()
        poses[:, :3, 3] = pos
        # preshaping starts a little after the wrist and is done before it arrives
        pre = self.rest + _min_jerk((tau - 0.1) / 0.8)[:, None] * (self.preshape - self.rest)
        close = _min_jerk((t - self.t_reach - self.reach_s) / self.close_s)[:, None]
        return poses, pre + close * (self.posture - self.preshape)


def _motion(spec: SessionSpec, settings: GeneratorSettings, geometry: HandGeometry, skin_dims: HandSkin,
            object_centre: np.ndarray, rng: np.random.Generator):
    """The session's motion (the reach lasts ±8 % of its nominal time, from the rig's calibration
    posture when it has one) and its grasp target."""
    grasp = grasp_target(spec.grasp_type, spec.object, geometry, skin_dims, rng)
    goal = grasp.wrist_object.copy()
    goal[:3, 3] += object_centre
    start = pose_matrix([0.0, 0.0, skin_dims.palm_thickness], [-np.pi / 2, 0.0, 0.0])
    motion = Motion(start, goal, grasp.preshape, grasp.posture, settings.calibration_s,
                    settings.reach_s * rng.uniform(0.92, 1.08), settings.close_s, settings.reach_lift_m)
    if spec.rig is not None:
        motion = replace(motion, rest=np.asarray(spec.rig.calibration_joints, float))
    return motion, grasp


def _drawn_markers(spec: SessionSpec, settings: GeneratorSettings, t: np.ndarray, phases: dict,
                   rng: np.random.Generator) -> tuple[np.ndarray, dict | None]:
    """(N, 21) bool: which markers are painted in each frame (dropout and the hidden finger)."""
    drawn = rng.random((len(t), N_MARKERS)) >= spec.marker_dropout
    hidden = None
    if spec.hidden_finger is not None:
        if spec.hidden_finger not in FINGERS:
            raise SynergraspError(f"unknown finger {spec.hidden_finger!r}; choose one of {', '.join(FINGERS)}")
        lo = phases["calibration_end_s"]
        hi = max(lo, phases["close_end_s"] - settings.hidden_finger_s)
        start = rng.uniform(lo, hi)
        window = (t >= start) & (t < start + settings.hidden_finger_s)
        drawn[np.ix_(window, FINGER_MARKERS[spec.hidden_finger])] = False
        hidden = {"finger": spec.hidden_finger, "start_s": float(start), "end_s": float(start + settings.hidden_finger_s)}
    return drawn, hidden


def _check(spec: SessionSpec) -> None:
    if spec.object not in CATALOGUE:
        raise SynergraspError(f"unknown object {spec.object!r}; the catalogue has {', '.join(CATALOGUE)}")
    if spec.grasp_type not in GRASP_TYPES:
        raise SynergraspError(f"unknown grasp type {spec.grasp_type!r}; choose from {', '.join(GRASP_TYPES)}")
    if not 0.0 <= spec.marker_dropout < 1.0:
        raise SynergraspError(f"marker_dropout must be in [0, 1), got {spec.marker_dropout}")
    if spec.hand_scale is not None and not 0.5 <= spec.hand_scale <= 1.5:
        raise SynergraspError(f"hand_scale must be in [0.5, 1.5], got {spec.hand_scale}")


class _Background:
    """Runs ``func(*args)`` calls in order on one worker thread, so file writing overlaps rendering
    (the render kernels release the GIL). An error in the worker is raised on exit."""

    DEPTH = 3

    def __init__(self, func):
        import queue
        import threading

        self._func = func
        self._queue: queue.Queue = queue.Queue(maxsize=self.DEPTH)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._func(*item)
                except BaseException as exc:  # handed to the caller on exit
                    self._error = exc

    def __call__(self, *args) -> None:
        if self._error is not None:
            raise self._error
        self._queue.put(args)

    def __enter__(self) -> "_Background":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self._queue.put(None)
        self._thread.join()
        if exc_type is None and self._error is not None:
            raise self._error


def generate_session(spec: SessionSpec, out_dir, settings: GeneratorSettings | None = None) -> GeneratedSession:
    """Render one session into ``out_dir``: ``<name>.mcap`` and ``<name>.truth.parquet``."""
    from synergrasp.capture.writer import SessionWriter

    settings = settings or GeneratorSettings()
    _check(spec)
    if settings.calibration_s < 1.0:
        raise SynergraspError(f"the calibration posture must be held at least 1 s, got {settings.calibration_s}")
    rng = _session_rng(spec)
    scale, skin_albedo = subject_traits(spec.subject)
    if spec.hand_scale is not None:
        scale = float(spec.hand_scale)
    rig = spec.rig
    geometry = HandGeometry.reference().scaled(scale)
    skin_dims = settings.skin.scaled(scale)
    sensor = settings.sensor
    room = _room()
    if rig is not None:
        scale = rig.hand.scale
        geometry = rig.hand.geometry()
        skin_dims = replace(settings.skin.scaled(scale), marker_radius=0.5 * rig.hand.marker_diameter_m,
                            marker_height=rig.hand.marker_height_m)
        sensor = replace(sensor, min_depth_m=rig.min_depth_m)
        room = _room((rig.table_front_m, rig.table_left_m))
    k = settings.intrinsics()

    task_from_camera = _camera_pose(settings, rng, None if rig is None else rig.camera)
    camera_from_task = np.linalg.inv(task_from_camera)
    object_xy = np.asarray(settings.object_at) + rng.uniform(-1, 1, 2) * settings.object_jitter_m
    base = catalogue_scene(spec.object)
    scene = base.moved_to([object_xy[0], object_xy[1], base.target.centre[2]])
    surfaces = room + [_surface(scene.target, OBJECT_COLORS.get(spec.object, (0.6, 0.6, 0.6)))]
    surfaces += [_surface(s, STAND_COLOR) for s in scene.obstacles]
    if spec.distractors:
        surfaces.append(_distractor(rng, settings, object_xy))
    light_task = np.array([-0.3, -0.5, 1.0]) / np.linalg.norm([-0.3, -0.5, 1.0])
    static_color, static_depth, table_xy = render_static(
        surfaces, task_from_camera, k.width, k.height, k.fx, k.fy, k.cx, k.cy, light_task, settings.ambient, rng)

    motion, grasp = _motion(spec, settings, geometry, skin_dims, scene.target.centre, rng)
    n = settings.frames
    t = np.arange(n) / settings.fps
    phases = {**motion.phases, "end_s": n / settings.fps}
    poses_task, joints = motion.at(t)
    poses_cam = camera_from_task @ poses_task
    states = np.concatenate([poses_cam[:, :3, 3], matrix_to_rpy(poses_cam[:, :3, :3]), joints], axis=1)
    drawn, hidden = _drawn_markers(spec, settings, t, phases, rng)
    gain = _gain(t, settings, rng)
    fields = SensorFields.draw(sensor, k.width, k.height, rng)

    prims = skin(joints, geometry, skin_dims).transformed(poses_cam)
    uv = k.project(prims.markers)
    skin_rgb = np.repeat((255.0 * skin_albedo)[None], len(prims.radii), axis=0)
    skin_rgb[prims.parts == PART_FOREARM] *= 0.92
    palm_rgb = np.repeat((255.0 * skin_albedo)[None], prims.triangles.shape[1], axis=0)
    renderer = FrameRenderer(static_color, static_depth, (k.fx, k.fy, k.cx, k.cy), camera_from_task[:3, :3] @ light_task,
                             settings.ambient, skin_rgb, palm_rgb, 255.0 * np.asarray(settings.marker_rgb),
                             skin_dims.marker_radius, table_xy, task_from_camera)
    # Motion blur where the hand moves more than half a pixel during the exposure.
    moving = np.zeros(n, bool)
    if settings.exposure_s > 0:
        poses_b, joints_b = motion.at(t - settings.exposure_s)
        prims_b = skin(joints_b, geometry, skin_dims).transformed(camera_from_task @ poses_b)
        moving = np.abs(k.project(prims_b.markers) - uv).max(axis=(1, 2)) > 0.5
    visible = np.zeros((n, N_MARKERS), bool)
    # Output frames cycle through a pool larger than the writer's queue, so none is reused unwritten.
    pool = [(np.empty_like(static_color), np.empty_like(static_depth)) for _ in range(_Background.DEPTH + 2)]

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    mcap = out_dir / f"{spec.name}.mcap"
    metadata = {"subject": str(spec.subject), "object": spec.object, "grasp_type": spec.grasp_type,
                "trial": str(spec.trial), "source": "synergrasp.datasets.generator",
                "object_description": json.dumps(scene.target.to_dict())}
    options = {} if settings.compression is None else {"compression": settings.compression}
    period_ns = 1e9 / settings.fps
    with SessionWriter(mcap, k, metadata=metadata, **options) as session, _Background(session.write) as write:
        for i in range(n):
            earlier = prims_b[i] if moving[i] else None
            color, depth, visible[i] = renderer.render(prims[i], drawn[i], earlier)
            out_color, out_depth = apply_sensor(color, depth, sensor, fields, gain[i], k.fx, rng,
                                                *pool[i % len(pool)])
            write(settings.start_stamp_ns + int(round(i * period_ns)), out_color, out_depth)

    meta = {
        "subject": str(spec.subject), "object": spec.object, "grasp_type": spec.grasp_type, "trial": str(spec.trial),
        "seed": int(spec.seed), "hand_scale": scale, "fps": settings.fps,
        "task_from_camera": task_from_camera.tolist(),
        "object_centre_task": scene.target.centre.tolist(),
        "grasp_wrist_task": {"xyz": poses_task[-1, :3, 3].tolist(), "rpy": matrix_to_rpy(poses_task[-1, :3, :3]).tolist()},
        "grasp_posture": grasp.posture.tolist(), "grasp_contacts": grasp.contacts,
        "intrinsics": {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy},
        "phases": phases, "marker_dropout": spec.marker_dropout, "hidden_finger": hidden,
        "distractors": spec.distractors,
        "dip_ratio": np.asarray(geometry.dip_ratio, float).tolist(),
    }
    if rig is not None:
        meta["rig"] = rig.to_dict()
    truth = truth_path(mcap)
    write_truth(truth, truth_table(t, states[:, :6], joints, prims.markers, visible), meta)
    return GeneratedSession(spec.name, mcap, truth, n)


def study_specs(subjects: int, objects: list[str], grasps: list[str], trials: int, seed: int) -> list[SessionSpec]:
    """Every subject × object × grasp type × trial as one spec.

    Hand scales spread over 0.85–1.15 (stratified, then shuffled over the subjects, from ``seed``);
    each session's seed derives from ``seed`` and its place in the study.
    """
    if subjects < 1 or trials < 1:
        raise SynergraspError(f"need at least one subject and one trial, got subjects={subjects}, trials={trials}")
    if not objects or not grasps:
        raise SynergraspError("need at least one object and one grasp type")
    for name in objects:
        _check(SessionSpec(1, name, GRASP_TYPES[0], 1, 0))
    for name in grasps:
        _check(SessionSpec(1, objects[0], name, 1, 0))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 0x57D]))
    lo, hi = HAND_SCALE_RANGE
    scales = lo + (np.arange(subjects) + rng.uniform(0.0, 1.0, subjects)) / subjects * (hi - lo)
    scales = rng.permutation(scales)
    specs = []
    for s in range(1, subjects + 1):
        for obj in objects:
            for grasp in grasps:
                for trial in range(1, trials + 1):
                    words = [int(seed) & 0xFFFFFFFF, s, zlib.crc32(obj.encode()), zlib.crc32(grasp.encode()), trial]
                    session_seed = int(np.random.SeedSequence(words).generate_state(1)[0])
                    specs.append(SessionSpec(s, obj, grasp, trial, session_seed, hand_scale=round(float(scales[s - 1]), 4)))
    return specs


def with_robustness(spec: SessionSpec, dropout: float = 0.3, finger: str = "index") -> SessionSpec:
    """The same session with markers dropped per frame and one finger hidden (the tracker's benchmark)."""
    return replace(spec, marker_dropout=dropout, hidden_finger=finger)


def _generate_job(job: tuple) -> GeneratedSession:
    spec, out_dir, settings = job
    return generate_session(spec, out_dir, settings)


def iter_generate(specs: list[SessionSpec], out_dir, settings: GeneratorSettings | None = None,
                  workers: int = 1) -> Iterator[GeneratedSession]:
    """Generate sessions into ``out_dir`` (in ``workers`` processes), yielding each in spec order."""
    if workers < 1:
        raise SynergraspError(f"workers must be at least 1, got {workers}")
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    jobs = [(spec, out_dir, settings) for spec in specs]
    if workers == 1 or len(jobs) <= 1:
        yield from map(_generate_job, jobs)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=multiprocessing.get_context("spawn")) as pool:
        yield from pool.map(_generate_job, jobs)
