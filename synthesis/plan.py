"""The grasp plan file (``"format": "synergrasp.plan/1"``): what synthesis hands the robot.

A plan is kept as a plain dict with the fields of DESIGN.md; :func:`validate_plan` checks the
ones a consumer relies on, so a foreign or truncated file is one clear error.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from synergrasp.atomic import read_json, write_json
from synergrasp.errors import FormatError

FORMAT = "synergrasp.plan/1"
OBJECT_KINDS = {"sphere": ("radius",), "cylinder": ("radius", "height"), "box": ("size",), "mesh": ()}
REQUIRED = [
    "object", "amplitudes", "wrist_world", "wrist_robot_base", "preshape", "closed", "quality", "alpha",
    "trace", "collision_free", "preshape_contacts", "closed_contacts", "epsilon", "settings", "seed",
]


def _finite_vector(value, length: int, what: str) -> list[float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise FormatError(f"plan: {what} is not a list of numbers") from None
    if arr.shape != (length,) or not np.all(np.isfinite(arr)):
        raise FormatError(f"plan: {what} must be {length} finite numbers")
    return arr.tolist()


def _pose(value, what: str) -> dict:
    if not isinstance(value, dict) or "xyz" not in value or "rpy" not in value:
        raise FormatError(f"plan: {what} must be {{xyz, rpy}}")
    return {"xyz": _finite_vector(value["xyz"], 3, f"{what}.xyz"), "rpy": _finite_vector(value["rpy"], 3, f"{what}.rpy")}


def validate_plan(plan: dict) -> dict:
    """Check a plan dict against the format; returns it unchanged or raises :class:`FormatError`."""
    if not isinstance(plan, dict) or plan.get("format") != FORMAT:
        raise FormatError(f"not a grasp plan (expected \"format\": \"{FORMAT}\")")
    missing = [k for k in REQUIRED if k not in plan]
    if missing:
        raise FormatError(f"plan lacks {', '.join(missing)}")
    obj = plan["object"]
    if not isinstance(obj, dict) or obj.get("kind") not in OBJECT_KINDS:
        raise FormatError(f"plan: object.kind must be one of {', '.join(OBJECT_KINDS)}")
    for key in OBJECT_KINDS[obj["kind"]]:
        if key not in obj:
            raise FormatError(f"plan: a {obj['kind']} object needs {key!r}")
    _finite_vector(obj.get("centre"), 3, "object.centre")
    _pose(plan["wrist_world"], "wrist_world")
    _pose(plan["wrist_robot_base"], "wrist_robot_base")
    for key in ("preshape", "closed"):
        joints = plan[key]
        if not isinstance(joints, dict) or not joints:
            raise FormatError(f"plan: {key} must map joint names to radians")
        _finite_vector(list(joints.values()), len(joints), key)
    return plan


def save_plan(path: str | Path, plan: dict) -> None:
    """Validate and write a plan atomically."""
    write_json(path, validate_plan({"format": FORMAT, **plan}))


def load_plan(path: str | Path) -> dict:
    """Read and validate a plan file."""
    return validate_plan(read_json(path))
