"""Tracking figures against a generated session's truth (used by the track benchmark and the demo).

Per session, :func:`compare_trajectory` sums squared errors over the frames the tracker reports as
``tracking`` (calibration and lost frames excluded; hidden joints included, their error being what
the filter's prior gives). :func:`pooled_figures` pools them over sessions into RMS figures:

- ``joint_rmse_deg``: RMS over joints and tracking frames;
- ``grasp_posture_error_deg``: RMS over joints of the extracted grasp posture against the true mean
  posture over the same frames (sessions without a grasp are counted in ``grasps_found``);
- ``wrist_position_rmse_mm`` / ``wrist_orientation_rmse_deg``: the wrist in the camera frame
  (orientation error = geodesic angle);
- ``tracked_fraction``: tracking frames / frames after the calibration window.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from synergrasp.datasets.truth import Truth, read_truth
from synergrasp.estimation.handmodel import JOINT_NAMES, WRIST_NAMES


def geodesic_angle(rpy_a: np.ndarray, rpy_b: np.ndarray) -> np.ndarray:
    """Angle (rad) of the rotation between orientations (..., 3) rpy a and b."""
    a = Rotation.from_euler("xyz", np.asarray(rpy_a, float).reshape(-1, 3))
    b = Rotation.from_euler("xyz", np.asarray(rpy_b, float).reshape(-1, 3))
    return (a.inv() * b).magnitude().reshape(np.shape(rpy_a)[:-1])


def compare_trajectory(trajectory: pd.DataFrame, truth: Truth | str, grasp_joints: np.ndarray | None = None,
                       grasp_window: tuple[int, int] | None = None) -> dict:
    """One session's error sums against its truth parquet.

    trajectory: the tracker's table (DESIGN.md columns); truth: a Truth or the path of its parquet; grasp_joints (17,) rad and grasp_window
    (first, last frame) of the extracted grasp, if any. Returns sums and counts for pooling, plus
    ``joint_sq_err`` (17,) rad² (mean over tracking frames, NaN without any).
    """
    truth = (truth if isinstance(truth, Truth) else read_truth(truth)).table.set_index("frame")
    traj = trajectory.set_index("frame")
    frames = traj.index.intersection(truth.index)
    traj, true = traj.loc[frames], truth.loc[frames]
    status = traj["status"].to_numpy()
    ok = status == "tracking"
    err = traj[JOINT_NAMES].to_numpy(float) - true[JOINT_NAMES].to_numpy(float)
    dpos = traj[WRIST_NAMES[:3]].to_numpy(float) - true[WRIST_NAMES[:3]].to_numpy(float)
    drot = geodesic_angle(traj[WRIST_NAMES[3:]].to_numpy(float), true[WRIST_NAMES[3:]].to_numpy(float))
    row = {
        "frames": int(len(frames)),
        "tracking": int(ok.sum()),
        "after_calibration": int((status != "calibrating").sum()),
        "lost": int((status == "lost").sum()),
        "sq_joint": (err[ok] ** 2).sum(axis=0),
        "sq_pos": float((dpos[ok] ** 2).sum()),
        "sq_rot": float((drot[ok] ** 2).sum()),
        "joint_sq_err": (err[ok] ** 2).mean(axis=0) if ok.any() else np.full(len(JOINT_NAMES), np.nan),
        "joint_rmse_deg": float(np.degrees(np.sqrt((err[ok] ** 2).mean()))) if ok.any() else None,
        "wrist_rmse_mm": 1000 * float(np.sqrt((dpos[ok] ** 2).sum(axis=1).mean())) if ok.any() else float("inf"),
        "grasp_error_deg": None,
    }
    if grasp_joints is not None and grasp_window is not None:
        window = truth.loc[grasp_window[0]: grasp_window[1], JOINT_NAMES].to_numpy(float).mean(axis=0)
        row["grasp_error_deg"] = float(np.degrees(np.sqrt(np.mean((np.asarray(grasp_joints, float) - window) ** 2))))
    return row


def pooled_figures(rows: list[dict]) -> dict:
    """RMS figures pooled over sessions (see the module docstring)."""
    n_ok = sum(r["tracking"] for r in rows)
    if not rows or n_ok == 0:
        return {"joint_rmse_deg": None, "grasp_posture_error_deg": None, "wrist_position_rmse_mm": None,
                "wrist_orientation_rmse_deg": None, "tracked_fraction": 0.0, "sessions": len(rows)}
    sq_joint = np.sum([r["sq_joint"] for r in rows], axis=0)
    grasp = [r["grasp_error_deg"] for r in rows if r["grasp_error_deg"] is not None]
    return {
        "joint_rmse_deg": float(np.degrees(np.sqrt(sq_joint.sum() / (len(JOINT_NAMES) * n_ok)))),
        "grasp_posture_error_deg": float(np.sqrt(np.mean(np.square(grasp)))) if grasp else None,
        "wrist_position_rmse_mm": 1000 * float(np.sqrt(sum(r["sq_pos"] for r in rows) / n_ok)),
        "wrist_orientation_rmse_deg": float(np.degrees(np.sqrt(sum(r["sq_rot"] for r in rows) / n_ok))),
        "tracked_fraction": n_ok / max(1, sum(r["after_calibration"] for r in rows)),
        "per_joint_rmse_deg": dict(zip(JOINT_NAMES, np.degrees(np.sqrt(sq_joint / n_ok)).round(3).tolist())),
        "grasps_found": f"{len(grasp)}/{len(rows)}",
        "lost_frames": int(sum(r["lost"] for r in rows)),
        "diverged_sessions": int(sum(1 for r in rows if r["lost"] or r["wrist_rmse_mm"] > 10)),
        "sessions": len(rows),
    }
