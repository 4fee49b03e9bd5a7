"""The MuJoCo scene, generated from the kinematic data: LWR 4+ with the DLR/HIT Hand II, table, stand, object.

- Arm: one body per standard-DH frame (body i = DH frame i), a hinge about the parent's z, capsules
  between the joint centres, link masses of the URDF; no arm collisions (the arm never comes near the
  table or the object in a reach; leaving them out keeps the model light).
- Hand: synthesis's palm box (the same collision model the planner used), placed on the flange by
  the mount; each finger a chain from its base transform and its modified-DH rows, with
  capsules for the proximal, medial and distal links; the distal joint is tied 1:1 to the PIP by an
  equality constraint; armature and damping make the light links controllable at the control rate.
- Actuators: torque motors on the 7 arm joints and on the 15 hand joints (abd, mcp, pip), limited to
  the datasheet torques; the controllers compute the torques each step.
- Scene: the table top at z = 0, a thin stand under an object that floats above the table (a sphere
  rests on three nubs on its top, as on a tee), and the
  plan's object as a free body with a density-derived mass and friction (never attached to the hand).

Collision classes: table/stand (contype 1), hand (contype 2, touches the table, the object and
itself), object (touches both). The hand's own contacts are the planner's self-collision model
(synergrasp/robot_hand/self_collision.py), so the simulated fingers stop on each other where the
planned closing stops them: every link against the links of the other fingers, the palm against
the thumb's links and the long fingers' medial and distal links. Left out, as the planner leaves
them out: the long fingers' proximal links against the palm (they are hinged at its edge and
overlap it by design) and a finger's proximal link against its own distal one (MuJoCo already
skips a body against its parent, so the adjacent links).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from synergrasp.checks import check_fields
from synergrasp.errors import RobotError
from synergrasp.robot.arm import ArmModel, load_arm
from synergrasp.hardware import P_TO_HAND, PAD_FRICTION, HandDatasheet, load_hand
from synergrasp.robot.hand import FINGERS, modified_dh
from synergrasp.robot.hand import JOINT_NAMES as HAND_JOINTS

#: A finger's link bodies in the planner's link order (robot_hand/model.py: 3 per finger, from the palm).
_LINK_BODIES = ("proximal", "medial", "distal")

STAND_RADIUS = 0.008
STAND_NUB_RADIUS = 0.003
ARM_LINK_MASSES = (2.35, 2.35, 2.35, 2.35, 2.35, 1.1, 0.25)   # URDF inertials, kg
ARM_RADII = (0.07, 0.07, 0.065, 0.065, 0.06, 0.055, 0.04)


@dataclass(frozen=True)
class SceneSettings:
    """Physical parameters of the simulated scene."""

    timestep: float = 0.001            # s (the 1 kHz control rate)
    solver_iterations: int = 30
    ls_iterations: int = 10
    object_density: float = 300.0      # kg/m³: a hollow plastic or light wooden object
    impratio: float = 10.0             # frictional/normal impedance ratio: stiff friction for grasps
    friction: float = PAD_FRICTION     # sliding friction of the rubber finger pads on the object
    torsional_friction: float = 0.005  # m: a soft finger pad's contact patch resists twisting
    rolling_friction: float = 0.0002   # m: and rolling (condim 6 on the object)
    finger_radius: float = 0.010       # m, synthesis's capsule radius (the links are ≈ 20 mm wide)
    finger_armature: float = 0.002     # kg·m², reflected rotor inertia
    finger_damping: float = 0.02       # N·m·s/rad
    arm_armature: float = 0.2          # kg·m²
    arm_damping: float = 0.5           # N·m·s/rad
    table_size: tuple[float, float] = (1.6, 1.2)   # m, centred under the object
    table_friction: float = 0.8

    def __post_init__(self):
        check_fields(self, RobotError, positive=("timestep", "object_density", "impratio", "friction", "finger_radius", "table_size", "table_friction"),
              non_negative=("torsional_friction", "rolling_friction", "finger_armature", "finger_damping", "arm_armature", "arm_damping"),
              at_least={"solver_iterations": 1, "ls_iterations": 1})


def _fmt(values) -> str:
    return " ".join(f"{float(v):.12g}" for v in np.ravel(values))


def _quat(rot: np.ndarray) -> str:
    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    return _fmt([w, x, y, z])


def _arm_xml(arm: ArmModel, s: SceneSettings, hand_xml: str) -> str:
    """Nested bodies lwr_1 … lwr_7 (DH frames 1..7); returns the XML of body 1 with the hand inside 7."""
    inner = hand_xml
    for i in reversed(range(7)):
        c = np.eye(4)   # Tz(d) Tx(a) Rx(α) Rz(θ₀): the body's pose in its parent at q = 0
        ca, sa = np.cos(arm.alpha[i]), np.sin(arm.alpha[i])
        rz = Rotation.from_euler("z", arm.theta_offset[i]).as_matrix()
        rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
        c[:3, :3] = rz @ rx
        c[:3, 3] = rz @ np.array([arm.a[i], 0.0, arm.d[i]])
        parent_origin = -c[:3, :3].T @ c[:3, 3]          # the joint's centre in this body's frame
        axis = c[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # the parent's z in this body's frame
        length = np.linalg.norm(parent_origin)
        geom = (f'<geom type="capsule" fromto="{_fmt(parent_origin)} 0 0 0" size="{ARM_RADII[i]}" '
                f'mass="{ARM_LINK_MASSES[i]}" class="arm"/>' if length > 1e-9 else
                f'<geom type="sphere" size="{ARM_RADII[i]}" mass="{ARM_LINK_MASSES[i]}" class="arm"/>')
        inner = (
            f'<body name="lwr_{i + 1}" pos="{_fmt(c[:3, 3])}" quat="{_quat(c[:3, :3])}">'
            f'<joint name="a{i + 1}" pos="{_fmt(parent_origin)}" axis="{_fmt(axis)}" '
            f'range="{arm.lower[i]:.12g} {arm.upper[i]:.12g}" armature="{s.arm_armature}" damping="{s.arm_damping}"/>'
            f"{geom}{inner}</body>"
        )
    return inner


def _finger_xml(finger: str, hand: HandDatasheet, s: SceneSettings) -> str:
    """abd → mcp (proximal) → pip (medial) → dip (distal) bodies of one finger, in the palm frame."""
    dh = hand.dh
    frames = [modified_dh(*row) for row in dh]
    lo, hi = hand.mechanical_lower, hand.upper
    j0 = HAND_JOINTS.index(f"{finger}_abd")
    r = s.finger_radius
    m = hand.masses
    tip = frames[4][:3, 3]
    tip_dir = tip / np.linalg.norm(tip)
    links = {
        "mcp": (frames[2][:3, 3], m["proximal"]),
        "pip": (frames[3][:3, 3], m["medial"]),
        "dip": (tip - r * tip_dir, m["distal"]),
    }

    def joint(name, rng):
        return (f'<joint name="{name}" axis="0 0 1" range="{rng[0]:.12g} {rng[1]:.12g}" '
                f'armature="{s.finger_armature}" damping="{s.finger_damping}"/>')

    def link(name):
        end, mass = links[name]
        return f'<geom name="{finger}_{name}_link" type="capsule" fromto="0 0 0 {_fmt(end)}" size="{r}" mass="{mass}" class="hand"/>'

    base = hand.finger_base[finger] @ frames[0]
    dip = (
        f'<body name="{finger}_distal" pos="{_fmt(frames[3][:3, 3])}" quat="{_quat(frames[3][:3, :3])}">'
        f'{joint(f"{finger}_dip", hand.dip_range)}{link("dip")}'
        f'<site name="{finger}_tip" pos="{_fmt(tip)}" size="0.003"/></body>'
    )
    pip = (
        f'<body name="{finger}_medial" pos="{_fmt(frames[2][:3, 3])}" quat="{_quat(frames[2][:3, :3])}">'
        f'{joint(f"{finger}_pip", (lo[j0 + 2], hi[j0 + 2]))}{link("pip")}{dip}</body>'
    )
    mcp = (
        f'<body name="{finger}_proximal" pos="{_fmt(frames[1][:3, 3])}" quat="{_quat(frames[1][:3, :3])}">'
        f'{joint(f"{finger}_mcp", (lo[j0 + 1], hi[j0 + 1]))}{link("mcp")}{pip}</body>'
    )
    return (
        f'<body name="{finger}_base" pos="{_fmt(base[:3, 3])}" quat="{_quat(base[:3, :3])}">'
        f'<inertial pos="0 0 0" mass="0.01" diaginertia="2e-6 2e-6 2e-6"/>'
        f'{joint(f"{finger}_abd", (lo[j0], hi[j0]))}{mcp}</body>'
    )


def _hand_xml(hand: HandDatasheet, mount: np.ndarray, s: SceneSettings) -> str:
    """The hand body (the hand frame, on the flange by the mount): synthesis's palm box, then the
    fingers in the palm frame p."""
    from synergrasp.robot_hand.model import hand_model

    palm = hand_model()
    fingers = "".join(_finger_xml(f, hand, s) for f in FINGERS)
    return (
        f'<body name="hand" pos="{_fmt(mount[:3, 3])}" quat="{_quat(mount[:3, :3])}">'
        f'<site name="hand_frame" size="0.004"/>'
        f'<geom name="palm_box" type="box" pos="{_fmt(palm.palm_centre)}" size="{_fmt(palm.palm_half)}" '
        f'mass="{hand.masses["palm"]}" class="hand"/>'
        f'<site name="palm_centre" pos="{_fmt(palm.palm_contact)}" size="0.004"/>'
        f'<body name="palm" quat="{_quat(P_TO_HAND)}">{fingers}</body></body>'
    )


def _hand_excludes() -> str:
    """The hand's body pairs whose contacts the planner's self-collision model leaves out (the
    module docstring), read from it: the links it does not check against the palm (``PALM_LINKS``)
    and, as it checks no pair within a finger, each finger's proximal link against its distal one."""
    from synergrasp.robot_hand.self_collision import PALM_LINKS

    off_palm = [f"{FINGERS[i // 3]}_{_LINK_BODIES[i % 3]}" for i in range(3 * len(FINGERS)) if i not in PALM_LINKS]
    return ("".join(f'<exclude body1="hand" body2="{b}"/>' for b in off_palm)
            + "".join(f'<exclude body1="{f}_proximal" body2="{f}_distal"/>' for f in FINGERS))


def _stand_xml(centre: np.ndarray, bottom: float, sphere_radius: float | None) -> str:
    """A static stand from the table to the object's underside. Under a sphere, its top carries three
    nubs just inside the stand's rim (within the planner's stand cylinder, so nothing sticks out for
    a finger to catch on), 120° apart, that the sphere rests on, as on a golf tee: a sphere on a
    flat 16 mm disc would be balanced on one point and roll away at the least touch."""
    x, y = centre[0], centre[1]
    if sphere_radius is None:
        return (f'<geom name="stand" type="cylinder" pos="{_fmt([x, y, bottom / 2])}" '
                f'size="{STAND_RADIUS} {bottom / 2}" class="static" rgba="0.5 0.5 0.5 1"/>')
    r = STAND_NUB_RADIUS
    rho = STAND_RADIUS - r
    top = centre[2] - np.sqrt((sphere_radius + r) ** 2 - rho ** 2)     # the nubs' centres touch the sphere
    nubs = "".join(
        f'<geom name="stand_nub{k}" type="sphere" pos="{_fmt([x + rho * np.cos(a), y + rho * np.sin(a), top])}" '
        f'size="{r}" class="static" rgba="0.5 0.5 0.5 1"/>'
        for k, a in enumerate(np.radians([90.0, 210.0, 330.0])))
    return (f'<geom name="stand" type="cylinder" pos="{_fmt([x, y, top / 2])}" size="{STAND_RADIUS} {top / 2}" '
            f'class="static" rgba="0.5 0.5 0.5 1"/>{nubs}')


#: The object kinds the simulation models (MuJoCo primitives; a mesh as its convex parts).
SIMULATED_KINDS = ("sphere", "cylinder", "box", "mesh")


def _mesh_parts(obj: dict, s: SceneSettings) -> tuple[str, list[str], float]:
    """A mesh object as MuJoCo assets and geoms: its CoACD convex parts (robot/convex.py), each a
    geom whose density makes the body's mass the mesh's own volume × ``object_density`` (the parts'
    hulls hold a little more than the mesh). Returns (assets, geom attribute strings, bottom z)."""
    import hashlib

    import trimesh

    from synergrasp.robot.convex import convex_parts
    from synergrasp.synthesis.objects import load_mesh

    path = obj.get("file", "")
    try:
        data = open(path, "rb").read()
    except OSError:
        raise RobotError(f"the plan's mesh file {path!r} cannot be read") from None
    if obj.get("sha256") and hashlib.sha256(data).hexdigest() != obj["sha256"]:
        raise RobotError(f"the plan's mesh file {path!r} changed since it was planned (its sha256 differs)")
    mesh = load_mesh(path)
    sha = hashlib.sha256(data).hexdigest()
    parts = convex_parts(sha, mesh.mesh.vertices, mesh.mesh.faces)
    hull_volume = sum(trimesh.Trimesh(v, f).convex_hull.volume for v, f in parts)
    density = s.object_density * mesh.volume / hull_volume   # the mesh's own volume, holes too
    assets = "".join(f'<mesh name="object_part{k}" vertex="{_fmt(v)}" face="{" ".join(str(int(i)) for i in f.ravel())}"/>'
                     for k, (v, f) in enumerate(parts))
    geoms = [f'type="mesh" mesh="object_part{k}" density="{density:.12g}"' for k in range(len(parts))]
    return assets, geoms, float(np.asarray(obj["centre"], dtype=float)[2] - mesh.mesh.extents[2] / 2)


def _object_xml(obj: dict, s: SceneSettings) -> tuple[str, str, str]:
    """The free object body, if it floats above the table a stand under it (static), and the
    object's assets (a mesh's parts)."""
    centre = np.asarray(obj["centre"], dtype=float)
    kind = obj["kind"]
    assets = ""
    if kind == "mesh":
        assets, geoms, bottom = _mesh_parts(obj, s)
    elif kind == "sphere":
        r = float(obj["radius"])
        geom, bottom = f'type="sphere" size="{r}"', centre[2] - r
    elif kind == "cylinder":
        r, h = float(obj["radius"]), float(obj["height"])
        geom, bottom = f'type="cylinder" size="{r} {h / 2}"', centre[2] - h / 2
    elif kind == "box":
        size = np.asarray(obj["size"], dtype=float)
        geom, bottom = f'type="box" size="{_fmt(size / 2)}"', centre[2] - size[2] / 2
    if kind in ("sphere", "cylinder", "box"):
        geoms = [f'{geom} density="{s.object_density}"']
    elif kind != "mesh":
        raise RobotError(f"the simulation has no model of a {kind!r} object ({', '.join(SIMULATED_KINDS)} only)")
    if bottom < -1e-6:
        raise RobotError(f"the object reaches below the table (bottom z = {bottom:.4f} m)")
    body = (
        f'<body name="object" pos="{_fmt(centre)}"><freejoint name="object_free"/>'
        + "".join(f'<geom name="{"object" if k == 0 else f"object_{k}"}" {g} condim="6" '
                  f'friction="{s.friction} {s.torsional_friction} {s.rolling_friction}" contype="1" conaffinity="3" '
                  f'rgba="0.9 0.4 0.1 1"/>' for k, g in enumerate(geoms))
        + "</body>"
    )
    stand = ""
    if bottom > 1e-3:
        stand = _stand_xml(centre, bottom, float(obj["radius"]) if kind == "sphere" else None)
    return body, stand, assets


def build_mjcf(obj: dict, robot_base_world: np.ndarray, mount: np.ndarray, settings: SceneSettings | None = None,
               arm: ArmModel | None = None, hand: HandDatasheet | None = None, servo: bool = False) -> str:
    """The scene as MJCF text.

    obj: the plan's object dict (kind, radius/height/size, centre in the world, m);
    robot_base_world: (4, 4) the arm's base in the world; mount: (4, 4) hand frame in the flange frame.
    servo: the actuators are PD servos that MuJoCo evaluates every step, force = ctrl − kp·q − kd·q̇
    clamped to the same torque limits, their gains (biasprm[1:3] = −kp, −kd) set by the caller
    (robot/rollout.py); otherwise torque motors (the executor computes the torques).
    """
    s = settings or SceneSettings()
    arm = arm or load_arm()
    hand = hand or load_hand()
    obj_body, stand, assets = _object_xml(obj, s)
    tx, ty = s.table_size
    centre = np.asarray(obj["centre"], dtype=float)
    table_centre = [(centre[0] + robot_base_world[0, 3]) / 2, (centre[1] + robot_base_world[1, 3]) / 2, -0.02]
    arm_xml = _arm_xml(arm, s, _hand_xml(hand, mount, s))
    def actuator(name: str, joint: str, limit: float) -> str:
        if servo:
            return (f'<general name="{name}" joint="{joint}" ctrllimited="false" biastype="affine" gainprm="1" biasprm="0 -1 0" '
                    f'forcerange="{-limit} {limit}"/>')
        return f'<motor name="{name}" joint="{joint}" ctrlrange="{-limit} {limit}"/>'

    motors = "".join(actuator(f"m_a{i + 1}", f"a{i + 1}", arm.effort_limit[i]) for i in range(7)) + "".join(
        actuator(f"m_{n}", n, hand.effort[k]) for k, n in enumerate(HAND_JOINTS))
    couplings = "".join(
        f'<joint joint1="{f}_dip" joint2="{f}_pip" polycoef="0 1 0 0 0" solref="0.004 1"/>' for f in FINGERS
    )
    return f"""<mujoco model="synergrasp_lwr4plus_dlr_hit_ii">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{s.timestep}" iterations="{s.solver_iterations}" ls_iterations="{s.ls_iterations}"
          integrator="implicitfast" cone="elliptic" impratio="{s.impratio}"/>
  <default>
    <motor ctrllimited="true"/>
    <default class="arm"><geom contype="0" conaffinity="0" rgba="0.9 0.5 0.1 1"/></default>
    <default class="hand"><geom contype="2" conaffinity="3" condim="4" friction="{s.friction} {s.torsional_friction} {s.rolling_friction}" rgba="0.3 0.3 0.35 1"/></default>
    <default class="static"><geom contype="1" conaffinity="0" friction="{s.table_friction} 0.005 0.0001"/></default>
  </default>
  <asset>{assets}</asset>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    <geom name="table" type="box" pos="{_fmt(table_centre)}" size="{tx / 2} {ty / 2} 0.02" class="static" rgba="0.8 0.8 0.75 1"/>
    {stand}
    <body name="lwr_base" pos="{_fmt(robot_base_world[:3, 3])}" quat="{_quat(robot_base_world[:3, :3])}">
      <geom type="cylinder" pos="0 0 0.055" size="0.07 0.055" mass="2.0" class="arm"/>
      {arm_xml}
    </body>
    {obj_body}
  </worldbody>
  <contact>{_hand_excludes()}</contact>
  <equality>{couplings}</equality>
  <actuator>{motors}</actuator>
</mujoco>
"""


def build_model(obj: dict, robot_base_world: np.ndarray, mount: np.ndarray, settings: SceneSettings | None = None):
    """Compile the scene into a ``mujoco.MjModel``."""
    import mujoco

    return mujoco.MjModel.from_xml_string(build_mjcf(obj, robot_base_world, mount, settings))
