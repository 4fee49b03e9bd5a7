"""Grasp-instant extraction: the posture of the final hold of a tracked session.

The grasp of a reach-and-grasp session is the hand at rest on the object at the end: the last run
of tracked frames where the joints and the wrist are still (RMS joint speed and wrist speed below
thresholds, speeds from central differences smoothed over a short window). Its last
``window_s`` seconds give the posture (mean joints), the wrist pose (mean position, proper
rotation mean) in the camera and the task frame, and the stability: the RMS joint speed there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from synergrasp.checks import check_fields
from synergrasp.errors import TrackingError
from synergrasp.rotations import matrix_to_rpy


@dataclass(frozen=True)
class GraspSettings:
    """Thresholds of a hold (rad/s, m/s, s)."""

    joint_speed: float = 0.4     # RMS over the 17 joints (tracking jitter in a hold is ≈0.2)
    wrist_speed: float = 0.03
    smooth_s: float = 0.2        # moving-average window of the speeds
    min_hold_s: float = 0.3      # shortest run that counts as a hold
    window_s: float = 0.5        # the grasp window at the end of the hold

    def __post_init__(self):
        check_fields(self, TrackingError, positive=("joint_speed", "wrist_speed", "window_s"), non_negative=("smooth_s", "min_hold_s"))


@dataclass
class GraspInstant:
    """The grasp of one session (docs/formats.md).

    frame_start, frame_end: the window (inclusive frame indices). joints: (17,) rad.
    wrist_camera, wrist_task: (6,) x y z m, roll pitch yaw rad of the hand frame in the camera
    frame and in the session's task frame. stability: RMS joint speed in the window (rad/s).
    """

    frame_start: int
    frame_end: int
    joints: np.ndarray
    wrist_camera: np.ndarray
    wrist_task: np.ndarray
    stability: float


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return x
    kernel = np.ones(n) / n
    pad = np.pad(x, (n // 2, n - 1 - n // 2), mode="edge")
    return np.convolve(pad, kernel, mode="valid")


def _speeds(t: np.ndarray, joints: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RMS joint speed (F,) rad/s and wrist speed (F,) m/s by central differences.

    t: (F,) s; joints: (F, 17) rad; position: (F, 3) m.
    """
    if len(t) < 2:
        return np.zeros(len(t)), np.zeros(len(t))
    dq = np.gradient(joints, t, axis=0)
    dp = np.gradient(position, t, axis=0)
    return np.sqrt((dq**2).mean(axis=1)), np.linalg.norm(dp, axis=1)


def extract_grasp(t: np.ndarray, joints: np.ndarray, position: np.ndarray, rotation: np.ndarray,
                  usable: np.ndarray, task_frame: np.ndarray, settings: GraspSettings | None = None,
                  frames: np.ndarray | None = None) -> GraspInstant | None:
    """The final hold's grasp, or None when the session has no hold.

    t: (F,) s; joints: (F, 17) rad; position: (F, 3) m and rotation: (F, 3, 3), the hand frame in
    the camera frame; usable: (F,) bool, frames tracked after the calibration; task_frame: (4, 4)
    T_task_camera; frames: (F,) frame indices (default 0..F−1).
    """
    s = settings or GraspSettings()
    n = len(t)
    frames = np.arange(n) if frames is None else np.asarray(frames)
    if n < 3 or not usable.any():
        return None
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(s.smooth_s / dt)))
    jspeed, wspeed = _speeds(t, joints, position)
    still = usable & (_smooth(jspeed, k) < s.joint_speed) & (_smooth(wspeed, k) < s.wrist_speed)
    # the last run of still frames long enough to be a hold
    idx = np.flatnonzero(still)
    if len(idx) == 0:
        return None
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate([idx[:1], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], idx[-1:]])
    long_enough = np.flatnonzero((ends - starts + 1) * dt >= s.min_hold_s)
    if len(long_enough) == 0:
        return None
    start, end = int(starts[long_enough[-1]]), int(ends[long_enough[-1]])
    start = max(start, end + 1 - max(1, int(round(s.window_s / dt))))
    win = slice(start, end + 1)
    rot = Rotation.from_matrix(rotation[win]).mean().as_matrix()
    pos = position[win].mean(axis=0)
    task_rot = task_frame[:3, :3] @ rot
    task_pos = task_frame[:3, :3] @ pos + task_frame[:3, 3]
    return GraspInstant(
        frame_start=int(frames[start]),
        frame_end=int(frames[end]),
        joints=joints[win].mean(axis=0),
        wrist_camera=np.concatenate([pos, matrix_to_rpy(rot)]),
        wrist_task=np.concatenate([task_pos, matrix_to_rpy(task_rot)]),
        stability=float(np.sqrt((jspeed[win] ** 2).mean())),
    )
