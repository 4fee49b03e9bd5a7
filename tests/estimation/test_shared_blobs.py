"""One blob, two markers: a detection two overlapping markers share (synthetic detections with
known truth; helpers in test_estimation.py)."""

import numpy as np

from synergrasp.estimation.finger_refit import FINGER_JOINTS
from synergrasp.estimation.handmodel import FINGER_MARKERS, JOINT_STATES, HandGeometry
from synergrasp.estimation.shared_blobs import ShareSettings, shared_pairs
from synergrasp.estimation.tracker import HandTracker, TrackerSettings
from test_estimation import CAM, calibrated, detections, motion, true_markers

#: the index and middle fingers crossed so that their tips lie 4.5 mm apart, 2.7 px in the image
#: (a third of a 10 mm marker's diameter at 0.65 m) and 2.5 mm apart in depth
Q = np.array([0.3, 0.1, 0.2, 0.0, 0.3, 0.18, -0.06, 0.11, -0.09, 0.27, 0.55, 0.5, 0.0, 0.5, 0.4, -0.05, 0.6])
TIPS = [FINGER_MARKERS["index"][3], FINGER_MARKERS["middle"][3]]
F = 525.0


def test_a_marker_predicted_inside_an_assigned_ones_blob_at_its_depth_shares_it():
    """Markers 0 and 1 predicted 3 px apart at one depth (a 10 mm marker is 8 px across at 0.65 m)
    and 0 assigned a detection, 1 none: 1 shares it. Not when 1 lies 3 cm further back (the front
    marker hides it), nor 12 px away."""
    uv = np.array([[100.0, 100.0], [103.0, 100.0], [200.0, 200.0]])
    z = np.full(3, 0.65)
    assigned = np.array([True, False, True])
    s = ShareSettings()
    assert shared_pairs(uv, z, assigned, 0.01, F, s).tolist() == [[0, 1]]
    assert len(shared_pairs(uv, z + [0.0, 0.03, 0.0], assigned, 0.01, F, s)) == 0
    assert len(shared_pairs(uv + [[0, 0], [9, 0], [0, 0]], z, assigned, 0.01, F, s)) == 0


def track_merged(rng, diameter_m, frames=45, merged_area=1.42):
    """A still hand in posture Q whose two tips, overlapping in the image, come out as one
    detection at their union's centroid (the detector cannot cut discs overlapping by more than
    half a diameter), its blob ``merged_area`` whole markers large (two discs a third of a
    diameter apart: 1.42), on every frame after calibration. Returns the tracker."""
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    pos, rot, _ = motion(n_cal=frames, n_reach=1, n_hold=0)
    truth = true_markers(pos[:frames], rot[:frames], np.tile(Q, (frames, 1)), g)
    tracker = HandTracker(cal, CAM, 1 / 30, frames, TrackerSettings(synergy_prior=False), initial_joints=Q)
    for k, (uv, xyz, lab) in enumerate(detections(truth, rng)):
        if k >= cal.frame_end:
            tips = np.isin(lab, TIPS)
            uv = np.vstack([uv[~tips], uv[tips].mean(axis=0)])
            xyz = np.vstack([xyz[~tips], xyz[tips].mean(axis=0)])
        area = np.ones(len(uv))
        area[-1] = merged_area
        tracker.step(uv, xyz, marker_diameter_m=diameter_m if k >= cal.frame_end else None, area_ratio=area)
    return tracker


def test_two_markers_merged_into_one_blob_share_one_measurement_the_tracker_resolves(rng):
    """With the markers' diameter given, both tips take the merged detection (one shared 2-D
    measurement of their midpoint) on every frame after calibration, and the two fingers stay
    within 8° of the truth (1.5° on average: as close as when the blob goes to one tip alone,
    half the 4.5 mm separation off); without it, or with a blob no larger than one marker (a
    marker hidden beside a seen one), one tip has no measurement on any frame."""
    joints = np.concatenate([FINGER_JOINTS[0], FINGER_JOINTS[1]]) - JOINT_STATES.start
    shared = track_merged(rng, 0.01)
    end = shared.calibration_end
    a = shared.assignment[end:, TIPS]
    assert (a[:, 0] >= 0).all() and (a[:, 0] == a[:, 1]).all()
    err = np.degrees(np.abs(shared.joints[end:, joints] - Q[joints]))
    assert err.max() < 8.0 and err.mean() < 1.5
    for alone in (track_merged(np.random.default_rng(3), None), track_merged(np.random.default_rng(3), 0.01, merged_area=1.0)):
        assert ((alone.assignment[end:, TIPS] >= 0).sum(axis=1) == 1).all()
