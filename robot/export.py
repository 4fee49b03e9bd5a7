"""Export of an execution's motion for a real controller: MCAP (ROS 2) and CSV.

MCAP (ROS 2 profile, CDR):

- ``/arm/joint_trajectory`` and ``/hand/joint_trajectory``: one ``trajectory_msgs/msg/JointTrajectory``
  per planned phase (arm: reach, approach, lift; hand: preshape), every control sample a point with positions,
  velocities and ``time_from_start``; the message's stamp is the phase's start;
- ``/joint_states``: ``sensor_msgs/msg/JointState`` of the 22 joints (arm a1…a7, then the 15 hand
  joints) as simulated (position, velocity, effort = applied motor torque), every ``state_every``
  control steps; for a kinematic run, the planned joints.

Times are nanoseconds from the start of the execution (plus ``t0_ns``).

CSV: one row per control step: ``t``, ``phase``, the 22 joint positions, then ``*_vel`` and
``*_effort`` columns (efforts empty for a kinematic run).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from synergrasp.atomic import atomic_path
from synergrasp.robot.arm import JOINT_NAMES as ARM_JOINTS
from synergrasp.robot.hand import JOINT_NAMES as HAND_JOINTS

JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
JOINT_STATE = "sensor_msgs/msg/JointState"

_SEP = "=" * 80 + "\n"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_DURATION = "MSG: builtin_interfaces/Duration\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_POINT = (
    "MSG: trajectory_msgs/JointTrajectoryPoint\nfloat64[] positions\nfloat64[] velocities\n"
    "float64[] accelerations\nfloat64[] effort\nbuiltin_interfaces/Duration time_from_start\n"
)
SCHEMAS = {
    JOINT_TRAJECTORY: (
        "std_msgs/Header header\nstring[] joint_names\nJointTrajectoryPoint[] points\n"
        + _SEP + _HEADER + _SEP + _TIME + _SEP + _POINT + _SEP + _DURATION
    ),
    JOINT_STATE: (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
        + _SEP + _HEADER + _SEP + _TIME
    ),
}


def _stamp(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}


def _trajectory_msg(names, t: np.ndarray, q: np.ndarray, dq: np.ndarray, stamp_ns: int, frame: str) -> dict:
    t = np.asarray(t) - t[0]
    points = [
        {"positions": q[k].tolist(), "velocities": dq[k].tolist(), "accelerations": [], "effort": [],
         "time_from_start": _stamp(int(round(t[k] * 1e9)))}
        for k in range(len(t))
    ]
    return {"header": {"stamp": _stamp(stamp_ns), "frame_id": frame}, "joint_names": list(names), "points": points}


def motion_samples(execution) -> dict:
    """Per-step arrays of the executed (simulated) or planned (kinematic) motion.

    Returns t (N,) s, phase (N,) str, q (N, 22), dq (N, 22), effort (N, 22) or None.
    """
    log = execution.log
    if log is not None:
        q = np.hstack([log["q_arm"], log["q_hand"]])
        dq = np.hstack([log["dq_arm"], log["dq_hand"]])
        effort = np.hstack([log["tau_arm"], log["tau_hand"]])
        return {"t": log["t"], "phase": log["phase"], "q": q, "dq": dq, "effort": effort}
    m = execution.motion
    reach, approach, lift = m.reach, m.approach, m.lift
    n_r, n_p, n_a, n_l = len(reach.t), len(m.preshape_t), len(approach.t), len(lift.t)
    dt = float(reach.t[1] - reach.t[0])
    q_arm = np.vstack([reach.q, np.repeat(reach.q[-1:], n_p, 0), approach.q, lift.q])
    dq_arm = np.vstack([reach.dq, np.zeros((n_p, 7)), approach.dq, lift.dq])
    q_hand = np.vstack([np.repeat(m.hand_start[None], n_r, 0), m.preshape_q,
                        np.repeat(m.preshape_open[None], n_a, 0), np.repeat(m.preshape[None], n_l, 0)])
    dq_hand = np.vstack([np.zeros((n_r, 15)), m.preshape_dq, np.zeros((n_a + n_l, 15))])
    phase = np.array(["reach"] * n_r + ["preshape"] * n_p + ["approach"] * n_a + ["lift"] * n_l)
    t = dt * np.arange(len(phase))
    return {"t": t, "phase": phase, "q": np.hstack([q_arm, q_hand]), "dq": np.hstack([dq_arm, dq_hand]), "effort": None}


def write_mcap(path: str | Path, execution, state_every: int = 10, t0_ns: int = 0) -> dict:
    """Write the motion as ROS 2 MCAP; returns the message counts per topic."""
    from mcap_ros2.writer import Writer

    samples = motion_samples(execution)
    m = execution.motion
    t_all, phase = samples["t"], samples["phase"]
    names = list(ARM_JOINTS) + list(HAND_JOINTS)
    counts = {"/arm/joint_trajectory": 0, "/hand/joint_trajectory": 0, "/joint_states": 0}

    def start_of(name: str) -> int:
        idx = np.flatnonzero(phase == name)
        return t0_ns + int(round(float(t_all[idx[0]]) * 1e9)) if len(idx) else t0_ns

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        writer = Writer(fh)
        traj = writer.register_msgdef(JOINT_TRAJECTORY, SCHEMAS[JOINT_TRAJECTORY])
        state = writer.register_msgdef(JOINT_STATE, SCHEMAS[JOINT_STATE])
        for topic, jnames, phase_name, (t, q, dq) in (
            ("/arm/joint_trajectory", ARM_JOINTS, "reach", (m.reach.t, m.reach.q, m.reach.dq)),
            ("/hand/joint_trajectory", HAND_JOINTS, "preshape", (m.preshape_t, m.preshape_q, m.preshape_dq)),
            ("/arm/joint_trajectory", ARM_JOINTS, "approach", (m.approach.t, m.approach.q, m.approach.dq)),
            ("/arm/joint_trajectory", ARM_JOINTS, "lift", (m.lift.t, m.lift.q, m.lift.dq)),
        ):
            stamp = start_of(phase_name)
            writer.write_message(topic, traj, _trajectory_msg(jnames, t, q, dq, stamp, "lwr_base_link"),
                                 log_time=stamp, publish_time=stamp)
            counts[topic] += 1
        effort = samples["effort"]
        for k in range(0, len(t_all), max(int(state_every), 1)):
            stamp = t0_ns + int(round(float(t_all[k]) * 1e9))
            msg = {
                "header": {"stamp": _stamp(stamp), "frame_id": ""},
                "name": names,
                "position": samples["q"][k].tolist(),
                "velocity": samples["dq"][k].tolist(),
                "effort": effort[k].tolist() if effort is not None else [],
            }
            writer.write_message("/joint_states", state, msg, log_time=stamp, publish_time=stamp)
            counts["/joint_states"] += 1
        writer.finish()
    return counts


def write_csv(path: str | Path, execution) -> int:
    """Write the motion as CSV (one row per control step); returns the number of rows."""
    import pandas as pd

    samples = motion_samples(execution)
    names = list(ARM_JOINTS) + list(HAND_JOINTS)
    columns = {"t": samples["t"], "phase": samples["phase"]}
    columns.update({n: samples["q"][:, k] for k, n in enumerate(names)})
    columns.update({f"{n}_vel": samples["dq"][:, k] for k, n in enumerate(names)})
    effort = samples["effort"]
    columns.update({f"{n}_effort": (effort[:, k] if effort is not None else np.nan) for k, n in enumerate(names)})
    frame = pd.DataFrame(columns)
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.9g")
    return len(frame)
