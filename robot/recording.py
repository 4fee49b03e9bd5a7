"""A rerun recording of an execution (``synergrasp execute --rrd FILE``), in the world frame.

Entities: ``robot/arm`` (a line strip through the DH frame origins), ``robot/hand`` (each finger's
joints as a line strip), ``robot/hand_frame`` (the hand frame's axes), ``object`` (the object where the
simulation had it; the planned placement for a kinematic run), ``table``; scalars under
``plots/`` (wrist height, object height, the hand's joint torques). Timeline ``time`` (s).
"""

from __future__ import annotations

import numpy as np

from synergrasp.robot.arm import link_transforms


def _object_archetype(rr, obj: dict, centre):
    colour = [230, 110, 30]
    if obj["kind"] == "sphere":
        r = float(obj["radius"])
        return rr.Ellipsoids3D(centers=[centre], half_sizes=[[r, r, r]], colors=[colour], fill_mode="solid")
    if obj["kind"] == "cylinder":
        return rr.Cylinders3D(centers=[centre], lengths=[float(obj["height"])], radii=[float(obj["radius"])],
                              colors=[colour], fill_mode="solid")
    size = np.asarray(obj.get("size", [0.05, 0.05, 0.05]), dtype=float)
    return rr.Boxes3D(centers=[centre], half_sizes=[size / 2], colors=[colour], fill_mode="solid")


def record_execution(path, execution, plan: dict, rate_hz: float = 30.0) -> None:
    """Write the robot's motion (and the object's) to a rerun ``.rrd`` file at ``rate_hz``."""
    import rerun as rr

    from synergrasp.robot.export import motion_samples
    from synergrasp.synthesis.hand import forward_hand_frame, load_hand
    from synergrasp.viz import recording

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
    pose = forward_hand_frame(load_hand(), q[:, 7:])
    joints = np.einsum("kij,kfpj->kfpi", hand_world[:, :3, :3], pose.joints) + hand_world[:, None, None, :3, 3]
    obj = plan["object"]
    log = execution.log
    object_pos = log["object_pos"][idx] if log is not None else np.repeat([obj["centre"]], len(idx), 0)
    with recording(path) as rec:
        rec.log("table", rr.Boxes3D(centers=[[0.0, 0.0, -0.01]], half_sizes=[[0.8, 0.6, 0.01]],
                                    colors=[[200, 200, 190]]), static=True)
        for k, i in enumerate(idx):
            rec.set_time("time", duration=float(t[i]))
            rec.log("robot/arm", rr.LineStrips3D([arm_pts[k]], radii=0.03, colors=[[240, 140, 40]]))
            palm_to_bases = [np.vstack([hand_world[k, :3, 3], joints[k, f]]) for f in range(5)]
            rec.log("robot/hand", rr.LineStrips3D(palm_to_bases, radii=0.008, colors=[[70, 70, 80]]))
            rec.log("robot/hand_frame", rr.Transform3D(translation=hand_world[k, :3, 3], mat3x3=hand_world[k, :3, :3]))
            rec.log("robot/hand_frame/axes", rr.TransformAxes3D(0.05) if hasattr(rr, "TransformAxes3D") else
                    rr.Arrows3D(vectors=np.eye(3) * 0.05, colors=[[255, 0, 0], [0, 255, 0], [0, 0, 255]]))
            rec.log("object", _object_archetype(rr, obj, object_pos[k]))
            rec.log("plots/wrist_z", rr.Scalars(float(hand_world[k, 2, 3])))
            rec.log("plots/object_z", rr.Scalars(float(object_pos[k][2])))
            if samples["effort"] is not None:
                rec.log("plots/hand_torque_nm", rr.Scalars(samples["effort"][i, 7:]))
