"""A URDF of the DLR/HIT Hand II, written from the datasheet (:func:`synergrasp.hardware.load_hand`).

For tools that read robots as URDF (dex-retargeting, pinocchio, yourdfpy); the project's own models
(the capsule hand of synergrasp/robot_hand, the MuJoCo scene in mjcf.py) are built from the same facts.

- ``hand``: the root link, the hand frame (X along the fingers, Y out of the palm, Z towards the
  thumb; origin at the flange), carrying the hand model's palm box and the palm's mass;
- per finger ``{f}_base`` → ``{f}_proximal`` → ``{f}_medial`` → ``{f}_distal`` → ``{f}_tip``,
  by revolute joints ``{f}_abd``, ``{f}_mcp``, ``{f}_pip``, ``{f}_dip`` about their frames' z axes
  and a fixed joint to the tip frame: the finger's base transform in the datasheet palm frame p
  (placed in the hand frame by :data:`synergrasp.hardware.P_TO_HAND`), then its modified-DH rows
  (``Rx(α) Tx(a) Rz(θ₀ + q) Tz(d)``: at q = 0 each joint's origin is that row's transform,
  robot/hand.py's :func:`modified_dh`), as in mjcf.py;
- ``{f}_dip`` mimics ``{f}_pip`` (multiplier 1, offset 0): the coupled distal joint;
- limits: the 15 actuated joints at the planner's limits (the datasheet's ranges with mcp and pip
  raised to its software lower limits, what the controller executes), the distal joints at the
  datasheet's DIP range; efforts from the datasheet, one velocity limit;
- geometry: URDF has no capsule, so each link's 10 mm capsule is a cylinder with a sphere at each
  end (collision and visual alike); masses from the datasheet, inertias of solid cylinders (box for
  the palm).

Lengths m, angles rad, masses kg.
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from scipy.spatial.transform import Rotation

from synergrasp.atomic import atomic_path
from synergrasp.hardware import HAND_JOINT_NAMES, P_TO_HAND, HandDatasheet, load_hand
from synergrasp.robot.hand import FINGERS, modified_dh
from synergrasp.robot_hand.model import hand_model

ROBOT_NAME = "dlr_hit_hand_ii"
ROOT_LINK = "hand"
LINK_SUFFIXES = ("base", "proximal", "medial", "distal", "tip")


def tip_link(finger: str) -> str:
    """The name of a finger's fingertip link (the end of its distal link)."""
    return f"{finger}_tip"


def _origin(transform: np.ndarray) -> str:
    xyz = " ".join(f"{v + 0.0:.12g}" for v in transform[:3, 3])
    rpy = " ".join(f"{v + 0.0:.12g}" for v in Rotation.from_matrix(transform[:3, :3]).as_euler("xyz"))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _along(end: np.ndarray) -> np.ndarray:
    """The transform (4, 4) whose z axis runs from the origin to ``end`` (3,), origin at its midpoint; its
    x axis is horizontal (no z component), so its roll-pitch-yaw is never at the pitch of ±90° where it is not unique."""
    z = end / np.linalg.norm(end)
    x = np.cross([0.0, 0.0, 1.0], z)
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    t = np.eye(4)
    t[:3, :3] = np.stack([x, np.cross(z, x), z], axis=-1)
    t[:3, 3] = end / 2
    return t


def _capsule(end: np.ndarray, radius: float) -> str:
    """Visual and collision elements of a capsule from the link's origin to ``end`` (3,)."""
    body = f'{_origin(_along(end))}<geometry><cylinder radius="{radius:.12g}" length="{np.linalg.norm(end):.12g}"/></geometry>'
    parts = [body]
    for point in (np.zeros(3), end):
        cap = np.eye(4)
        cap[:3, 3] = point
        parts.append(f'{_origin(cap)}<geometry><sphere radius="{radius:.12g}"/></geometry>')
    return "".join(f"<visual>{p}</visual><collision>{p}</collision>" for p in parts)


def _inertial(mass: float, centre: np.ndarray, inertia: np.ndarray, rotation: np.ndarray | None = None) -> str:
    t = np.eye(4)
    t[:3, 3] = centre
    if rotation is not None:
        t[:3, :3] = rotation
    ixx, iyy, izz = inertia
    return (f'<inertial>{_origin(t)}<mass value="{mass:.12g}"/>'
            f'<inertia ixx="{ixx:.12g}" ixy="0" ixz="0" iyy="{iyy:.12g}" iyz="0" izz="{izz:.12g}"/></inertial>')


def _link_xml(name: str, end: np.ndarray | None, mass: float, radius: float) -> str:
    if end is None:
        return f"<link name={quoteattr(name)}/>"
    length = float(np.linalg.norm(end))
    along = _along(end)
    side = mass * (3 * radius**2 + length**2) / 12
    inertial = _inertial(mass, along[:3, 3], np.array([side, side, mass * radius**2 / 2]), along[:3, :3])
    return f"<link name={quoteattr(name)}>{inertial}{_capsule(end, radius)}</link>"


def _joint_xml(name: str, kind: str, parent: str, child: str, origin: np.ndarray, limits=None, effort=0.0,
               velocity=0.0, mimic: str | None = None) -> str:
    body = f"{_origin(origin)}<parent link={quoteattr(parent)}/><child link={quoteattr(child)}/>"
    if kind == "revolute":
        body += (f'<axis xyz="0 0 1"/><limit lower="{limits[0]:.12g}" upper="{limits[1]:.12g}" '
                 f'effort="{effort:.12g}" velocity="{velocity:.12g}"/>')
    if mimic is not None:
        body += f'<mimic joint={quoteattr(mimic)} multiplier="1" offset="0"/>'
    return f"<joint name={quoteattr(name)} type={quoteattr(kind)}>{body}</joint>"


def _finger_xml(finger: str, hand: HandDatasheet, lower: np.ndarray, upper: np.ndarray, radius: float) -> list[str]:
    frames = [modified_dh(*row) for row in hand.dh]
    index = {name: i for i, name in enumerate(HAND_JOINT_NAMES)}
    links = [f"{finger}_{s}" for s in LINK_SUFFIXES]
    ends = [None, frames[2][:3, 3], frames[3][:3, 3], frames[4][:3, 3], None]
    masses = [0.0, hand.masses["proximal"], hand.masses["medial"], hand.masses["distal"], 0.0]
    parts = [_link_xml(name, end, mass, radius) for name, end, mass in zip(links, ends, masses)]
    mount = np.eye(4)
    mount[:3, :3] = P_TO_HAND
    origins = [mount @ hand.finger_base[finger] @ frames[0], frames[1], frames[2], frames[3], frames[4]]
    parents = [ROOT_LINK] + links[:4]
    for k, kind in enumerate(("abd", "mcp", "pip")):
        j = index[f"{finger}_{kind}"]
        parts.append(_joint_xml(f"{finger}_{kind}", "revolute", parents[k], links[k], origins[k], (lower[j], upper[j]),
                                hand.effort[j], hand.velocity_limit))
    parts.append(_joint_xml(f"{finger}_dip", "revolute", parents[3], links[3], origins[3], hand.dip_range, hand.dip_effort,
                            hand.velocity_limit, mimic=f"{finger}_pip"))
    parts.append(_joint_xml(f"{finger}_tip_fixed", "fixed", parents[4], links[4], origins[4]))
    return parts


def hand_urdf() -> str:
    """The hand's URDF (the XML text) from the datasheet and the hand model's palm box."""
    hand = load_hand()
    palm = hand_model()
    box = np.eye(4)
    box[:3, 3] = palm.palm_centre
    size = " ".join(f"{2 * h:.12g}" for h in palm.palm_half)
    geometry = f'{_origin(box)}<geometry><box size="{size}"/></geometry>'
    m = hand.masses["palm"]
    e = 2 * palm.palm_half
    box_inertia = m / 12 * np.array([e[1] ** 2 + e[2] ** 2, e[0] ** 2 + e[2] ** 2, e[0] ** 2 + e[1] ** 2])
    root = (f"<link name={quoteattr(ROOT_LINK)}>{_inertial(m, palm.palm_centre, box_inertia)}"
            f"<visual>{geometry}</visual><collision>{geometry}</collision></link>")
    parts = [root]
    for finger in FINGERS:
        parts += _finger_xml(finger, hand, palm.lower, palm.upper, palm.radius)
    body = "\n  ".join(parts)
    return f'<?xml version="1.0"?>\n<robot name="{ROBOT_NAME}">\n  {body}\n</robot>\n'


def write_hand_urdf(path: str | Path) -> Path:
    """Write :func:`hand_urdf` to ``path`` (atomically); returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(hand_urdf())
    return path
