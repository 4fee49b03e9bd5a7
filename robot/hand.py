"""The DLR/HIT Hand II as the robot stage uses it: its finger chains and postures by joint name.

The datasheet is :func:`synergrasp.hardware.load_hand`'s. Each finger is the
chain of its DH table read as Craig's modified convention (``T = Rx(α) Tx(a) Rz(θ₀ + q) Tz(d)``,
the convention under which the published rows reproduce the public hithand_ros URDF): row 0
abduction, 1 MCP, 2 PIP, 3 DIP (coupled 1:1 to the PIP), 4 the fingertip frame. The chain starts at
the finger's base transform in the datasheet palm frame p.

The hand frame is X = z_p, Y = x_p, Z = y_p (origin at the hand base): :data:`synergrasp.hardware.P_TO_HAND`
holds p's axes in the hand frame.
"""

from __future__ import annotations

import numpy as np

from synergrasp.errors import RobotError
from synergrasp.hardware import HAND_FINGERS as FINGERS, HAND_JOINT_NAMES as JOINT_NAMES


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
