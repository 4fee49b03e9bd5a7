"""Calibration, the batched UKF, identity assignment and grasp-instant extraction.

The helpers at the top build unlabelled detections from the hand model's forward kinematics
(noise of the depth camera, dropouts, 2-D-only detections, a distractor, random order); the
tracking tests in test_tracking.py reuse them.
"""

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy.spatial.transform import Rotation

from synergrasp.capture.camera import Intrinsics
from synergrasp.errors import TrackingError
from synergrasp.estimation.assignment import assign, gated_cost, mahalanobis_cost, unambiguous
from synergrasp.estimation.calibration import (
    MotionWatch, calibrate, _fit_table_plane, _kabsch, _label_markers, _task_frame,
)
from synergrasp.estimation.grasp import extract_grasp
from synergrasp.estimation.handmodel import HandGeometry, markers_in_hand
from synergrasp.estimation.ukf import BatchUKF, make_points
from synergrasp.rotations import rpy_to_matrix

CAM = Intrinsics(640, 480, 525.0, 525.0, 319.5, 239.5)
_Y = np.array([0.0, 0.5, np.sqrt(0.75)])  # palm normal: away from the camera, tilted
_X = np.array([1.0, 0.0, 0.0])
R_CAL = np.column_stack([_X, _Y, np.cross(_X, _Y)])
P_CAL = np.array([-0.10, 0.02, 0.62])
GRASP = np.array([0.5, 0.3, 0.4, 0.1, 0.5, 0.9, 0.05, 1.1, 1.0, 0.0, 1.2, 1.0, -0.05, 1.2, 0.9, -0.1, 1.1])
DISTRACTOR = np.array([0.05, 0.10, 0.70])


def motion(n_cal=30, n_reach=40, n_hold=30, grasp=GRASP):
    """A reach-and-grasp: calibration posture held, minimum-jerk reach while closing, hold.
    Returns positions (F, 3), rotations (F, 3, 3), joints (F, 17)."""
    f = n_cal + n_reach + n_hold
    u = np.clip((np.arange(f) - n_cal) / n_reach, 0, 1)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    pos = P_CAL + s[:, None] * np.array([0.18, -0.06, -0.05])
    rot = R_CAL @ Rotation.from_rotvec(s[:, None] * np.array([-0.9, 0.2, 0.1])).as_matrix()
    return pos, rot, s[:, None] * grasp


def true_markers(pos, rot, joints, geometry):
    """(F, 21, 3) camera-frame markers."""
    return np.einsum("fij,fmj->fmi", rot, markers_in_hand(joints, geometry)) + pos[:, None]


def detections(truth, rng, noise=True, dropout=0.0, two_d=0.0, distractor=None, permute=True):
    """Per frame (uv (N, 2), xyz (N, 3) NaN rows for 2-D only, labels (N,) −1 for clutter)."""
    out = []
    for m in truth:
        idx = np.flatnonzero(rng.random(21) >= dropout)
        p = m[idx].copy()
        if noise:
            z = p[:, 2]
            axial = 0.0012 + 0.0019 * (z - 0.4) ** 2
            lateral = 0.5 * z / CAM.fx
            ray = p / np.linalg.norm(p, axis=1, keepdims=True)
            p += rng.normal(size=p.shape) * lateral[:, None] + ray * (rng.normal(size=len(p)) * axial)[:, None]
        labels = idx
        if distractor is not None:
            p = np.vstack([p, distractor])
            labels = np.append(labels, -1)
        uv = CAM.project(p)
        if two_d:
            p[rng.random(len(p)) < two_d] = np.nan
        if permute:
            order = rng.permutation(len(p))
            p, uv, labels = p[order], uv[order], labels[order]
        out.append((uv, p, labels))
    return out


def calibrated(geometry, rng, frames=30, **kw):
    pos, rot, q = motion(n_cal=frames, n_reach=1, n_hold=0)
    dets = detections(true_markers(pos, rot, q, geometry)[:frames], rng, distractor=DISTRACTOR, **kw)
    return calibrate([d[1] for d in dets], frame_end=frames)


# --- calibration -----------------------------------------------------------------------------

@pytest.mark.parametrize("scale", [0.85, 1.15])
def test_calibration_recovers_segment_lengths_and_pose_of_scaled_hands(scale, rng):
    g = HandGeometry.reference().scaled(scale)
    cal = calibrated(g, rng)
    np.testing.assert_allclose(cal.geometry.lengths, g.lengths, atol=0.003)
    np.testing.assert_allclose(cal.geometry.thumb_lengths, g.thumb_lengths, atol=0.003)
    np.testing.assert_allclose(cal.geometry.mcp, g.mcp, atol=0.003)
    np.testing.assert_allclose(cal.geometry.splay, g.splay, atol=np.radians(2))
    np.testing.assert_allclose(cal.origin, P_CAL, atol=0.002)
    angle = Rotation.from_matrix(cal.rotation.T @ R_CAL).magnitude()
    assert angle < np.radians(1.5)
    # the fitted model reproduces the observed flat hand
    fk = markers_in_hand(np.zeros(17), cal.geometry) @ cal.rotation.T + cal.origin
    assert np.abs(fk - cal.markers).max() < 0.003


def test_labelling_ignores_a_distractor_and_order(rng):
    g = HandGeometry.reference()
    m = markers_in_hand(np.zeros(17), g) @ R_CAL.T + P_CAL
    pts = np.vstack([m, DISTRACTOR, P_CAL + [0.3, 0.2, 0.1]])
    order = rng.permutation(len(pts))
    labels, _ = _label_markers(pts[order])
    np.testing.assert_array_equal(order[labels], np.arange(21))


def test_calibration_without_a_hand_is_a_clear_error(rng):
    with pytest.raises(TrackingError):
        calibrate([rng.uniform(-0.2, 0.2, size=(6, 3)) + [0, 0, 0.7]] * 10)


def test_motion_watch_ends_calibration_when_the_hand_moves(rng):
    g = HandGeometry.reference()
    pos, rot, q = motion(n_cal=25, n_reach=30, n_hold=5)
    watch = MotionWatch()
    for uv, xyz, _ in detections(true_markers(pos, rot, q, g), rng, distractor=DISTRACTOR):
        if watch.push(xyz):
            break
    assert 20 <= watch.end <= 31


def test_table_plane_and_task_frame(rng):
    g = HandGeometry.reference()
    m = markers_in_hand(np.zeros(17), g) @ R_CAL.T + P_CAL
    table_point = P_CAL + 0.015 * _Y
    # depth points of the table: a plane through table_point with normal −Y (up), plus clutter
    e1, e2 = R_CAL[:, 0], R_CAL[:, 2]
    ab = rng.uniform(-0.3, 0.3, size=(2000, 2))
    pts = table_point + ab[:, :1] * e1 + ab[:, 1:] * e2 + rng.normal(0, 0.001, size=(2000, 1)) * _Y
    pts = np.vstack([pts, m, rng.uniform(-0.3, 0.3, size=(200, 3)) + [0, 0, 0.5]])
    plane = _fit_table_plane(pts, R_CAL, P_CAL)
    np.testing.assert_allclose(plane[:3], -_Y, atol=0.01)
    T = _task_frame(R_CAL, P_CAL, plane)
    origin_task = T[:3, :3] @ P_CAL + T[:3, 3]
    np.testing.assert_allclose(origin_task, [0, 0, 0.015], atol=0.002)  # wrist above the task origin
    hand_in_task = T[:3, :3] @ R_CAL
    np.testing.assert_allclose(hand_in_task, rpy_to_matrix(np.array([-np.pi / 2, 0, 0])), atol=0.02)


def test_kabsch_recovers_a_rigid_motion(rng):
    a = rng.normal(size=(6, 3))
    rot = Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix()
    r, t = _kabsch(a, a @ rot.T + [1, 2, 3])
    np.testing.assert_allclose(r, rot, atol=1e-12)
    np.testing.assert_allclose(t, [1, 2, 3], atol=1e-12)


# --- the batched UKF -------------------------------------------------------------------------

def test_batched_ukf_matches_filterpy_on_a_nonlinear_problem():
    n = 4
    fx1 = lambda x, dt: np.array([x[0] + dt * x[1], x[1], np.sin(x[2]) + x[3], x[3]])
    hx1 = lambda x: np.array([x[0] ** 2, np.cos(x[2]), x[0] * x[3]])
    fxb = lambda s, dt: np.stack([fx1(v, dt) for v in s])
    ref = UnscentedKalmanFilter(n, 3, 0.1, hx1, fx1, MerweScaledSigmaPoints(n, 0.6, 2.0, 0.0))
    ours = BatchUKF(n, 0.1, fxb, make_points(n))
    for f in (ref, ours):
        f.x = np.array([1.0, 0.5, 0.2, -0.1])
        f.P = np.diag([0.1, 0.2, 0.05, 0.01])
        f.Q = np.eye(n) * 1e-3
    R = np.eye(3) * 0.01
    for z in ([1.2, 0.9, -0.1], [1.3, 0.95, -0.12]):
        ref.predict()
        ref.update(np.array(z), R=R)
        ours.predict()
        ours.update(np.array(z), R=R, hx=lambda s: np.stack([hx1(v) for v in s]))
        np.testing.assert_allclose(ours.x, ref.x, atol=1e-12)
        np.testing.assert_allclose(ours.P, ref.P, atol=1e-12)
    np.linalg.cholesky(ours.P)


def test_sigma_weights_are_sane_for_23_states():
    p = make_points(23)
    assert np.all(p.Wc > 0) and abs(p.Wm[0]) < 2
    np.testing.assert_allclose(p.Wm.sum(), 1.0)


# --- assignment ------------------------------------------------------------------------------

def test_permuted_detections_are_assigned_to_their_markers(rng):
    pred = markers_in_hand(np.zeros(17), HandGeometry.reference()) @ R_CAL.T + P_CAL
    cov = np.broadcast_to(np.eye(3) * 0.003**2, (21, 3, 3))
    obs = pred + rng.normal(0, 0.001, size=pred.shape)
    obs = np.vstack([obs, DISTRACTOR])
    order = rng.permutation(22)
    d2, logdet = mahalanobis_cost(pred, cov, obs[order], np.broadcast_to(np.eye(3) * 1e-6, (22, 3, 3)))
    rows, cols = assign(gated_cost(d2, logdet, 16.3), np.inf)
    assert len(rows) == 21
    np.testing.assert_array_equal(order[rows], cols)  # each detection to its own marker, clutter left out


def test_gate_leaves_far_detections_unassigned():
    rows, cols = assign(np.array([[1.0, 50.0], [60.0, np.nan]]), 10.0)
    assert rows.tolist() == [0] and cols.tolist() == [0]


def test_a_detection_another_marker_explains_much_better_is_not_used():
    nll = np.array([[1.0, 2.0, 30.0], [1.5, 9.0, 40.0], [np.nan, 20.0, 3.0]])
    # row 1 went to marker 1 (marker 0 was taken), but marker 0 explains it far better
    keep = unambiguous(nll, np.array([0, 1, 2]), np.array([0, 1, 2]), 4.6)
    assert keep.tolist() == [True, False, True]
    assert unambiguous(nll, np.zeros(0, dtype=int), np.zeros(0, dtype=int), 4.6).shape == (0,)


# --- grasp instant ---------------------------------------------------------------------------

def test_grasp_extraction_picks_the_final_hold():
    pos, rot, q = motion(n_cal=30, n_reach=40, n_hold=30)
    t = np.arange(len(q)) / 30
    rng = np.random.default_rng(3)
    q = q + rng.normal(0, 0.002, size=q.shape)
    usable = np.arange(len(q)) >= 30
    T = np.eye(4)
    g = extract_grasp(t, q, pos, rot, usable, T)
    assert g is not None
    assert 70 <= g.frame_start and g.frame_end == len(q) - 1
    np.testing.assert_allclose(g.joints, GRASP, atol=0.01)
    np.testing.assert_allclose(g.wrist_camera[:3], pos[-1], atol=1e-6)
    assert g.stability < 0.4
    # the calibration stillness does not count: with no final hold there is no grasp
    assert extract_grasp(t[:60], q[:60], pos[:60], rot[:60], usable[:60], T) is None


@pytest.mark.parametrize("d", [2, 3])
def test_compiled_mahalanobis_matches_linear_algebra(d, rng):
    pred = rng.normal(size=(21, d))
    a = rng.normal(size=(21, d, d))
    cov = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(d)
    obs = rng.normal(size=(7, d))
    b = rng.normal(size=(7, d, d))
    noise = 0.01 * b @ b.transpose(0, 2, 1)
    d2, logdet = mahalanobis_cost(pred, cov, obs, noise)
    total = cov[None] + noise[:, None]
    diff = obs[:, None] - pred[None]
    np.testing.assert_allclose(d2, np.einsum("nmd,nmd->nm", diff, np.linalg.solve(total, diff[..., None])[..., 0]), rtol=1e-10)
    np.testing.assert_allclose(logdet, np.linalg.slogdet(total)[1], rtol=1e-10, atol=1e-12)


def test_grasp_extraction_skips_a_jittery_end_of_the_hold():
    pos, rot, q = motion(n_cal=30, n_reach=40, n_hold=30)
    t = np.arange(len(q)) / 30
    q = q.copy()
    q[-4:] += np.random.default_rng(4).normal(0, 0.05, size=(4, 17))  # a few noisy frames at the very end
    g = extract_grasp(t, q, pos, rot, np.arange(len(q)) >= 30, np.eye(4))
    assert g is not None and g.frame_end < len(q) - 4
    np.testing.assert_allclose(g.joints, GRASP, atol=0.01)
