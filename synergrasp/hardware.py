"""The hardware the project is built for, in one place: the DLR/HIT Hand II (its joint names, its
palm and hand frames, its datasheet) on the KUKA LWR 4+ (where the hand sits on the flange, where
the arm stands in the world). Every stage takes these facts from here.

Frames: the datasheet's palm frame p has the fingers along z_p and the palm's normal along x_p; the
hand frame is X = z_p (along the fingers), Y = x_p (out of the palm), Z = y_p (the thumb's side),
origin at the hand base (p's origin, the flange). The datasheet is ``synthesis/data/dlr_hit_hand_ii.json``
(m, rad, N·m, kg).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

HAND_FINGERS = ("thumb", "index", "middle", "ring", "little")
#: Per finger: abduction, MCP flexion, PIP flexion (the DIP follows the PIP 1:1).
HAND_JOINT_KINDS = ("abd", "mcp", "pip")
#: The hand's 15 actuated joints, finger by finger: thumb_abd, thumb_mcp, thumb_pip, index_abd, …
HAND_JOINT_NAMES: tuple[str, ...] = tuple(f"{f}_{k}" for f in HAND_FINGERS for k in HAND_JOINT_KINDS)
#: Hand-frame coordinates of a p-frame vector (columns: x_p, y_p, z_p in the hand frame).
P_TO_HAND = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: The KUKA base in the world (m): far enough behind the object that the LWR's elbow limit (A4 ±120°)
#: leaves the Table I wrist region reachable with ~28° of joint margin (measured by the robot stage).
ROBOT_BASE_XYZ = (-0.80, -0.10, 0.0)
#: Coulomb coefficient of the hand's rubber finger pads and palm on the object: the simulation's contact
#: friction and the hold predictor's (synthesis/hold.py), so both stages read the same fact.
PAD_FRICTION = 1.0


def datasheet():
    """The hand's datasheet file (a package resource: ``.read_text()``). A function, not a constant:
    resolving synthesis's resources imports synthesis, which itself imports this module."""
    return resources.files("synergrasp.synthesis").joinpath("data/dlr_hit_hand_ii.json")


def default_robot_base() -> dict:
    """The arm's base pose in the world, ``{"xyz": [m], "rpy": [rad]}`` (a fresh dict)."""
    return {"xyz": list(ROBOT_BASE_XYZ), "rpy": [0.0, 0.0, 0.0]}


def default_mount() -> np.ndarray:
    """The hand on the flange (4, 4): the palm frame p on the flange frame, so hand X = flange z."""
    mount = np.eye(4)
    mount[:3, :3] = P_TO_HAND.T
    return mount


@dataclass(frozen=True)
class HandDatasheet:
    """The datasheet's numbers. Limits (15,) rad in HAND_JOINT_NAMES order (``lower`` the software
    limits that commands respect, ``mechanical_lower`` the stops); ``dh`` (5, 4) rows (d, θ₀, a, α)
    of every finger; ``finger_base`` finger → (4, 4) base transform in p; ``link_lengths`` proximal,
    medial, distal (m); ``l_hand`` the hand's length (m); ``masses`` palm, proximal, medial, distal (kg)."""

    lower: np.ndarray
    mechanical_lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity_limit: float
    dh: np.ndarray
    finger_base: dict
    link_lengths: np.ndarray
    l_hand: float
    masses: dict
    dip_range: tuple[float, float]
    dip_effort: float

    def open_posture(self) -> np.ndarray:
        """(15,) rad: no abduction, every flexion at its software lower limit (an open, flat hand)."""
        flex = np.array([n.split("_")[1] != "abd" for n in HAND_JOINT_NAMES])
        return np.where(flex, self.lower, 0.0)


@lru_cache(maxsize=1)
def load_hand() -> HandDatasheet:
    """The DLR/HIT Hand II's datasheet (the package's data file)."""
    data = json.loads(datasheet().read_text())
    limits, efforts = data["joint_limits"], data["joint_efforts_nm"]
    # the controller clips mcp/pip commands to their software lower limits (5°)
    soft = data.get("software_lower_limits", {})
    bases = {}
    for finger in HAND_FINGERS:
        t = np.eye(4)
        t[:3, :3] = np.asarray(data["finger_base_in_palm"][finger]["R"], dtype=float)
        t[:3, 3] = np.asarray(data["finger_base_in_palm"][finger]["p"], dtype=float)
        bases[finger] = t
    return HandDatasheet(
        lower=np.array([max(limits[k][0], soft.get(k, -np.inf)) for _ in HAND_FINGERS for k in HAND_JOINT_KINDS], dtype=float),
        mechanical_lower=np.array([limits[k][0] for _ in HAND_FINGERS for k in HAND_JOINT_KINDS], dtype=float),
        upper=np.array([limits[k][1] for _ in HAND_FINGERS for k in HAND_JOINT_KINDS], dtype=float),
        effort=np.array([float(efforts[k]) for _ in HAND_FINGERS for k in HAND_JOINT_KINDS]),
        velocity_limit=float(data["velocity_limit_rad_s"]),
        dh=np.asarray(data["finger_dh"]["rows"], dtype=float),
        finger_base=bases,
        link_lengths=np.array([data["link_lengths"][k] for k in ("proximal", "medial", "distal")], dtype=float),
        l_hand=float(data["l_hand"]),
        masses={k: float(v) for k, v in data["masses"].items()},
        dip_range=(float(limits["dip"][0]), float(limits["dip"][1])),
        dip_effort=float(efforts["dip"]),
    )
