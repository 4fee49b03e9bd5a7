"""The human hand model's forward kinematics on known postures."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from synergrasp.estimation.handmodel import (
    FINGER_MARKERS, JOINT_LIMITS, JOINT_NAMES, HandGeometry, markers_in_camera, markers_in_hand,
)
from synergrasp.rotations import rpy_to_matrix

G = HandGeometry.reference()


def test_calibration_posture_is_flat_and_x_points_to_middle_mcp():
    m = markers_in_hand(np.zeros(17), G)
    assert m.shape == (21, 3)
    np.testing.assert_allclose(m[:, 1], 0.0, atol=1e-15)  # every marker in the hand plane
    np.testing.assert_allclose(m[0], 0.0)
    assert m[9, 0] > 0 and abs(m[9, 2]) < 1e-12  # X: wrist → middle MCP
    assert m[4, 2] > 0.05  # the thumb is on +Z
    assert abs(G.hand_length - m[12, 0]) < 1e-12


def test_mcp_flexion_of_90_degrees_points_the_finger_into_the_palm():
    q = np.zeros(17)
    q[JOINT_NAMES.index("middle_mcp_flex")] = np.pi / 2
    m = markers_in_hand(q, G)
    mcp, pip, dip, tip = (m[i] for i in FINGER_MARKERS["middle"])
    np.testing.assert_allclose(pip, mcp + [0, G.lengths[1, 0], 0], atol=1e-12)
    np.testing.assert_allclose(tip, mcp + [0, G.lengths[1].sum(), 0], atol=1e-12)


def test_abduction_is_towards_the_thumb_and_dip_follows_pip():
    q = np.zeros(17)
    q[JOINT_NAMES.index("index_mcp_abd")] = 0.2
    assert markers_in_hand(q, G)[8, 2] > markers_in_hand(np.zeros(17), G)[8, 2]
    q = np.zeros(17)
    q[JOINT_NAMES.index("index_pip_flex")] = 0.9
    m = markers_in_hand(q, G)
    d1, d2 = m[7] - m[6], m[8] - m[7]
    angle = np.arccos(d1 @ d2 / np.linalg.norm(d1) / np.linalg.norm(d2))
    np.testing.assert_allclose(angle, 0.6, atol=1e-9)


@given(st.integers(0, 10_000))
@settings(max_examples=25, deadline=None)
def test_segment_lengths_are_invariant_and_batch_matches_single(seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1], size=(5, 17))
    wrist = np.hstack([rng.normal(size=(5, 3)), rng.uniform(-3, 3, size=(5, 3))])
    state = np.hstack([wrist, q])
    batch = markers_in_camera(state, G)
    for k in range(5):
        single = markers_in_camera(state[k], G)
        np.testing.assert_allclose(batch[k], single, atol=1e-12)
        local = markers_in_hand(q[k], G)
        np.testing.assert_allclose(single, local @ rpy_to_matrix(wrist[k, 3:]).T + wrist[k, :3], atol=1e-12)
        for f, idx in FINGER_MARKERS.items():
            seg = np.linalg.norm(np.diff(local[idx], axis=0), axis=1)
            expected = G.thumb_lengths if f == "thumb" else G.lengths[["index", "middle", "ring", "little"].index(f)]
            np.testing.assert_allclose(seg, expected, atol=1e-12)


def test_scaled_hand_scales_every_distance():
    q = np.random.default_rng(1).uniform(JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
    np.testing.assert_allclose(markers_in_hand(q, G.scaled(1.15)), 1.15 * markers_in_hand(q, G), atol=1e-12)
