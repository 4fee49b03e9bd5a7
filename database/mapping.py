"""Human → DLR/HIT Hand II joint mapping, and the joint layouts of external hand data.

Every layout is mapped linearly onto our 17-joint human hand (``human = A @ x``), and the human
hand linearly onto the robot's 15 joints (``robot = M @ human``), clamped into the robot's limits
for postures (directions such as eigengrasps use the linear part only).

Human (docs/conventions.md): flexion positive towards the palm, abduction positive towards the thumb
(radial), all zero in the flat calibration posture.

Robot (``../shared/reference/kinematics/dlr_hit_hand_ii.json``): each finger has ``abd`` (about the
palm normal x_p), ``mcp`` and ``pip`` (flexion towards the palm side +x_p; the distal joint follows
``pip`` 1:1). With the datasheet's finger-base transforms a positive ``abd`` turns a long finger
towards −y_p, away from the thumb (ulnar), so the long fingers' abduction changes sign; a
positive thumb ``abd`` swings the thumb radially, out of opposition, like human CMC abduction.

Long fingers: ``abd ← −mcp_abd``, ``mcp ← mcp_flex``, ``pip ← pip_flex`` (the issue's rule).

Thumb (chosen): ``abd ← cmc_abd`` (the base joint of both thumbs turns it across the palm),
``mcp ← cmc_flex`` (the robot's 55 mm proximal link plays the metacarpal, flexed towards the
palm at the CMC), ``pip ← (mcp_flex + ip_flex) / 2`` (the robot's medial and distal joints bend
together 1:1, so their total curl 2·pip equals the human's MCP + IP curl). Human thumb MCP
abduction has no robot counterpart and is dropped.

Checked against synthesis's forward kinematics of the datasheet hand: a radial human abduction
moves each robot fingertip radially too, and human flexions close the robot fingers and thumb.

Robot limits are the datasheet's software limits (abduction ±15°, proximal 5°..85°,
medial 5°..65°): the narrowest published set, so a mapped posture is valid for either.

External layouts (angles in rad, flexion positive):

- ``cyberglove_23`` (the West–Hogan order, flexion positive): T_Rot, T_MCP, T_IP, T_ABD, then
  I/M/R/L × (MCP, PIP, DIP, ABD), then palm arch, wrist pitch, wrist yaw. T_Rot (the thumb's rotation across the
  palm) → CMC flexion, T_ABD → CMC abduction, T_MCP → MCP flexion, T_IP → IP flexion; each finger's
  MCP, PIP and ABD sensor → MCP flexion, PIP flexion and MCP abduction as recorded. DIPs, palm arch
  and wrist are not part of the 17 joints; thumb MCP abduction is not measured (NaN).
- ``syngrasp_20`` (SynGrasp's paradigmatic hand): thumb (4: in-plane abduction, CMC flexion, MCP
  flexion, IP flexion), then index, middle, ring, little × (MCP abduction, MCP flexion, PIP, DIP).
  Its abduction is positive radially like ours (rotation about the palm normal of its base frames).
- ``graspit_20`` (GraspIt!'s HumanHand20DOF): index, middle, ring, pinky × (abduction, MCP, PIP,
  DIP), then thumb (d16 rotation → CMC abduction, d17 → CMC flexion, d18 → MCP flexion, d19 → IP
  flexion). Its finger abduction axes are the palm +y of its model, positive radially.

The thumbs of these three hands have other joint axes than ours; their mapping is the nearest
functional joint, not a kinematic identity.
"""

from __future__ import annotations

import numpy as np

from synergrasp.estimation.handmodel import JOINT_NAMES as HUMAN_JOINT_NAMES
from synergrasp.hardware import HAND_JOINT_NAMES

ROBOT_JOINT_NAMES: list[str] = list(HAND_JOINT_NAMES)

#: Robot joint limits (rad), ROBOT_JOINT_NAMES order: the datasheet's software limits.
ROBOT_LIMITS: np.ndarray = np.radians(np.tile([[-15.0, 15.0], [5.0, 85.0], [5.0, 65.0]], (5, 1)))

CYBERGLOVE_23: list[str] = (
    ["T_Rot", "T_MCP", "T_IP", "T_ABD"]
    + [f"{f}_{j}" for f in ("I", "M", "R", "L") for j in ("MCP", "PIP", "DIP", "ABD")]
    + ["PA", "W_Pitch", "W_Yaw"]
)
SYNGRASP_20: list[str] = ["thumb_abd", "thumb_cmc_flex", "thumb_mcp_flex", "thumb_ip_flex"] + [
    f"{f}_{j}" for f in ("index", "middle", "ring", "little") for j in ("mcp_abd", "mcp_flex", "pip_flex", "dip_flex")
]
GRASPIT_20: list[str] = [
    f"{f}_{j}" for f in ("index", "middle", "ring", "pinky") for j in ("abd", "mcp_flex", "pip_flex", "dip_flex")
] + ["thumb_rot", "thumb_cmc_flex", "thumb_mcp_flex", "thumb_ip_flex"]

#: The external layouts: name → (joint names, {human joint: source joint}).
_LONG = ("index", "middle", "ring", "little")
LAYOUTS: dict[str, tuple[list[str], dict[str, str]]] = {
    "cyberglove_23": (
        CYBERGLOVE_23,
        {
            "thumb_cmc_flex": "T_Rot", "thumb_cmc_abd": "T_ABD", "thumb_mcp_flex": "T_MCP", "thumb_ip_flex": "T_IP",
            **{f"{f}_{j}": f"{f[0].upper()}_{s}" for f in _LONG for j, s in (("mcp_flex", "MCP"), ("pip_flex", "PIP"), ("mcp_abd", "ABD"))},
        },
    ),
    "syngrasp_20": (
        SYNGRASP_20,
        {
            "thumb_cmc_abd": "thumb_abd", "thumb_cmc_flex": "thumb_cmc_flex",
            "thumb_mcp_flex": "thumb_mcp_flex", "thumb_ip_flex": "thumb_ip_flex",
            **{f"{f}_{j}": f"{f}_{j}" for f in _LONG for j in ("mcp_flex", "pip_flex", "mcp_abd")},
        },
    ),
    "graspit_20": (
        GRASPIT_20,
        {
            "thumb_cmc_abd": "thumb_rot", "thumb_cmc_flex": "thumb_cmc_flex",
            "thumb_mcp_flex": "thumb_mcp_flex", "thumb_ip_flex": "thumb_ip_flex",
            **{
                f"{f}_{j}": f"{'pinky' if f == 'little' else f}_{s}"
                for f in _LONG
                for j, s in (("mcp_flex", "mcp_flex"), ("pip_flex", "pip_flex"), ("mcp_abd", "abd"))
            },
        },
    ),
}


def _human_to_robot_matrix() -> np.ndarray:
    h = {name: i for i, name in enumerate(HUMAN_JOINT_NAMES)}
    m = np.zeros((15, 17))
    r = {name: i for i, name in enumerate(ROBOT_JOINT_NAMES)}
    m[r["thumb_abd"], h["thumb_cmc_abd"]] = 1.0
    m[r["thumb_mcp"], h["thumb_cmc_flex"]] = 1.0
    m[r["thumb_pip"], [h["thumb_mcp_flex"], h["thumb_ip_flex"]]] = 0.5
    for f in _LONG:
        m[r[f"{f}_abd"], h[f"{f}_mcp_abd"]] = -1.0
        m[r[f"{f}_mcp"], h[f"{f}_mcp_flex"]] = 1.0
        m[r[f"{f}_pip"], h[f"{f}_pip_flex"]] = 1.0
    return m


#: robot (15,) = HUMAN_TO_ROBOT (15, 17) @ human (17,), before clamping.
HUMAN_TO_ROBOT: np.ndarray = _human_to_robot_matrix()


def _layout_to_human_matrix(layout: str) -> np.ndarray:
    """The (17, n) selection matrix of an external layout; rows of unmeasured human joints are NaN."""
    names, source = LAYOUTS[layout]
    col = {name: i for i, name in enumerate(names)}
    a = np.zeros((17, len(names)))
    for i, joint in enumerate(HUMAN_JOINT_NAMES):
        if joint in source:
            a[i, col[source[joint]]] = 1.0
        else:
            a[i, :] = np.nan
    return a


def layout_to_human(values: np.ndarray, layout: str) -> np.ndarray:
    """External joint vectors (..., n) rad → human postures (..., 17) rad, NaN where unmeasured."""
    a = _layout_to_human_matrix(layout)
    x = np.asarray(values, dtype=float)
    out = x @ np.nan_to_num(a).T
    out[..., np.isnan(a[:, 0])] = np.nan
    return out


def human_to_robot(human: np.ndarray) -> np.ndarray:
    """Human postures (..., 17) rad → robot postures (..., 15) rad inside ROBOT_LIMITS.

    Unmeasured (NaN) human joints count as the calibration posture (0).
    """
    robot = np.nan_to_num(np.asarray(human, dtype=float)) @ HUMAN_TO_ROBOT.T
    return np.clip(robot, ROBOT_LIMITS[:, 0], ROBOT_LIMITS[:, 1])


def _layout_to_robot(values: np.ndarray, layout: str) -> np.ndarray:
    """External joint vectors (..., n) rad → robot postures (..., 15) rad inside ROBOT_LIMITS."""
    return human_to_robot(layout_to_human(values, layout))


def human_direction_to_robot(direction: np.ndarray) -> np.ndarray:
    """Joint-space directions (..., 17) → (..., 15): the linear part of the mapping, unclamped."""
    return np.nan_to_num(np.asarray(direction, dtype=float)) @ HUMAN_TO_ROBOT.T


def layout_direction_to_human(direction: np.ndarray, layout: str) -> np.ndarray:
    """Directions (..., n) of an external layout → (..., 17); unmeasured joints 0 (no motion)."""
    return np.asarray(direction, dtype=float) @ np.nan_to_num(_layout_to_human_matrix(layout)).T
