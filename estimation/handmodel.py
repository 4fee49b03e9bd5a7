"""The human hand: 21 markers, wrist pose (6) + 17 finger joints, vectorised forward kinematics.

Markers are numbered like the MediaPipe / OpenPose hand keypoints (0 wrist; 1–4 thumb CMC, MCP,
IP, tip; 5–8 index MCP, PIP, DIP, tip; 9–12 middle; 13–16 ring; 17–20 little). The model is built
in marker space: each joint's rotation centre is the marker on it, so segment lengths are marker
distances and a subject is calibrated from one posture.

Hand frame (docs/conventions.md): origin at the wrist marker, X from the wrist towards the middle finger's
MCP, Y out of the palm, Z = X × Y towards the thumb. With all joints zero (the calibration posture)
the hand is flat: every marker lies in the plane Y = 0, each finger straight along its rest
direction, at a splay angle β about the palm normal (positive towards the thumb).

A finger's direction after abduction ``a`` and cumulative flexion ``θ`` is
``Ry(−(β + a)) @ Rz(θ) @ X``: flexion turns the finger towards the palm (+Y), abduction turns it
in the hand plane towards the thumb (+Z). The thumb uses the same construction from its CMC
marker, with its own rest direction: CMC flexion/abduction move the whole thumb, MCP
flexion/abduction add to them for the distal segments, IP flexion bends the last one.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from synergrasp.estimation._kernels import pose_markers_nb
from synergrasp.rotations import rpy_to_matrix

JOINT_NAMES: list[str] = [
    "thumb_cmc_flex", "thumb_cmc_abd", "thumb_mcp_flex", "thumb_mcp_abd", "thumb_ip_flex",
    "index_mcp_flex", "index_mcp_abd", "index_pip_flex",
    "middle_mcp_flex", "middle_mcp_abd", "middle_pip_flex",
    "ring_mcp_flex", "ring_mcp_abd", "ring_pip_flex",
    "little_mcp_flex", "little_mcp_abd", "little_pip_flex",
]
WRIST_NAMES: list[str] = ["wrist_x", "wrist_y", "wrist_z", "wrist_roll", "wrist_pitch", "wrist_yaw"]
STATE_NAMES: list[str] = WRIST_NAMES + JOINT_NAMES
N_MARKERS = 21
N_JOINTS = len(JOINT_NAMES)
N_STATE = len(STATE_NAMES)
#: Position of each named variable in the state (wrist pose, then the joints).
STATE_INDEX: dict[str, int] = {name: i for i, name in enumerate(STATE_NAMES)}
#: The state's parts: wrist position (m), wrist orientation (rad), the 17 joints (rad).
POSITION_STATES = slice(STATE_INDEX["wrist_x"], STATE_INDEX["wrist_z"] + 1)
ORIENTATION_STATES = slice(STATE_INDEX["wrist_roll"], STATE_INDEX["wrist_yaw"] + 1)
JOINT_STATES = slice(STATE_INDEX[JOINT_NAMES[0]], N_STATE)
LONG_FINGERS = ["index", "middle", "ring", "little"]
FINGERS = ["thumb"] + LONG_FINGERS

#: Marker indices per finger, base to tip (thumb: CMC, MCP, IP, tip; others: MCP, PIP, DIP, tip).
FINGER_MARKERS: dict[str, list[int]] = {name: [1 + 4 * i + k for k in range(4)] for i, name in enumerate(FINGERS)}
#: Markers fixed on the palm (they move only with the wrist): wrist, thumb CMC, the four MCPs.
PALM_MARKERS: list[int] = [0, 1, 5, 9, 13, 17]
#: Bones between markers, for drawing and for the generator's skin.
SKELETON_EDGES: list[tuple[int, int]] = [
    (m[k], m[k + 1]) for m in FINGER_MARKERS.values() for k in range(3)
] + [(0, 1), (0, 5), (5, 9), (9, 13), (13, 17), (0, 17)]

#: Anatomical joint ranges (rad), in JOINT_NAMES order: [lower, upper].
JOINT_LIMITS: np.ndarray = np.array(
    [
        [-0.35, 1.20], [-0.70, 0.70], [-0.20, 1.10], [-0.35, 0.35], [-0.30, 1.45],
        [-0.35, 1.65], [-0.40, 0.40], [0.00, 1.90],
        [-0.35, 1.65], [-0.35, 0.35], [0.00, 1.90],
        [-0.35, 1.65], [-0.35, 0.40], [0.00, 1.90],
        [-0.35, 1.65], [-0.45, 0.45], [0.00, 1.90],
    ]
)


@dataclass(frozen=True)
class HandGeometry:
    """One subject's hand, in its hand frame (m, rad).

    Attributes:
        mcp: (4, 3) MCP marker positions of index, middle, ring, little.
        splay: (4,) rest direction of each long finger about the palm normal (rad, + towards thumb).
        lengths: (4, 3) MCP→PIP, PIP→DIP, DIP→tip marker distances of each long finger.
        thumb_cmc: (3,) thumb CMC marker position.
        thumb_splay: rest direction of the thumb about the palm normal (rad).
        thumb_lengths: (3,) CMC→MCP, MCP→IP, IP→tip marker distances.
        dip_ratio: (4,) DIP flexion as a fraction of PIP flexion.
    """

    mcp: np.ndarray
    splay: np.ndarray
    lengths: np.ndarray
    thumb_cmc: np.ndarray
    thumb_splay: float
    thumb_lengths: np.ndarray
    dip_ratio: np.ndarray = field(default_factory=lambda: np.full(4, 2.0 / 3.0))

    @cached_property
    def chains(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The five chains as arrays, thumb first: base (5, 3), splay (5,), lengths (5, 3) and
        dip_ratio (4,) (what the compiled kinematics take; built once per hand)."""
        return (np.vstack([self.thumb_cmc, self.mcp]), np.concatenate([[self.thumb_splay], self.splay]),
                np.vstack([self.thumb_lengths, self.lengths]), np.asarray(self.dip_ratio, dtype=float))

    @classmethod
    def reference(cls) -> "HandGeometry":
        """A reference adult hand (hand length ≈ 0.19 m, marker to marker)."""
        return cls(
            mcp=np.array([[0.088, 0.0, 0.024], [0.090, 0.0, 0.0], [0.085, 0.0, -0.020], [0.078, 0.0, -0.038]]),
            splay=np.array([0.06, 0.0, -0.06, -0.14]),
            lengths=np.array([[0.045, 0.025, 0.020], [0.050, 0.030, 0.022], [0.046, 0.028, 0.021], [0.036, 0.020, 0.018]]),
            thumb_cmc=np.array([0.025, 0.0, 0.022]),
            thumb_splay=0.75,
            thumb_lengths=np.array([0.045, 0.035, 0.028]),
        )

    def scaled(self, factor: float) -> "HandGeometry":
        """The same hand with every length multiplied by ``factor`` (angles unchanged)."""
        return replace(
            self,
            mcp=self.mcp * factor,
            lengths=self.lengths * factor,
            thumb_cmc=self.thumb_cmc * factor,
            thumb_lengths=self.thumb_lengths * factor,
        )

    @property
    def hand_length(self) -> float:
        """Wrist to middle fingertip with the hand flat (m)."""
        return float(self.mcp[1, 0] + self.lengths[1].sum())


def _directions(splay: np.ndarray, abd: np.ndarray, flex: np.ndarray) -> np.ndarray:
    """Unit directions Ry(−(splay+abd)) Rz(flex) X. Broadcast shapes (...) → (..., 3)."""
    psi = splay + abd
    cf = np.cos(flex)
    return np.stack([np.cos(psi) * cf, np.sin(flex) * np.ones_like(psi), np.sin(psi) * cf], axis=-1)


#: Marker indices of the segment ends, thumb first (CMC→MCP→IP→tip), then the long fingers.
_SEGMENT_ENDS = np.array([[2, 3, 4]] + [[4 * i + 6, 4 * i + 7, 4 * i + 8] for i in range(4)])


def markers_in_hand(joints: np.ndarray, geometry: HandGeometry) -> np.ndarray:
    """Marker positions in the hand frame.

    joints: (..., 17) rad in JOINT_NAMES order. Returns (..., 21, 3) m.

    All 15 segment directions come from one :func:`_directions` call: per finger (thumb first) the
    abduction of its segments and their cumulative flexion.
    """
    q = np.asarray(joints, dtype=float)
    batch = q.shape[:-1]
    t_cmc_f, t_cmc_a, t_mcp_f, t_mcp_a, t_ip = (q[..., i] for i in range(5))
    flex_mcp = q[..., [5, 8, 11, 14]]
    abd = q[..., [6, 9, 12, 15]]
    pip = q[..., [7, 10, 13, 16]]
    # (..., 5, 3) abduction and cumulative flexion of each finger's three segments
    ab = np.empty(batch + (5, 3))
    fl = np.empty(batch + (5, 3))
    ab[..., 0, 0] = t_cmc_a
    ab[..., 0, 1] = ab[..., 0, 2] = t_cmc_a + t_mcp_a
    fl[..., 0, 0] = t_cmc_f
    fl[..., 0, 1] = t_cmc_f + t_mcp_f
    fl[..., 0, 2] = fl[..., 0, 1] + t_ip
    ab[..., 1:, :] = abd[..., None]
    fl[..., 1:, 0] = flex_mcp
    fl[..., 1:, 1] = flex_mcp + pip
    fl[..., 1:, 2] = fl[..., 1:, 1] + pip * geometry.dip_ratio
    splay = np.concatenate([[geometry.thumb_splay], geometry.splay])[:, None]
    lengths = np.vstack([geometry.thumb_lengths, geometry.lengths])[..., None]
    steps = _directions(splay, ab, fl) * lengths  # (..., 5, 3, 3)
    base = np.vstack([geometry.thumb_cmc, geometry.mcp])  # (5, 3)
    chain = base[:, None, :] + np.cumsum(steps, axis=-2)
    out = np.zeros(batch + (N_MARKERS, 3))
    out[..., [1, 5, 9, 13, 17], :] = base
    out[..., _SEGMENT_ENDS.ravel(), :] = chain.reshape(batch + (15, 3))
    return out


def markers_in_camera(state: np.ndarray, geometry: HandGeometry) -> np.ndarray:
    """Marker positions in the camera frame from full states.

    state: (..., 23) = wrist x, y, z (m, camera frame), roll, pitch, yaw (rad, hand frame in the
    camera frame), then the 17 joints (rad). Returns (..., 21, 3) m.
    """
    s = np.asarray(state, dtype=float)
    local = markers_in_hand(s[..., 6:], geometry)
    rot = rpy_to_matrix(s[..., 3:6])
    return np.einsum("...ij,...mj->...mi", rot, local) + s[..., None, :3]


def clip_joints(joints: np.ndarray) -> np.ndarray:
    """Project joints (..., 17) rad into the anatomical ranges."""
    return np.clip(joints, JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])


def pose_markers(state: np.ndarray, reference: np.ndarray, geometry: HandGeometry) -> np.ndarray:
    """Markers in the camera frame for states (..., ≥23) whose orientation is a rotation vector
    about ``reference`` (3, 3). Returns (..., 21, 3) m.

    The same kinematics as :func:`markers_in_hand` (tests hold them equal), compiled: the filter
    calls it on every sigma point of every frame.
    """
    flat = np.ascontiguousarray(state.reshape(-1, state.shape[-1]), dtype=float)
    out = np.empty((len(flat), N_MARKERS, 3))
    pose_markers_nb(flat, np.ascontiguousarray(reference, dtype=float), *geometry.chains, out)
    return out.reshape(state.shape[:-1] + (N_MARKERS, 3))
