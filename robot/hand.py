"""The DLR/HIT Hand II as the robot stage uses it: joint names, limits, efforts, finger chains, masses.

Read from synthesis's datasheet file (``synthesis/data/dlr_hit_hand_ii.json``). Each finger is the
chain of its DH table read as Craig's modified convention (``T = Rx(α) Tx(a) Rz(θ₀ + q) Tz(d)``,
the convention under which the published rows reproduce the public hithand_ros URDF): row 0
abduction, 1 MCP, 2 PIP, 3 DIP (coupled 1:1 to the PIP), 4 the fingertip frame. The chain starts at
the finger's base transform in the datasheet palm frame p.

The hand frame of DESIGN.md is X = z_p, Y = x_p, Z = y_p (origin at the hand base):
:data:`HAND_FROM_PALM` holds p's axes in the hand frame.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

from synergrasp.errors import RobotError
from synergrasp.synthesis.hand import P_TO_HAND

FINGERS = ("thumb", "index", "middle", "ring", "little")
SUFFIXES = ("abd", "mcp", "pip")
JOINT_NAMES = tuple(f"{f}_{s}" for f in FINGERS for s in SUFFIXES)

#: p's axes expressed in the hand frame (columns x_p, y_p, z_p): x_p = Y, y_p = Z, z_p = X.
HAND_FROM_PALM = P_TO_HAND


def default_mount() -> np.ndarray:
    """The default hand-on-flange transform (4, 4): palm frame p on the flange, so hand X = flange z."""
    mount = np.eye(4)
    mount[:3, :3] = HAND_FROM_PALM.T
    return mount


@dataclass(frozen=True)
class HandData:
    """Datasheet numbers. Limits (15,) rad in JOINT_NAMES order (``lower`` the software limits that
    commands respect, ``mechanical_lower`` the stops); dh (5, 4) rows (d, θ₀, a, α)."""

    lower: np.ndarray
    mechanical_lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity_limit: float
    dh: np.ndarray
    finger_base: dict             # finger -> (4, 4) base transform in p
    masses: dict                  # palm, proximal, medial, distal (kg)
    dip_range: tuple[float, float]
    dip_effort: float

    def open_posture(self) -> np.ndarray:
        """(15,) rad: no abduction, every flexion at its software lower limit (an open, flat hand)."""
        flex = np.array([n.split("_")[1] != "abd" for n in JOINT_NAMES])
        return np.where(flex, self.lower, 0.0)


@lru_cache(maxsize=1)
def load_hand() -> HandData:
    """The DLR/HIT Hand II of synthesis's data file."""
    data = json.loads(resources.files("synergrasp.synthesis").joinpath("data/dlr_hit_hand_ii.json").read_text())
    limits, efforts = data["joint_limits"], data["joint_efforts_nm"]
    soft = data.get("software_lower_limits", {})
    lower = np.array([max(limits[s][0], soft.get(s, -np.inf)) for _ in FINGERS for s in SUFFIXES])
    upper = np.array([limits[s][1] for _ in FINGERS for s in SUFFIXES])
    bases = {}
    for finger in FINGERS:
        t = np.eye(4)
        t[:3, :3] = np.asarray(data["finger_base_in_palm"][finger]["R"], dtype=float)
        t[:3, 3] = np.asarray(data["finger_base_in_palm"][finger]["p"], dtype=float)
        bases[finger] = t
    return HandData(
        lower=lower, mechanical_lower=np.array([limits[s][0] for _ in FINGERS for s in SUFFIXES]), upper=upper,
        effort=np.array([float(efforts[s]) for _ in FINGERS for s in SUFFIXES]),
        velocity_limit=float(data["velocity_limit_rad_s"]),
        dh=np.asarray(data["finger_dh"]["rows"], dtype=float),
        finger_base=bases,
        masses={k: float(v) for k, v in data["masses"].items()},
        dip_range=(float(limits["dip"][0]), float(limits["dip"][1])),
        dip_effort=float(efforts["dip"]),
    )


def modified_dh(d: float, theta: float, a: float, alpha: float) -> np.ndarray:
    """Craig's link transform Rx(α) Tx(a) Rz(θ) Tz(d) (4, 4)."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([
        [ct, -st, 0.0, a],
        [st * ca, ct * ca, -sa, -sa * d],
        [st * sa, ct * sa, ca, ca * d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def posture_vector(joints: dict, what: str = "posture") -> np.ndarray:
    """(15,) rad in JOINT_NAMES order from a name → rad mapping; every name must be present."""
    missing = [n for n in JOINT_NAMES if n not in joints]
    if missing:
        raise RobotError(f"{what} lacks the hand joints {', '.join(missing)}")
    return np.array([float(joints[n]) for n in JOINT_NAMES])
