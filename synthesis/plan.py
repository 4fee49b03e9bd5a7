"""The grasp plan (``"format": "synergrasp.plan/1"``): what synthesis hands the robot.

:class:`GraspPlan` is the plan as a frozen record; :meth:`GraspPlan.to_dict` gives the file's
fields in the file's order and :meth:`GraspPlan.from_dict` checks every field a consumer uses and
every field whose type is fixed (positive object sizes, numeric amplitudes, ...), so a foreign,
truncated or hand-edited file is one clear error before any motion. :class:`Verification` is the plan's record of
its check in simulation (written by the robot stage, ``robot/verify.py``); it lives beside the plan
because it is part of the plan's file and synthesis does not import the robot stage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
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


def _numbers(value, what: str) -> np.ndarray:
    """A number or list of numbers, all finite (bools and text refused)."""
    if isinstance(value, (bool, str)) or (isinstance(value, list) and any(isinstance(v, (bool, str)) for v in value)):
        raise FormatError(f"plan: {what} must be numbers, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise FormatError(f"plan: {what} must be numbers, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise FormatError(f"plan: {what} must be finite numbers")
    return arr


def _pose(value, what: str) -> dict:
    if not isinstance(value, dict) or "xyz" not in value or "rpy" not in value:
        raise FormatError(f"plan: {what} must be {{xyz, rpy}}")
    return {"xyz": _finite_vector(value["xyz"], 3, f"{what}.xyz"), "rpy": _finite_vector(value["rpy"], 3, f"{what}.rpy")}


#: kg/m³, the object's density when none is given: a hollow plastic or light wooden object (the
#: simulation's mass is volume × density; a plan stores its value as ``density_kg_m3``).
DEFAULT_DENSITY_KG_M3 = 300.0


def check_density(value, what: str = "density") -> float:
    """The density (kg/m³) as a float, or :class:`FormatError` unless finite and positive."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise FormatError(f"{what} must be a number (kg/m³), got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise FormatError(f"{what} must be positive (kg/m³), got {value!r}")
    return v


def _validate(plan: dict) -> None:
    """Check a plan dict against the format; raises :class:`FormatError`."""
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
        sizes = np.atleast_1d(_numbers(obj[key], f"object.{key}"))
        if sizes.size == 0 or np.any(sizes <= 0):
            raise FormatError(f"plan: object.{key} must be positive (m), got {obj[key]}")
    _finite_vector(obj.get("centre"), 3, "object.centre")
    if _numbers(plan["amplitudes"], "amplitudes").ndim != 1:  # empty for a hand-built plan (robot.plans)
        raise FormatError("plan: amplitudes must be a list of numbers (rad)")
    if _numbers(plan["alpha"], "alpha").ndim != 0 or plan["alpha"] <= 0:
        raise FormatError(f"plan: alpha must be a positive number (m), got {plan['alpha']!r}")
    for key in ("quality", "epsilon"):  # null in a hand-built plan
        if plan[key] is not None and _numbers(plan[key], key).ndim != 0:
            raise FormatError(f"plan: {key} must be a number or null")
    if not isinstance(plan["collision_free"], bool):
        raise FormatError(f"plan: collision_free must be true or false, got {plan['collision_free']!r}")
    for key in ("trace", "preshape_contacts", "closed_contacts"):
        if not isinstance(plan[key], list):
            raise FormatError(f"plan: {key} must be a list")
    _pose(plan["wrist_world"], "wrist_world")
    _pose(plan["wrist_robot_base"], "wrist_robot_base")
    for key in ("preshape", "closed"):
        joints = plan[key]
        if not isinstance(joints, dict) or not joints:
            raise FormatError(f"plan: {key} must map joint names to radians")
        _finite_vector(list(joints.values()), len(joints), key)
    if not isinstance(plan["settings"], dict):
        raise FormatError("plan: settings must be an object")
    if plan.get("verification") is not None and not isinstance(plan["verification"], dict):
        raise FormatError("plan: verification must be an object")
    if plan.get("density_kg_m3") is not None:
        check_density(plan["density_kg_m3"], "plan: density_kg_m3")
    margin = plan.get("hold_margin")
    if margin is not None and (_numbers(margin, "hold_margin").ndim != 0 or not math.isfinite(margin) or margin < 0):
        raise FormatError(f"plan: hold_margin must be a number ≥ 0 (object weights), got {margin!r}")


@dataclass(frozen=True)
class Verification:
    """A plan's check in simulation (robot/verify.py): the runs of the chosen candidate and of
    every candidate tried (``tried``: chain_seed, rank, kind, quality, lifted_runs, held_runs[,
    refused]). ``passed``: held (lifted and through the disturbance test) in every run;
    ``held_runs`` is None in plans verified before the check asked for the hold (lifted only)."""

    sim: str
    passed: bool
    lifted_runs: int
    runs: int
    candidates_tried: int
    chains_annealed: int
    position_m: float
    angle_rad: float
    workers: int
    wall_s: float
    tried: tuple[dict, ...] = ()
    held_runs: int | None = None

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)} | {"tried": [dict(t) for t in self.tried]}

    @classmethod
    def from_dict(cls, data: dict) -> "Verification":
        if not isinstance(data, dict):
            raise FormatError("plan: verification must be an object")
        try:
            return cls(**{f.name: data[f.name] for f in fields(cls) if f.name not in ("tried", "held_runs")},
                       tried=tuple(dict(t) for t in data.get("tried", ())), held_runs=data.get("held_runs"))
        except KeyError as exc:
            raise FormatError(f"plan: verification lacks {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise FormatError(f"plan: verification has a malformed field: {exc}") from None


#: Fields written only when set (a hand-built plan has none of them).
_OPTIONAL = ("obstacles", "contacts", "grasp_type", "warnings", "timings", "verification", "density_kg_m3",
             "hold_margin")


@dataclass(frozen=True, kw_only=True)
class GraspPlan:
    """A grasp plan: the object, the eigengrasp amplitudes, the wrist pose (world and robot base,
    m / rad roll-pitch-yaw), the preshape and closed postures (joint name → rad), Q, the annealing's
    trace, the contacts and ε. ``settings`` is the planner's settings record as written (with the
    bounds used and the final choice under ``selection``); ``extra`` keeps fields of a file this
    version does not know, so a round trip loses nothing."""

    object: dict
    obstacles: list | None = None     # the stand and other solids of the scene (collisions)
    amplitudes: list
    wrist_world: dict
    wrist_robot_base: dict
    preshape: dict
    closed: dict
    quality: float | None
    alpha: float
    trace: list
    collision_free: bool
    preshape_contacts: list
    closed_contacts: list
    contacts: int | None = None
    epsilon: float | None
    grasp_type: str | None = None
    settings: dict
    seed: int
    warnings: tuple[str, ...] | None = None
    timings: dict | None = None
    density_kg_m3: float | None = None  # the object's, for its simulated mass (None: the simulation's default)
    hold_margin: float | None = None    # object weights the closed grasp carries through the disturbance test (hold.py)
    verification: Verification | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.warnings is not None and not isinstance(self.warnings, tuple):
            object.__setattr__(self, "warnings", tuple(self.warnings))
        _validate(self.to_dict())

    @property
    def selection(self) -> dict:
        """The planner's final choice (synthesis/selection.py; empty for a hand-built plan):
        rank, holds, kind, best_q, kept, closings, epsilon_evaluations, chains, chain_seed."""
        return self.settings.get("selection", {})

    def to_dict(self) -> dict:
        out = {"format": FORMAT}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "extra" or (f.name in _OPTIONAL and value is None):
                continue
            if f.name == "warnings":
                value = list(value)
            elif f.name == "verification":
                value = value.to_dict()
            out[f.name] = value
        return out | self.extra

    @classmethod
    def from_dict(cls, data: dict) -> "GraspPlan":
        _validate(data)
        names = {f.name for f in fields(cls)} - {"extra"}
        kwargs = {k: v for k, v in data.items() if k in names}
        if kwargs.get("verification") is not None:
            kwargs["verification"] = Verification.from_dict(kwargs["verification"])
        return cls(**kwargs, extra={k: v for k, v in data.items() if k not in names and k != "format"})



def save_plan(path: str | Path, plan: GraspPlan) -> None:
    """Write a plan atomically."""
    write_json(path, plan.to_dict())


def load_plan(path: str | Path) -> GraspPlan:
    """Read and check a plan file."""
    return GraspPlan.from_dict(read_json(path))
