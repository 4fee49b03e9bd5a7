"""Reference paths: a minimum-jerk Cartesian reach (slerp orientation on the same time scaling) and
cubic joint paths for the hand's preshape.

All paths are sampled on ``t = 0, dt, ..., duration`` (``round(duration·rate) + 1`` samples) so the
first and last samples are exactly the end poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


def _sample_times(duration: float, rate_hz: float) -> np.ndarray:
    """(N,) s from 0 to ``duration`` inclusive at ``rate_hz``; N = round(duration·rate) + 1 ≥ 2."""
    if not (duration > 0 and rate_hz > 0):
        raise ValueError(f"duration and rate must be positive, got {duration} s, {rate_hz} Hz")
    n = max(int(round(duration * rate_hz)), 1) + 1
    return np.linspace(0.0, duration, n)


def _minimum_jerk(t: np.ndarray, duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk time scaling s = 10τ³ − 15τ⁴ + 6τ⁵ (τ = t/T, clipped to [0, 1]).

    Returns s (..,), ds/dt (1/s) and d²s/dt² (1/s²); both derivatives are zero at τ = 0 and 1.
    """
    tau = np.clip(np.asarray(t, dtype=float) / duration, 0.0, 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / duration
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / duration**2
    return s, ds, dds


@dataclass
class CartesianPath:
    """A sampled pose path in one frame: positions (N, 3) m, quaternions (N, 4) scalar-last (x, y, z, w),
    linear velocity (N, 3) m/s, angular velocity (N, 3) rad/s, times (N,) s."""

    t: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray

    def matrices(self) -> np.ndarray:
        """(N, 4, 4) homogeneous poses."""
        out = np.zeros((len(self.t), 4, 4))
        out[:, :3, :3] = Rotation.from_quat(self.quaternion).as_matrix()
        out[:, :3, 3] = self.position
        out[:, 3, 3] = 1.0
        return out


def minimum_jerk_pose_path(start: np.ndarray, goal: np.ndarray, duration: float, rate_hz: float) -> CartesianPath:
    """Straight-line minimum-jerk path between two poses (4, 4), orientation by slerp on the same s(t).

    With R(s) = R₀·Exp(s·r), r = Log(R₀ᵀR₁), the angular velocity is ṡ·R₀·r (constant axis).
    """
    t = _sample_times(duration, rate_hz)
    s, ds, _ = _minimum_jerk(t, duration)
    p0, p1 = start[:3, 3], goal[:3, 3]
    r0 = Rotation.from_matrix(start[:3, :3])
    rel = (r0.inv() * Rotation.from_matrix(goal[:3, :3])).as_rotvec()
    rot = r0 * Rotation.from_rotvec(s[:, None] * rel)
    quat = rot.as_quat()
    # keep a continuous hemisphere so quaternion errors never flip sign between samples
    flip = np.sign(np.sum(quat[1:] * quat[:-1], axis=1))
    quat[1:] *= np.cumprod(np.where(flip == 0, 1.0, flip))[:, None]
    axis_base = r0.apply(rel)
    return CartesianPath(
        t=t,
        position=p0 + s[:, None] * (p1 - p0),
        quaternion=quat,
        velocity=ds[:, None] * (p1 - p0),
        angular_velocity=ds[:, None] * axis_base,
    )


def cubic_joint_path(q0: np.ndarray, q1: np.ndarray, duration: float, rate_hz: float):
    """Cubic joint path with zero end velocities: q = q₀ + (q₁ − q₀)(3τ² − 2τ³).

    q0, q1: (J,) rad. Returns t (N,), q (N, J) rad, dq (N, J) rad/s.
    """
    t = _sample_times(duration, rate_hz)
    tau = t / duration
    q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    h = 3 * tau**2 - 2 * tau**3
    dh = (6 * tau - 6 * tau**2) / duration
    return t, q0 + h[:, None] * (q1 - q0), dh[:, None] * (q1 - q0)
