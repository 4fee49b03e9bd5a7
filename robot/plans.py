"""Hand-built grasp plans for the robot's tests and benchmark (when no synthesised plan is at hand).

A hand-built plan places the hand by hand: the object's centre at a chosen point of the hand frame
(in front of the palm, below the finger bases), the wrist on the object's −Y side with the palm
(+Y of the hand frame) towards it and the fingers along +X, and a mildly flexed preshape. It follows
the plan format (docs/formats.md); the fields only synthesis can fill (Q, trace, contacts, ε) are
marked as not computed.
"""

from __future__ import annotations

import numpy as np

from synergrasp.hardware import default_mount, default_robot_base
from synergrasp.robot.hand import JOINT_NAMES
from synergrasp.rotations import matrix_to_rpy, pose_matrix, rpy_to_matrix
from synergrasp.synthesis.plan import GraspPlan

#: Object centre in the hand frame (m) per object: in front of the palm (whose surface is at
#: Y = 5 mm), under the finger bases (X ≈ 0.12), so the fingers wrap it and the thumb closes over it.
#: The cylinder is held near its top with the thumb's base just above its lid, because the thumb's
#: base stands 6 cm out of the palm where a grasp at mid-height would put the cylinder's wall.
#: Chosen by simulating a grid of placements: each keeps ≥ 7 mm between the open or preshaped hand
#: and the object, and it and its ±5 mm neighbours lift the object with the hand turned 0, ±10°.
GRASPS = {
    "ball": {"object": {"kind": "sphere", "radius": 0.03, "centre": [0.0, 0.0, 0.13]},
             "in_hand": [0.105, 0.045, 0.003], "wrist_rpy": [0.0, 0.0, 0.0]},
    "cylinder": {"object": {"kind": "cylinder", "radius": 0.04, "height": 0.22, "centre": [0.0, 0.0, 0.11]},
                 "in_hand": [0.095, 0.06, -0.085], "wrist_rpy": [0.0, 0.0, 0.0]},
}

PRESHAPE = {"abd": 0.0, "mcp": 0.25, "pip": 0.2}
THUMB_PRESHAPE = {"thumb_abd": 0.0, "thumb_mcp": 0.2, "thumb_pip": 0.2}


def handbuilt_plan(name: str, robot_base: dict | None = None, in_hand=None, wrist_rpy=None, centre=None) -> GraspPlan:
    """A plan for the catalogue object ``name`` ('ball' or 'cylinder').

    in_hand: (3,) m object centre in the hand frame; wrist_rpy: (3,) rad hand orientation in the world;
    centre: (3,) m the object's centre in the world; robot_base: {xyz, rpy} of the arm in the world.
    """
    spec = GRASPS[name]
    obj = dict(spec["object"])
    if centre is not None:
        obj["centre"] = [float(v) for v in centre]
    base = robot_base or default_robot_base()
    rpy = np.asarray(spec["wrist_rpy"] if wrist_rpy is None else wrist_rpy, dtype=float)
    rot = rpy_to_matrix(rpy)
    offset = np.asarray(spec["in_hand"] if in_hand is None else in_hand, dtype=float)
    wrist_xyz = np.asarray(obj["centre"], dtype=float) - rot @ offset
    wrist_world = pose_matrix(wrist_xyz, rpy)
    base_world = pose_matrix(base["xyz"], base["rpy"])
    wrist_base = np.linalg.inv(base_world) @ wrist_world
    preshape = {n: (THUMB_PRESHAPE[n] if n in THUMB_PRESHAPE else PRESHAPE[n.split("_")[1]]) for n in JOINT_NAMES}
    return GraspPlan(
        object=obj,
        amplitudes=[],
        wrist_world={"xyz": wrist_xyz.tolist(), "rpy": rpy.tolist()},
        wrist_robot_base={"xyz": wrist_base[:3, 3].tolist(), "rpy": matrix_to_rpy(wrist_base[:3, :3]).tolist()},
        preshape=preshape,
        closed=dict(preshape),
        quality=None,
        alpha=0.05,
        trace=[],
        collision_free=True,
        preshape_contacts=[],
        closed_contacts=[],
        epsilon=None,
        settings={"robot_base_world": base, "mount": default_mount().tolist(), "source": "hand-built (robot stage)"},
        seed=0,
    )


def handbuilt_plans() -> list[tuple[str, GraspPlan]]:
    """A few realistic plans per object: the default placement, the hand turned ±10° about the
    vertical, and the object moved 5 cm on the table. Returns (label, plan) pairs."""
    out = []
    for name in GRASPS:
        centre = np.asarray(GRASPS[name]["object"]["centre"], dtype=float)
        out.append((f"{name}", handbuilt_plan(name)))
        for yaw in (-10.0, 10.0):
            out.append((f"{name} yaw {yaw:+.0f}°", handbuilt_plan(name, wrist_rpy=[0.0, 0.0, np.radians(yaw)])))
        out.append((f"{name} at +5 cm x", handbuilt_plan(name, centre=centre + [0.05, 0.0, 0.0])))
        out.append((f"{name} at +5 cm y", handbuilt_plan(name, centre=centre + [0.0, 0.05, 0.0])))
    return out
