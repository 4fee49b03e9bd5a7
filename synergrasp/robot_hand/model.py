"""The DLR/HIT Hand II's model: joints, forward kinematics, contact points and collision geometry.

Shared by the stages that need the robot hand (the database's retargeting, synthesis, the robot's
scene); its compiled twins are in _kernels.py, its self-collision tests in self_collision.py.

Kinematics come from the datasheet (:func:`synergrasp.hardware.load_hand`): five identical fingers whose
DH rows (modified/Craig convention: ``Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i + offset) Tz(d_i)``)
give an abduction joint, then a flexion joint about an axis perpendicular to it, then links of 55,
25 and 25 mm flexing in one plane; the distal joint follows the ``pip`` joint 1:1. Every finger
therefore reduces to: a base point ``b``, the finger's direction ``u`` after abduction, the palmar
direction ``v`` (the finger base's z axis, out of the palm for the long fingers), and link k pointing
along ``cos φ_k u + sin φ_k v`` with φ₁ = mcp, φ₂ = mcp + pip, φ₃ = mcp + 2·pip.

Frames (docs/conventions.md): the datasheet palm frame p has the fingers along z_p and the palm normal along
x_p; the hand frame is X = z_p, Y = x_p (out of the palm), Z = y_p (thumb side), origin at the hand
base (the flange mount, p's origin). Everything here is expressed in the hand frame, then placed in
the world by the wrist pose (xyz, rpy).

Collision geometry: each link is a capsule of radius 10 mm around its axis (the distal one's axis
ends 10 mm short of the fingertip, so its round end is the fingertip: the real finger, and the
simulation's, end there); the palm is a box in the hand frame. Contact points (11) lie ON the palmar surface of the capsules (axis point + radius·normal)
and of the palm box, so Q = 0 means touching, not interpenetrating.

Joint limits: the datasheet's mechanical ranges with the lower ones raised to its software lower
limits (mcp and pip ≥ 5°, ``software_lower_limits``): the robot's controller clips commands there,
so every posture planned, closed or stored stays inside what the hand executes.

``h_hand`` (the palm width across the finger bases) is computed from the model: the spread of the
four long fingers' bases along Z (little −43.4 mm … index +36.8 mm) plus one finger diameter,
0.1002 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from synergrasp.hardware import HAND_FINGERS, HAND_JOINT_NAMES, P_TO_HAND, load_hand
from synergrasp.rotations import rpy_to_matrix
from synergrasp.synergies import Synergies

FINGERS = HAND_FINGERS
JOINT_NAMES = list(HAND_JOINT_NAMES)
LINK_NAMES = [f"{f}_{k}" for f in FINGERS for k in ("proximal", "medial", "distal")]
CONTACT_NAMES = [f"{f}_{k}" for f in FINGERS for k in ("proximal", "distal")] + ["palm"]
LINK_RADIUS = 0.010
#: Palm box in the p frame (m): 30 mm thick behind the palmar surface x_p = 5 mm (the long fingers'
#: capsules reach x_p ≈ 6 mm), from the flange to just past the little finger's base, as wide as h_hand.
PALM_P_X = (-0.025, 0.005)
PALM_P_Z = (0.0, 0.105)
#: Spacing of the points that stand for the palm box's surface in collision checks (m).
PALM_SAMPLE_SPACING = 0.010


@dataclass(frozen=True)
class HandModel:
    """Kinematic and collision model of the hand, all arrays in the hand frame (m, rad)."""

    lower: np.ndarray          # (15,) joint limits, JOINT_NAMES order: the datasheet's, raised to its software lower limits
    upper: np.ndarray          # (15,)
    base_R: np.ndarray         # (5, 3, 3) finger base frames (columns x, y, z)
    base_p: np.ndarray         # (5, 3) finger base origins
    lengths: np.ndarray        # (3,) proximal, medial, distal link lengths
    radius: float              # capsule radius of every link
    palm_centre: np.ndarray    # (3,) palm box centre
    palm_half: np.ndarray      # (3,) palm box half extents (axis-aligned in the hand frame)
    palm_contact: np.ndarray   # (3,) centre of the palmar face; its normal is +Y
    palm_samples: np.ndarray   # (M, 3) points covering the palm box surface
    l_hand: float
    h_hand: float

    @property
    def l_palm(self) -> float:
        """The palm's leading edge (front face of the palm box) ahead of the wrist along hand X (m)."""
        return float(self.palm_centre[0] + self.palm_half[0])

    def clamp(self, q) -> np.ndarray:
        """Joint postures (..., 15) clamped into the joint limits."""
        return np.clip(np.asarray(q, dtype=float), self.lower, self.upper)

    def posture(self, synergies: Synergies, amplitudes) -> np.ndarray:
        """Eq. 4, p = p_mean + Σ a_i e_i, clamped to the joint limits. amplitudes (..., K) → (..., 15) rad."""
        return self.clamp(synergies.posture(amplitudes))

    def forward(self, q, xyz, rpy) -> "HandPose":
        """Vectorised forward kinematics. q (..., 15) rad, xyz (..., 3) m, rpy (..., 3) rad (world)."""
        q, xyz, rpy = (np.asarray(a, dtype=float) for a in (q, xyz, rpy))
        lead = np.broadcast_shapes(q.shape[:-1], xyz.shape[:-1], rpy.shape[:-1])
        q = np.broadcast_to(q, lead + (15,))
        R = rpy_to_matrix(np.broadcast_to(rpy, lead + (3,)))
        t = np.broadcast_to(xyz, lead + (3,))
        return forward_hand_frame(self, q).to_world(R, t)

    def forward_placed(self, q, R, t) -> "HandPose":
        """Forward kinematics of postures q (N, 15) or (15,) at one placement R (3, 3), t (3,); leading axis N."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n = q.shape[0]
        R = np.broadcast_to(np.asarray(R, dtype=float), (n, 3, 3))
        t = np.broadcast_to(np.asarray(t, dtype=float), (n, 3))
        return forward_hand_frame(self, q).to_world(R, t)


@dataclass
class HandPose:
    """One or many hand placements; leading axes ``...`` are candidates."""

    joints: np.ndarray    # (..., 5, 4, 3) MCP, PIP, DIP, tip of each finger
    link_dirs: np.ndarray  # (..., 5, 3, 3) unit direction of each link
    flex_axes: np.ndarray  # (..., 5, 3) flexion axis of each finger
    contacts: np.ndarray  # (..., 11, 3) contact points (CONTACT_NAMES order)
    normals: np.ndarray   # (..., 11, 3) unit palmar normals
    R: np.ndarray         # (..., 3, 3) hand orientation in the world
    t: np.ndarray         # (..., 3) hand origin in the world

    @property
    def segments(self) -> np.ndarray:
        """Link axes (..., 15, 2, 3): start and end of each link's capsule axis, LINK_NAMES order.
        The distal axis stops one radius short of the fingertip, so that its capsule's round end is
        the fingertip (the finger is 105 mm long from its base, as ``l_hand`` measures it)."""
        j = self.joints
        end = j[..., 1:, :].copy()
        end[..., 2, :] -= LINK_RADIUS * self.link_dirs[..., 2, :]
        seg = np.stack([j[..., :3, :], end], axis=-2)  # (..., 5, 3, 2, 3)
        return seg.reshape(j.shape[:-3] + (15, 2, 3))

    def to_world(self, R, t) -> "HandPose":
        """This hand-frame pose placed by rotations R (..., 3, 3) and origins t (..., 3) with matching leading axes."""
        lead = R.shape[:-2]

        def vec(x):
            flat = x.reshape(lead + (-1, 3))
            return np.einsum("...ij,...kj->...ki", R, flat).reshape(x.shape)

        def pt(x):
            return vec(x) + t.reshape(lead + (1,) * (x.ndim - len(lead) - 1) + (3,))

        return HandPose(pt(self.joints), vec(self.link_dirs), vec(self.flex_axes), pt(self.contacts), vec(self.normals), R, t)


def forward_hand_frame(model: HandModel, q: np.ndarray) -> HandPose:
    """Forward kinematics in the hand frame, vectorised over the leading axes of q (..., 15)."""
    q = np.asarray(q, dtype=float).reshape(q.shape[:-1] + (5, 3))
    abd, mcp, pip = q[..., 0], q[..., 1], q[..., 2]
    xb, yb, zb = model.base_R[:, :, 0], model.base_R[:, :, 1], model.base_R[:, :, 2]
    ca, sa = np.cos(abd)[..., None], np.sin(abd)[..., None]
    u = ca * xb + sa * yb                              # (..., 5, 3) finger direction after abduction
    v = np.broadcast_to(zb, u.shape)                   # palmar direction
    axis = sa * xb - ca * yb                           # flexion axis (u × v)
    phi = np.stack([mcp, mcp + pip, mcp + 2 * pip], -1)[..., None]  # (..., 5, 3, 1)
    d = np.cos(phi) * u[..., None, :] + np.sin(phi) * v[..., None, :]   # (..., 5, 3, 3)
    n = -np.sin(phi) * u[..., None, :] + np.cos(phi) * v[..., None, :]
    steps = model.lengths[:, None] * d
    base = np.broadcast_to(model.base_p, u.shape)
    joints = np.concatenate([base[..., None, :], base[..., None, :] + np.cumsum(steps, axis=-2)], axis=-2)
    rho = model.radius
    prox = joints[..., 0, :] + 0.5 * steps[..., 0, :] + rho * n[..., 0, :]
    dist = joints[..., 2, :] + 0.5 * steps[..., 2, :] + rho * n[..., 2, :]
    finger_c = np.stack([prox, dist], -2).reshape(u.shape[:-2] + (10, 3))
    finger_n = np.stack([n[..., 0, :], n[..., 2, :]], -2).reshape(u.shape[:-2] + (10, 3))
    lead = u.shape[:-2]
    palm_c = np.broadcast_to(model.palm_contact, lead + (1, 3))
    palm_n = np.broadcast_to(np.array([0.0, 1.0, 0.0]), lead + (1, 3))
    contacts = np.concatenate([finger_c, palm_c], -2)
    normals = np.concatenate([finger_n, palm_n], -2)
    eye = np.broadcast_to(np.eye(3), lead + (3, 3))
    return HandPose(joints, d, axis, contacts, normals, eye, np.zeros(lead + (3,)))


def _palm_samples(centre: np.ndarray, half: np.ndarray, spacing: float) -> np.ndarray:
    """Points on every face of a box, at most ``spacing`` apart along each edge direction."""
    axes = [np.linspace(-h, h, max(2, int(math.ceil(2 * h / spacing)) + 1)) for h in half]
    pts = []
    for k in range(3):
        i, j = [a for a in range(3) if a != k]
        gi, gj = np.meshgrid(axes[i], axes[j], indexing="ij")
        for side in (-half[k], half[k]):
            face = np.zeros(gi.shape + (3,))
            face[..., i], face[..., j], face[..., k] = gi, gj, side
            pts.append(face.reshape(-1, 3))
    return np.unique(np.round(np.concatenate(pts) + centre, 12), axis=0)


@lru_cache(maxsize=1)
def hand_model() -> HandModel:
    """The DLR/HIT Hand II's model, from its datasheet (:func:`synergrasp.hardware.load_hand`)."""
    data = load_hand()
    # plan within the controller's software limits (it clips mcp/pip to 5°), so the executed hand is the planned one
    lower, upper = data.lower.copy(), data.upper.copy()
    base_R = np.stack([P_TO_HAND @ data.finger_base[f][:3, :3] for f in FINGERS])
    base_p = np.stack([P_TO_HAND @ data.finger_base[f][:3, 3] for f in FINGERS])
    lengths = data.link_lengths.copy()
    long_z = base_p[1:, 2]
    h_hand = float(long_z.max() - long_z.min() + 2 * LINK_RADIUS)
    z_lo, z_hi = long_z.min() - LINK_RADIUS, long_z.max() + LINK_RADIUS
    lo = np.array([PALM_P_Z[0], PALM_P_X[0], z_lo])
    hi = np.array([PALM_P_Z[1], PALM_P_X[1], z_hi])
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    palm_contact = np.array([centre[0], hi[1], centre[2]])
    return HandModel(
        lower=lower, upper=upper, base_R=base_R, base_p=base_p, lengths=lengths, radius=LINK_RADIUS,
        palm_centre=centre, palm_half=half, palm_contact=palm_contact,
        palm_samples=_palm_samples(centre, half, PALM_SAMPLE_SPACING),
        l_hand=data.l_hand, h_hand=h_hand,
    )
