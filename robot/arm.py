"""KUKA LWR 4+ kinematics from its standard DH table: forward kinematics and geometric Jacobian.

Convention (the data file's): ``T_i = Rz(q_i + θ_i) Tz(d_i) Tx(a_i) Rx(α_i)``; frame 0 is the robot
base (the URDF's ``lwr_base_link``), frame 7 the flange. Joint signs are the URDF's. The geometric
Jacobian maps joint rates to the flange's linear velocity (rows 0-2, m/s) and angular velocity
(rows 3-5, rad/s), both in the base frame.

Two implementations: vectorised numpy over any batch of configurations (for checks, planning and
reports), and a numba kernel for the closed-loop inversion's inner loop (``_kernels.fk_jacobian_nb``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

JOINT_NAMES = tuple(f"a{i}" for i in range(1, 8))


@dataclass(frozen=True)
class ArmModel:
    """The arm's DH table (7,) each, limits (7,) rad, rad/s, rad/s², N·m."""

    alpha: np.ndarray
    a: np.ndarray
    d: np.ndarray
    theta_offset: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    acceleration_limit: np.ndarray
    effort_limit: np.ndarray
    urdf_joint_names: tuple[str, ...]

    @property
    def shoulder_height(self) -> float:
        """Height of the shoulder (A2 axis) above the base (m)."""
        return float(self.d[0])

    @property
    def reach(self) -> float:
        """Largest shoulder-to-wrist-centre distance (upper arm + forearm, m)."""
        return float(self.d[2] + self.d[4])

    @property
    def flange_offset(self) -> float:
        """Wrist centre (A5/A6 axes) to flange along the flange z (m)."""
        return float(self.d[6])


@lru_cache(maxsize=1)
def load_arm() -> ArmModel:
    """The LWR 4+ of ``robot/data/lwr4plus.json``."""
    data = json.loads(resources.files("synergrasp.robot").joinpath("data/lwr4plus.json").read_text())
    dh = data["standard_dh"]
    arr = lambda v: np.asarray(v, dtype=float)  # noqa: E731
    return ArmModel(
        alpha=arr(dh["alpha"]), a=arr(dh["a"]), d=arr(dh["d"]), theta_offset=arr(dh["theta_offset"]),
        lower=arr(data["position_limits"]["lower"]), upper=arr(data["position_limits"]["upper"]),
        velocity_limit=arr(data["velocity_limits"]), acceleration_limit=arr(data["acceleration_limits"]),
        effort_limit=arr(data["effort_limits_nm"]), urdf_joint_names=tuple(data["urdf_joint_names"]),
    )


def link_transforms(q: np.ndarray, arm: ArmModel | None = None) -> np.ndarray:
    """Frames 0..7 in the base frame. q: (..., 7) rad. Returns (..., 8, 4, 4); [..., 7] is the flange."""
    arm = arm or load_arm()
    q = np.asarray(q, dtype=float)
    theta = q + arm.theta_offset
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(arm.alpha), np.sin(arm.alpha)
    a_i = np.zeros(q.shape[:-1] + (7, 4, 4))
    a_i[..., 0, 0] = ct
    a_i[..., 0, 1] = -st * ca
    a_i[..., 0, 2] = st * sa
    a_i[..., 0, 3] = arm.a * ct
    a_i[..., 1, 0] = st
    a_i[..., 1, 1] = ct * ca
    a_i[..., 1, 2] = -ct * sa
    a_i[..., 1, 3] = arm.a * st
    a_i[..., 2, 1] = sa
    a_i[..., 2, 2] = ca
    a_i[..., 2, 3] = arm.d
    a_i[..., 3, 3] = 1.0
    out = np.empty(q.shape[:-1] + (8, 4, 4))
    out[..., 0, :, :] = np.eye(4)
    for i in range(7):
        out[..., i + 1, :, :] = out[..., i, :, :] @ a_i[..., i, :, :]
    return out


def forward_kinematics(q: np.ndarray, arm: ArmModel | None = None) -> np.ndarray:
    """Flange pose in the base frame. q: (..., 7) rad. Returns (..., 4, 4)."""
    return link_transforms(q, arm)[..., 7, :, :]


def jacobian(q: np.ndarray, arm: ArmModel | None = None) -> np.ndarray:
    """Geometric Jacobian of the flange. q: (..., 7) rad. Returns (..., 6, 7): [v (m/s); ω (rad/s)] per rad/s."""
    frames = link_transforms(q, arm)
    z = frames[..., :7, :3, 2]                      # joint i turns about z of frame i-1
    p = frames[..., :7, :3, 3]
    p_end = frames[..., 7, None, :3, 3]
    jac = np.empty(frames.shape[:-3] + (6, 7))
    jac[..., :3, :] = np.swapaxes(np.cross(z, p_end - p), -1, -2)
    jac[..., 3:, :] = np.swapaxes(z, -1, -2)
    return jac


def dh_arrays(arm: ArmModel | None = None) -> np.ndarray:
    """The DH table as one (4, 7) array (α, a, d, θ offset) for the numba kernels."""
    arm = arm or load_arm()
    return np.ascontiguousarray(np.stack([arm.alpha, arm.a, arm.d, arm.theta_offset]))
