"""Re-acquisition of a lost hand: the pose state fitted to unlabelled 3-D detections.

When the filter has lost the hand (starved or diverged, see :class:`~synergrasp.estimation.tracker.HandTracker`),
its prediction is no guide to the detections' identities; :func:`robust_fit` finds them and the
pose together, from a guess (the last good state, or it shifted onto the detections).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from synergrasp.estimation.assignment import assign
from synergrasp.estimation.handmodel import JOINT_LIMITS, N_STATE, ORIENTATION_STATES, HandGeometry, pose_markers
from synergrasp.rotations import rotvec_to_matrix


def robust_fit(points: np.ndarray, guess: np.ndarray, reference: np.ndarray, geometry: HandGeometry,
               rounds: int = 4) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Re-acquisition: fit the 23-state to unlabelled 3-D points by alternating nearest-marker
    Hungarian assignment and a robust (soft-L1) bounded least squares on the assigned pairs.

    points: (N, 3) camera frame; guess: (23,) rotvec about ``reference``. Returns (state (23,),
    reference (3, 3) with the state's rotation vector folded in, markers explained, RMS residual m).
    """
    x = guess[:N_STATE].copy()
    ref = reference.copy()
    lo = np.concatenate([np.full(6, -np.inf), JOINT_LIMITS[:, 0]])
    hi = np.concatenate([np.full(6, np.inf), JOINT_LIMITS[:, 1]])
    rows = cols = np.zeros(0, dtype=int)
    for k in range(rounds):
        pred = pose_markers(x, ref, geometry)
        gate = (0.04 if k == 0 else 0.015) ** 2
        rows, cols = assign(((points[:, None] - pred[None]) ** 2).sum(axis=2), gate)
        if len(rows) < 6:
            return x, ref, len(rows), np.inf
        target = points[rows]

        def resid(v, target=target, cols=cols):
            return (pose_markers(v, ref, geometry)[cols] - target).ravel()

        def jac(v, cols=cols):
            h = 1e-6
            batch = v[None, :] + h * np.eye(N_STATE)
            base = pose_markers(v, ref, geometry)[cols].ravel()
            return ((pose_markers(batch, ref, geometry)[:, cols].reshape(N_STATE, -1) - base) / h).T

        sol = least_squares(resid, np.clip(x, lo + 1e-9, hi - 1e-9), jac=jac, bounds=(lo, hi),
                            loss="soft_l1", f_scale=0.005, max_nfev=30)
        x = sol.x
        ref = ref @ rotvec_to_matrix(x[ORIENTATION_STATES])
        x[ORIENTATION_STATES] = 0.0
    pred = pose_markers(x, ref, geometry)
    rows, cols = assign(((points[:, None] - pred[None]) ** 2).sum(axis=2), 0.012**2)
    rms = float(np.sqrt(((points[rows] - pred[cols]) ** 2).sum(axis=1).mean())) if len(rows) else np.inf
    return x, ref, len(rows), rms
