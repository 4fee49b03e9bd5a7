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


def _geodesic_angle(rpy_a: np.ndarray, rpy_b: np.ndarray) -> np.ndarray:
    """Angle (rad) of the rotation between orientations (..., 3) rpy a and b."""
    a = Rotation.from_euler("xyz", np.asarray(rpy_a, float).reshape(-1, 3))
    b = Rotation.from_euler("xyz", np.asarray(rpy_b, float).reshape(-1, 3))
    return (a.inv() * b).magnitude().reshape(np.shape(rpy_a)[:-1])


def compare_trajectory(trajectory: pd.DataFrame, truth: Truth | str, grasp_joints: np.ndarray | None = None,
                       grasp_window: tuple[int, int] | None = None) -> dict:
    """One session's error sums against its truth parquet.

    trajectory: the tracker's table (the columns of docs/formats.md); truth: a Truth or the path of its parquet; grasp_joints (17,) rad and grasp_window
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
    drot = _geodesic_angle(traj[WRIST_NAMES[3:]].to_numpy(float), true[WRIST_NAMES[3:]].to_numpy(float))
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


def hold_flexion_errors(trajectory: pd.DataFrame, truth: Truth, dip_ratio: np.ndarray) -> dict:
    """Each long finger's total-flexion (MCP + PIP + DIP) error in the hold, and whether the camera
    saw it there.

    trajectory: the tracker's table; truth: the session's; dip_ratio (4,): the tracker's (calibrated)
    DIP/PIP coupling (the truth's own is in its metadata). Hold: from the end of the closing to the
    end of the session, tracking frames only. A finger is hidden through the hold when none of its
    PIP, DIP and tip markers is visible in any hold frame. Returns per finger (LONG_FINGERS order):
    ``error_deg`` (mean |estimated − true| over the hold, None without tracking frames there),
    ``true_deg`` (mean true total flexion) and ``seen``.
    """
    from synergrasp.estimation.handmodel import FINGER_MARKERS, LONG_FINGERS

    table = truth.table.set_index("frame")
    traj = trajectory.set_index("frame")
    frames = traj.index.intersection(table.index)
    hold = table.loc[frames, "t"].to_numpy() >= float(truth.meta["phases"]["close_end_s"])
    ok = hold & (traj.loc[frames, "status"].to_numpy() == "tracking")
    true_ratio = np.asarray(truth.meta.get("dip_ratio", [2.0 / 3.0] * 4), float)
    out = {}
    for f, finger in enumerate(LONG_FINGERS):
        mcp, pip = f"{finger}_mcp_flex", f"{finger}_pip_flex"
        t = table.loc[frames, mcp].to_numpy() + table.loc[frames, pip].to_numpy() * (1.0 + true_ratio[f])
        e = traj.loc[frames, mcp].to_numpy() + traj.loc[frames, pip].to_numpy() * (1.0 + float(dip_ratio[f]))
        vis = table.loc[frames, [f"marker_{m:02d}_visible" for m in FINGER_MARKERS[finger][1:]]].to_numpy(bool)
        out[finger] = {
            "error_deg": float(np.degrees(np.abs(e[ok] - t[ok]).mean())) if ok.any() else None,
            "true_deg": float(np.degrees(t[hold].mean())) if hold.any() else None,
            "seen": bool(vis[hold].any()),
        }
    return out


def detection_recall(detections: list[tuple[np.ndarray, np.ndarray]], truth: Truth, intrinsics,
                     match_px: float) -> tuple[int, int]:
    """(matched, visible): the truth's visible markers matched one-to-one by a detection within
    ``match_px`` of their projection, over the frames of ``detections`` (per frame (uv (N, 2), xyz))."""
    xyz, visible = truth.markers()
    hit = total = 0
    for i, (uv, _) in enumerate(detections[: len(xyz)]):
        vis = np.flatnonzero(visible[i])
        total += len(vis)
        hit += len(match_within(np.asarray(uv, float).reshape(-1, 2), intrinsics.project(xyz[i, vis]), match_px)[0])
    return hit, total


def match_within(a: np.ndarray, b: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one pairs (index in a (N, 2), index in b (M, 2)) closer than ``radius`` (Hungarian)."""
    from scipy.optimize import linear_sum_assignment

    if len(a) == 0 or len(b) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    rows, cols = linear_sum_assignment(np.where(d <= radius, d, 1e6))
    ok = d[rows, cols] <= radius
    return rows[ok], cols[ok]
