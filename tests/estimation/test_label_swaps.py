"""Labels that cannot lock wrong: swapped labels in a frame's assignment undone by the segment
lengths (synthetic detections with known truth; helpers in test_estimation.py)."""

import numpy as np
import pytest

from synergrasp.estimation.finger_refit import FINGER_JOINTS, RefitSettings
from synergrasp.estimation.handmodel import FINGER_MARKERS, JOINT_STATES, HandGeometry, pose_markers
from synergrasp.estimation.label_swaps import CHAINS, SwapSettings, chain_misfit, consider_swaps
from synergrasp.estimation.tracker import HandTracker, TrackerSettings
from test_estimation import CAM, calibrated, detections, motion, true_markers

#: a hand at rest, the fingers slightly flexed
Q = np.array([0.3, 0.1, 0.2, 0.0, 0.3, 0.2, 0.05, 0.3, 0.4, 0.0, 0.5, 0.5, 0.0, 0.5, 0.4, -0.05, 0.6])
INDEX, MIDDLE = FINGER_MARKERS["index"], FINGER_MARKERS["middle"]


def hand(state_joints=Q):
    g = HandGeometry.reference()
    state = np.zeros(23)
    state[2] = 0.6
    state[JOINT_STATES] = state_joints
    return g, pose_markers(state, np.eye(3), g)


def test_swapped_labels_of_a_finger_and_of_neighbours_are_undone():
    """Every marker detected, rows in marker order: a tip/DIP swap, a PIP/tip swap and an exchange
    of the index's and middle's tips are each undone; the right labelling is left alone."""
    g, markers = hand()
    right = np.arange(21)
    mcp = markers[CHAINS[:, 0]]
    s = SwapSettings()
    kept, changed = consider_swaps(markers, right, mcp, g.lengths, s)
    assert changed == [] and (kept == right).all()
    assert (chain_misfit(markers[CHAINS], g.lengths, s.sigma_m)[0] < 1e-9).all()
    for a, b, fingers in ((INDEX[2], INDEX[3], [0]), (INDEX[1], INDEX[3], [0]), (INDEX[3], MIDDLE[3], [0, 1])):
        wrong = right.copy()
        wrong[[a, b]] = wrong[[b, a]]
        fixed, changed = consider_swaps(markers, wrong, mcp, g.lengths, s)
        assert (fixed == right).all() and changed == fingers


def test_a_detection_that_fits_no_slot_is_not_moved():
    """The index's DIP detection replaced by one 3 cm away (a neighbour's, clutter): no permutation
    explains it, and moving it to a slot whose neighbours have no detection would only escape the
    check, so the labelling stays."""
    g, markers = hand()
    points = markers.copy()
    points[INDEX[2]] += [0.0, 0.0, 0.03]
    labels = np.arange(21)
    labels[INDEX[3]] = -1
    out, changed = consider_swaps(points, labels, markers[CHAINS[:, 0]], g.lengths, SwapSettings())
    assert changed == [] and (out == labels).all()


def track_with_swap(rng, swap, settings, frames=40, at=15, length=5):
    """Track a still hand while the 3-D assignment of frames ``at`` … ``at + length − 1`` has the
    markers ``swap`` (a, b) exchanged, as the Hungarian gives them when two markers crowd. Returns
    the index finger's worst joint error per frame (deg) and the true label of the detection each
    marker took."""
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    pos, rot, _ = motion(n_cal=frames, n_reach=1, n_hold=0)
    truth = true_markers(pos[:frames], rot[:frames], np.tile(Q, (frames, 1)), g)
    tracker = HandTracker(cal, CAM, 1 / 30, frames, settings, initial_joints=Q)
    hungarian = tracker._associate_3d

    def crowded(*args):
        rows, cols = hungarian(*args)
        if at <= tracker.count < at + length:
            a, b = swap
            cols = np.where(cols == a, b, np.where(cols == b, a, cols))
        return rows, cols

    tracker._associate_3d = crowded
    labels = []
    for k, (uv, xyz, lab) in enumerate(detections(truth, rng)):
        tracker.step(uv, xyz)
        labels.append([lab[r] if r >= 0 else -1 for r in tracker.assignment[k]])
    idx = FINGER_JOINTS[0] - JOINT_STATES.start
    err = np.degrees(np.abs(tracker.joints[:, idx] - Q[idx])).max(axis=1)
    return err, np.array(labels)


@pytest.mark.parametrize("swap", [(INDEX[2], INDEX[3]), (INDEX[3], MIDDLE[3])], ids=["tip-dip", "index-middle-tips"])
def test_a_label_swap_in_the_assignment_is_recovered_within_10_frames(rng, swap):
    """Five frames whose assignment swaps two labels (the index's tip and DIP; the index's and the
    middle finger's tips). With the swap check the swapped pairs are relabelled in the frame they
    occur, fused under their right labels all along, and the finger stays within 5°. Without it
    (and without the re-fit) they are fused swapped or, where the posterior rejects them, dropped:
    on none of those frames does either marker take its own detection."""
    off = TrackerSettings(swaps=SwapSettings(enabled=False), refit=RefitSettings(enabled=False), synergy_prior=False)
    _, labels = track_with_swap(rng, swap, off)
    assert (labels[15:20][:, list(swap)] != list(swap)).all()
    on = TrackerSettings(refit=RefitSettings(enabled=False), synergy_prior=False)
    err, labels = track_with_swap(np.random.default_rng(7), swap, on)
    assert (labels[15:, list(swap)] == list(swap)).all()
    assert err[15:].max() < 5.0
