"""Roll-pitch-yaw conventions shared by every stage.

Files store orientations as ``[roll, pitch, yaw]`` (rad) with ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``,
which is scipy's extrinsic ``"xyz"`` sequence.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """Rotation matrices from roll-pitch-yaw.

    rpy: (..., 3) rad. Returns (..., 3, 3).
    """
    rpy = np.asarray(rpy, dtype=float)
    r, p, y = rpy[..., 0], rpy[..., 1], rpy[..., 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    out = np.empty(rpy.shape[:-1] + (3, 3))
    out[..., 0, 0] = cy * cp
    out[..., 0, 1] = cy * sp * sr - sy * cr
    out[..., 0, 2] = cy * sp * cr + sy * sr
    out[..., 1, 0] = sy * cp
    out[..., 1, 1] = sy * sp * sr + cy * cr
    out[..., 1, 2] = sy * sp * cr - cy * sr
    out[..., 2, 0] = -sp
    out[..., 2, 1] = cp * sr
    out[..., 2, 2] = cp * cr
    return out


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from rotation vectors (..., 3) rad (axis × angle; Rodrigues).

    The same values as scipy's ``Rotation.from_rotvec(...).as_matrix()``, without its per-call
    overhead (it is on the tracker's per-frame path).
    """
    v = np.asarray(rotvec, dtype=float)
    th2 = (v * v).sum(axis=-1)[..., None, None]
    th = np.sqrt(th2)
    small = th2 < 1e-12
    # sin θ/θ and (1 − cos θ)/θ², by their series near 0
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(th) / np.where(small, 1.0, th))
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(th)) / np.where(small, 1.0, th2))
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return np.eye(3) + a * k + b * (k @ k)


def matrix_to_rpy(matrix: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw (rad) of rotation matrices (..., 3, 3). Returns (..., 3); pitch in [-π/2, π/2]."""
    matrix = np.asarray(matrix, dtype=float)
    flat = matrix.reshape(-1, 3, 3)
    rpy = Rotation.from_matrix(flat).as_euler("xyz")
    return rpy.reshape(matrix.shape[:-2] + (3,))


def pose_matrix(xyz: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """Homogeneous transforms (..., 4, 4) from positions (..., 3) m and roll-pitch-yaw (..., 3) rad."""
    xyz = np.asarray(xyz, dtype=float)
    rot = rpy_to_matrix(rpy)
    out = np.zeros(rot.shape[:-2] + (4, 4))
    out[..., :3, :3] = rot
    out[..., :3, 3] = xyz
    out[..., 3, 3] = 1.0
    return out


def mean_rpy(rpy: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """The proper rotation mean (scipy's chordal L2 mean) of (N, 3) roll-pitch-yaw, as (3,) rpy."""
    rot = Rotation.from_euler("xyz", np.asarray(rpy, dtype=float).reshape(-1, 3))
    return rot.mean(weights=weights).as_euler("xyz")
