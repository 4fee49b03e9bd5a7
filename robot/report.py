"""The execution report (``"format": "synergrasp.execution/1"``): what the robot stage hands back.

:class:`ExecutionReport` is the report as a frozen record; :meth:`ExecutionReport.to_dict` gives
the file's fields in the file's order (the fields of the physics only when they were simulated).
The joint paths planned and the simulation's per-step arrays ride along in ``motion`` and ``log``
for the exporters; they are not part of the file.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

from synergrasp.errors import FormatError

if TYPE_CHECKING:
    from synergrasp.robot.execute import MotionPlan

FORMAT = "synergrasp.execution/1"
#: Fields of the file written only when set (the kinematic mode has none of them).
_SIMULATED = (
    "arm_joints_reached", "closed_posture", "preshape_stopped_fingers", "closed_links", "fingers_in_contact",
    "object_mass_kg", "envelop_travel_m", "envelop_palm_contact", "closing_hand_force_n",
    "closing_hand_force_to_weight", "hold_hand_force_n", "contact_loads_closed", "contact_loads_hold", "support_load_n", "grip_force_n",
    "object_rise_m", "object_slip_m", "object_hold_drift_m", "object_moved_before_lift_m",
    "sim_ok", "sim_problem", "disturbance",
)
_NOT_IN_FILE = ("motion", "log", "extra")
#: The JSON type each field of the file must have (a simulated-only field may also be null).
_NUMBER, _BOOL, _DICT, _LIST, _STR = "a number", "true or false", "an object", "a list", "a string"
_KINDS = {
    "arm_joints": _DICT, "mount": _LIST, "wrist_reached": _DICT, "wrist_planned": _DICT,
    "wrist_position_error_m": _NUMBER, "wrist_orientation_error_rad": _NUMBER, "preshape_joint_error_rad": _DICT,
    "torques_nm": _DICT, "lifted": _BOOL, "held": _BOOL, "timings": _DICT, "sim": _STR, "physics": _BOOL,
    "arm_joints_reached": _DICT, "closed_posture": _DICT, "closed_links": _LIST, "object_mass_kg": _NUMBER,
    "envelop_travel_m": _NUMBER, "envelop_palm_contact": _BOOL, "closing_hand_force_n": _LIST,
    "closing_hand_force_to_weight": _NUMBER, "hold_hand_force_n": _LIST, "grip_force_n": _NUMBER,
    "object_rise_m": _NUMBER, "object_slip_m": _NUMBER, "object_hold_drift_m": _NUMBER,
    "object_moved_before_lift_m": _NUMBER, "support_load_n": _DICT, "sim_ok": _BOOL, "sim_problem": _STR, "disturbance": _DICT,
    "clik_final_position_error_m": _NUMBER, "clik_final_orientation_error_rad": _NUMBER,
    "preshape_commanded": _DICT, "preshape_opening": _NUMBER, "approach_clearance_m": _NUMBER,
}
_IS = {
    _NUMBER: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    _BOOL: lambda v: isinstance(v, bool), _DICT: lambda v: isinstance(v, dict),
    _LIST: lambda v: isinstance(v, list), _STR: lambda v: isinstance(v, str),
}


def _check(data: dict) -> None:
    """Every known field has its fixed JSON type; the wrist poses are 3 + 3 numbers; ``sim`` is one of
    the two simulators. One :class:`FormatError` line naming the first field that is wrong."""
    for name, kind in _KINDS.items():
        if name not in data or (data[name] is None and name in _SIMULATED):
            continue
        if not _IS[kind](data[name]):
            raise FormatError(f"execution report: {name} must be {kind}, not {_json_type(data[name])}")
    for name in ("wrist_reached", "wrist_planned"):
        pose = data.get(name)
        if isinstance(pose, dict) and not all(
                isinstance(pose.get(k), list) and len(pose[k]) == 3 and all(map(_IS[_NUMBER], pose[k]))
                for k in ("xyz", "rpy")):
            raise FormatError(f"execution report: {name} must have xyz and rpy, 3 numbers each")
    if "sim" in data and data["sim"] not in ("mujoco", "kinematic"):
        raise FormatError(f"execution report: sim must be mujoco or kinematic, not {data['sim']!r}")


def _json_type(value: Any) -> str:
    """The JSON name of a value's type, for error lines."""
    return {bool: "true/false", int: "a number", float: "a number", str: "a string", list: "a list",
            dict: "an object", type(None): "null"}.get(type(value), type(value).__name__)


@dataclass(frozen=True, kw_only=True)
class ExecutionReport:
    """What the robot did with a plan (robot/execute.py's docstring describes each field): arm joints
    at the end (rad), the wrist reached vs planned in the robot base frame (m, rad), the preshape's
    joint errors and the closing's torques per hand joint (mean, sd; rad, N·m), whether it lifted,
    and whether it held: lifted and passed the disturbance test (``disturbance``:
    {passed, per_axis, max_penetration_mm, contacts, force_n, duration_s}). ``sim_ok`` false (with
    ``sim_problem``, one line) marks an unphysical run, which neither lifted nor held. Reports
    written before these fields read with ``held`` false and the rest None."""

    arm_joints: dict
    mount: list                      # (4, 4) hand on flange, row-major
    wrist_reached: dict
    wrist_planned: dict
    wrist_position_error_m: float
    wrist_orientation_error_rad: float
    preshape_joint_error_rad: dict
    torques_nm: dict
    lifted: bool
    held: bool = False
    timings: dict
    sim: str                         # mujoco | kinematic
    physics: bool
    arm_joints_reached: dict | None = None
    closed_posture: dict | None = None
    preshape_stopped_fingers: Any = None
    closed_links: list | None = None
    fingers_in_contact: Any = None
    object_mass_kg: float | None = None
    envelop_travel_m: float | None = None
    envelop_palm_contact: bool | None = None
    closing_hand_force_n: list | None = None
    closing_hand_force_to_weight: float | None = None
    hold_hand_force_n: list | None = None
    contact_loads_closed: list | None = None
    contact_loads_hold: list | None = None
    support_load_n: dict | None = None
    grip_force_n: float | None = None
    object_rise_m: float | None = None
    object_slip_m: float | None = None
    object_hold_drift_m: float | None = None
    object_moved_before_lift_m: float | None = None
    sim_ok: bool | None = None
    sim_problem: str | None = None
    disturbance: dict | None = None
    clik_final_position_error_m: float
    clik_final_orientation_error_rad: float
    preshape_commanded: dict
    preshape_opening: float
    approach_clearance_m: float
    extra: dict = field(default_factory=dict)          # fields of a file this version does not know
    motion: MotionPlan | None = field(default=None, repr=False, compare=False)
    log: dict | None = field(default=None, repr=False, compare=False)   # the simulation's per-step arrays

    def to_dict(self) -> dict:
        out = {"format": FORMAT}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _NOT_IN_FILE or (f.name in _SIMULATED and value is None):
                continue
            out[f.name] = value
        return out | self.extra

    @classmethod
    def from_dict(cls, data: dict) -> "ExecutionReport":
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise FormatError(f"not an execution report (expected \"format\": \"{FORMAT}\")")
        _check(data)
        names = {f.name for f in fields(cls)} - set(_NOT_IN_FILE)
        try:
            return cls(**{k: v for k, v in data.items() if k in names},
                       extra={k: v for k, v in data.items() if k not in names and k != "format"})
        except TypeError as exc:
            raise FormatError(f"execution report: {exc}") from None
