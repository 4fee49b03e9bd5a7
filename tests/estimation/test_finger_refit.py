"""Labels that cannot lock wrong: a long finger fitted again from scratch (synthetic detections
with known truth; helpers in test_estimation.py)."""

import numpy as np
import pytest

from synergrasp.estimation.finger_refit import FINGER_JOINTS, RefitSettings, _chamfer_cost, on_two_limits, refit_finger
from synergrasp.estimation.handmodel import FINGER_MARKERS, JOINT_STATES, HandGeometry, pose_markers
from synergrasp.estimation.tracker import HandTracker, TrackerSettings
from test_estimation import CAM, calibrated, detections, motion, true_markers

#: a hand at rest, the index finger slightly flexed
Q = np.array([0.3, 0.1, 0.2, 0.0, 0.3, 0.2, 0.05, 0.3, 0.4, 0.0, 0.5, 0.5, 0.0, 0.5, 0.4, -0.05, 0.6])
INDEX = FINGER_JOINTS[0]


def lock(tracker: HandTracker, posture) -> None:
    """Put the index finger at ``posture`` (MCP flexion, abduction, PIP flexion) with the
    confidence of a filter that has converged there (0.01 rad, rates 0)."""
    x, P = tracker.ukf.x, tracker.ukf.P
    for idx, value in ((INDEX, posture), (INDEX + 23, np.zeros(3))):
        x[idx] = value
        P[idx, :] = P[:, idx] = 0.0
        P[idx, idx] = 0.01**2


def track_with_lock(rng, posture, refit: bool, frames=40, at=15, synergy=False, hidden=()):
    """Track a still hand whose index finger is put at ``posture`` at frame ``at``; the synergy
    prior (off unless asked) would pull a finger whose markers fall outside its gate back on its
    own, so the re-fit is tested without it. ``hidden``: markers never detected."""
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    pos, rot, _ = motion(n_cal=frames, n_reach=1, n_hold=0)
    truth = true_markers(pos[:frames], rot[:frames], np.tile(Q, (frames, 1)), g)
    settings = TrackerSettings(refit=RefitSettings(enabled=refit), synergy_prior=synergy)
    tracker = HandTracker(cal, CAM, 1 / 30, frames, settings, initial_joints=Q)
    labels = []
    for k, (uv, xyz, lab) in enumerate(detections(truth, rng)):
        if k == at:
            lock(tracker, posture)
        keep = ~np.isin(lab, hidden)
        uv, xyz, lab = uv[keep], xyz[keep], lab[keep]
        tracker.step(uv, xyz)
        labels.append([lab[r] if r >= 0 else -1 for r in tracker.assignment[k]])
    err = np.degrees(np.abs(tracker.joints[:, INDEX - JOINT_STATES.start] - Q[INDEX - JOINT_STATES.start])).max(axis=1)
    return err, np.array(labels)


def test_a_finger_locked_with_its_tip_on_the_dip_detection_is_fitted_again_within_10_frames(rng):
    """The index finger flexed until its tip marker sits where the DIP marker is (the state that
    explains the DIP detection as the tip): labels and joints are right again within 10 frames."""
    err, labels = track_with_lock(rng, [-0.30, 0.05, 1.0], refit=True)
    assert err[15] > 20  # locked: 30° and 40° off
    index = FINGER_MARKERS["index"]
    assert (labels[25:, index] == index).all()
    assert err[25:].max() < 5.0 and err[25:].mean() < 2.5


def test_a_finger_on_two_joint_limits_while_its_markers_are_seen_recovers(rng):
    """The index finger locked at full abduction and full PIP flexion, its markers in plain view:
    without the watch the filter never takes them again (they are outside its gate); with it the
    finger is fitted again and back within 10 frames."""
    posture = [1.65, 0.40, 1.90]
    stuck, _ = track_with_lock(rng, posture, refit=False)
    assert stuck[25:].min() > 30
    err, labels = track_with_lock(np.random.default_rng(1), posture, refit=True)
    index = FINGER_MARKERS["index"]
    assert (labels[25:, index] == index).all()
    assert err[25:].max() < 5.0 and err[25:].mean() < 2.5


def test_refit_finds_the_posture_from_unlabelled_points_and_sees_limits():
    g = HandGeometry.reference()
    state = np.zeros(23)
    state[2] = 0.6
    state[JOINT_STATES] = Q
    markers = pose_markers(state, np.eye(3), g)
    points = np.vstack([markers[FINGER_MARKERS["index"][1:]][::-1], [[0.3, 0.3, 0.6]]])  # any order, plus clutter
    wrong = state.copy()
    wrong[INDEX] = [1.2, -0.3, 1.5]
    q, fit, own = refit_finger(lambda s: pose_markers(s, np.eye(3), g), wrong, 0, points, RefitSettings())
    np.testing.assert_allclose(q, Q[INDEX - JOINT_STATES.start], atol=0.03)
    assert (fit, own) == (3, 0)
    assert _chamfer_cost(markers[None, FINGER_MARKERS["index"][1:]], np.zeros((0, 3)), 0.01)[0] == pytest.approx(3e-4)
    wrong[INDEX] = [1.65, 0.40, 1.0]
    assert on_two_limits(wrong, 0.02).tolist() == [True, False, False, False]
