"""Rerun logging of an execution (``synergrasp execute --rrd FILE``, the demo), in the world frame.

:func:`log_execution` logs into an open ``rerun.RecordingStream``, every entity under ``prefix``
(so several executions share one recording): ``<prefix>/arm`` (a line strip through the DH frame
origins), ``<prefix>/hand`` (each finger's joints as a line strip), ``<prefix>/hand_frame`` (the hand
frame's axes), ``<prefix>/object`` (the object where the simulation had it; the planned placement
for a kinematic run), ``<prefix>/table``; scalars under ``<prefix>/plots/`` (wrist height, object
height, the hand's joint torques). Timeline ``time`` (s from the execution's start).
:func:`record_execution` writes one execution to its own ``.rrd`` file.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from synergrasp.robot.arm import link_transforms

if TYPE_CHECKING:
    from synergrasp.synthesis.plan import GraspPlan


def _object_archetype(rr, obj: dict, centre):
    color = [230, 110, 30]
    if obj["kind"] == "sphere":
        r = float(obj["radius"])
        return rr.Ellipsoids3D(centers=[centre], half_sizes=[[r, r, r]], colors=[color], fill_mode="solid")
    if obj["kind"] == "cylinder":
        return rr.Cylinders3D(centers=[centre], lengths=[float(obj["height"])], radii=[float(obj["radius"])],
                              colors=[color], fill_mode="solid")
    size = np.asarray(obj.get("size", [0.05, 0.05, 0.05]), dtype=float)
    return rr.Boxes3D(centers=[centre], half_sizes=[size / 2], colors=[color], fill_mode="solid")


def log_execution(rec, execution, plan: GraspPlan, prefix: str = "robot", rate_hz: float = 30.0) -> None:
    """Log the robot's motion (and the object's) into the recording stream ``rec`` at ``rate_hz``,
    every entity under ``prefix``."""
    import rerun as rr

    from synergrasp.robot.export import motion_samples
    from synergrasp.robot_hand.model import forward_hand_frame, hand_model

    p = prefix.strip("/")
    samples = motion_samples(execution)
    t = samples["t"]
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    idx = np.arange(0, len(t), max(int(round(1.0 / (rate_hz * dt))), 1))
    m = execution.motion
    q = samples["q"][idx]
    frames = link_transforms(q[:, :7])                                  # (K, 8, 4, 4) base frame
    base = m.robot_base_world
    arm_pts = np.einsum("ij,kmj->kmi", base[:3, :3], frames[:, :, :3, 3]) + base[:3, 3]
    hand_world = base @ frames[:, 7] @ m.mount                          # (K, 4, 4)
    pose = forward_hand_frame(hand_model(), q[:, 7:])
    joints = np.einsum("kij,kfpj->kfpi", hand_world[:, :3, :3], pose.joints) + hand_world[:, None, None, :3, 3]
    obj = plan.object
    log = execution.log
    object_pos = log["object_pos"][idx] if log is not None else np.repeat([obj["centre"]], len(idx), 0)
    centre = np.asarray(obj["centre"], dtype=float)
    table_centre = [(centre[0] + base[0, 3]) / 2, (centre[1] + base[1, 3]) / 2, -0.01]
    rec.log(f"{p}/table", rr.Boxes3D(centers=[table_centre], half_sizes=[[0.8, 0.6, 0.01]],
                                     colors=[[200, 200, 190]]), static=True)
    axes = (rr.TransformAxes3D(0.05) if hasattr(rr, "TransformAxes3D") else
            rr.Arrows3D(vectors=np.eye(3) * 0.05, colors=[[255, 0, 0], [0, 255, 0], [0, 0, 255]]))
    rec.log(f"{p}/hand_frame/axes", axes, static=True)
    for k, i in enumerate(idx):
        rec.set_time("time", duration=float(t[i]))
        rec.log(f"{p}/arm", rr.LineStrips3D([arm_pts[k]], radii=0.03, colors=[[240, 140, 40]]))
        palm_to_tips = [np.vstack([hand_world[k, :3, 3], joints[k, f]]) for f in range(5)]
        rec.log(f"{p}/hand", rr.LineStrips3D(palm_to_tips, radii=0.008, colors=[[70, 70, 80]]))
        rec.log(f"{p}/hand_frame", rr.Transform3D(translation=hand_world[k, :3, 3], mat3x3=hand_world[k, :3, :3]))
        rec.log(f"{p}/object", _object_archetype(rr, obj, object_pos[k]))
        rec.log(f"{p}/plots/wrist_z", rr.Scalars(float(hand_world[k, 2, 3])))
        rec.log(f"{p}/plots/object_z", rr.Scalars(float(object_pos[k][2])))
        if samples["effort"] is not None:
            rec.log(f"{p}/plots/hand_torque_nm", rr.Scalars(samples["effort"][i, 7:]))


def record_execution(path, execution, plan: GraspPlan, prefix: str = "robot", rate_hz: float = 30.0) -> None:
    """Write one execution to the rerun ``.rrd`` file ``path`` (see :func:`log_execution`)."""
    from synergrasp.viz.recording import recording

    with recording(path) as rec:
        log_execution(rec, execution, plan, prefix, rate_hz)
