"""Synthesis kernels: hand kinematics, eq. 2, collisions; the compiled twins agree with numpy."""

from pathlib import Path

import numpy as np
import pytest

from synergrasp.robot_hand._kernels import forward_nb, rpy_matrix_nb
from synergrasp.robot_hand.model import CONTACT_NAMES, JOINT_NAMES, hand_model
from synergrasp.rotations import rpy_to_matrix
from synergrasp.synthesis._kernels import (
    _collides_nb, evaluate_nb, link_other_clearance_nb, link_solid_clearance_nb, quality_nb, solid_sdf_nb,
)
from synergrasp.synthesis.annealing import Problem
from synergrasp.synthesis.bounds import table_one
from synergrasp.synthesis.collisions import CollisionSettings, check, segment_clearance
from synergrasp.synthesis.objects import Cylinder, Sphere, catalogue_scene, pack_solids
from synergrasp.synthesis.planner import load_synergies
from synergrasp.synthesis.quality import quality

HAND = hand_model()
TEMPLATES = Path(__file__).parents[1] / "data" / "synergies_templates.json"


def test_hand_dimensions_from_the_model():
    pose = HAND.forward(np.zeros(15), [0, 0, 0], [0, 0, 0])
    tip = pose.joints[2, 3]
    assert np.linalg.norm(tip) == pytest.approx(HAND.l_hand, abs=1e-3)  # base to middle fingertip
    assert tip[0] == pytest.approx(np.linalg.norm(tip), abs=2e-3)      # fingers along hand X
    assert HAND.h_hand == pytest.approx(0.1002, abs=1e-4)
    # zero posture: every palmar normal faces out of the palm (+Y) for the long fingers and the palm
    assert np.all(pose.normals[2:, 1] > 0.98)
    assert CONTACT_NAMES[-1] == "palm"
    # the distal capsules end at the fingertips (their axes stop a radius short), so the model is as
    # long as the hand, not a radius longer
    seg = pose.segments.reshape(5, 3, 2, 3)
    np.testing.assert_allclose(seg[:, 2, 1] + HAND.radius * pose.link_dirs[:, 2], pose.joints[:, 3], atol=1e-12)
    np.testing.assert_allclose(seg[:, :2, 1], pose.joints[:, 1:3], atol=1e-12)


def test_flexion_moves_fingers_towards_the_palm_side():
    q = np.zeros(15)
    q[4] = 1.0  # index mcp
    pose = HAND.forward(q, [0, 0, 0], [0, 0, 0])
    index = pose.joints[1]
    assert index[1, 1] > index[0, 1] + 0.03  # the PIP moves to +Y, in front of the palm
    n = pose.normals[2]
    d = pose.link_dirs[1, 0]
    assert abs(n @ d) < 1e-5 and abs(n @ pose.flex_axes[1]) < 1e-5  # the datasheet rotations have 6 digits


def test_q_of_constructed_contacts():
    ball = Sphere(0.03, [0.0, 0.0, 0.1])
    on_surface = np.array([[0.0, -0.03, 0.1]])
    facing = np.array([[0.0, 1.0, 0.0]])
    assert quality(ball, on_surface, facing) == pytest.approx(0.0)
    away = np.array([[0.0, -0.05, 0.1]])          # 2 cm from the surface, normal facing it
    assert quality(ball, away, facing, alpha=0.05) == pytest.approx(0.02 / 0.05)
    sideways = np.array([[1.0, 0.0, 0.0]])         # normal at right angles adds 1
    assert quality(ball, away, sideways, alpha=0.05) == pytest.approx(0.4 + 1.0)
    backwards = -facing                             # facing away adds 2
    assert quality(ball, away, backwards, alpha=0.05) == pytest.approx(0.4 + 2.0)
    packed = pack_solids([ball])[0]
    for n in (facing, sideways, backwards):
        assert quality_nb(packed, away, n, 0.05) == pytest.approx(quality(ball, away, n))


def test_compiled_kernels_agree_with_numpy(rng):
    syn = load_synergies(TEMPLATES)
    for name in ("ball", "cylinder", "box"):
        scene = catalogue_scene(name)
        packed = pack_solids(scene.solids())
        bounds = table_one(scene.target, HAND.l_hand, HAND.h_hand, syn.amplitude_limits, "reconstructed")
        X = rng.uniform(bounds.lower, bounds.upper, (150, 8))
        problem = Problem(HAND, syn, scene, bounds, np.ones(8, bool), X[0])
        Q, hit = problem.evaluate(X)
        Qc = evaluate_nb(X, problem.kernel())
        np.testing.assert_array_equal(np.isinf(Qc), hit)
        np.testing.assert_allclose(Qc[~hit], Q[~hit], rtol=1e-10)
        q = HAND.clamp(syn.mean + X[:, :2] @ syn.eigengrasps[:2])
        pose = HAND.forward(q, X[:, 2:5], X[:, 5:])
        report = check(HAND, pose, scene)
        seg, c, n, R = np.empty((15, 2, 3)), np.empty((11, 3)), np.empty((11, 3)), np.empty((3, 3))
        for i in range(len(X)):
            rpy_matrix_nb(*X[i, 5:], R)
            np.testing.assert_allclose(R, rpy_to_matrix(X[i, 5:]), atol=1e-14)
            forward_nb(q[i], R, X[i, 2:5], HAND.base_R, HAND.base_p, HAND.lengths, HAND.radius, HAND.palm_contact, seg, c, n)
            np.testing.assert_allclose(seg, pose.segments[i], atol=1e-12)
            np.testing.assert_allclose(c, pose.contacts[i], atol=1e-12)
            solid = np.array([link_solid_clearance_nb(seg, k, HAND.radius, packed) for k in range(15)])
            other = np.array([link_other_clearance_nb(seg, k, R, X[i, 2:5], HAND.radius, HAND.palm_centre, HAND.palm_half) for k in range(15)])
            near = report.link_solid[i] < 0.005  # beyond 5 mm the compiled kernels report a lower bound
            np.testing.assert_allclose(solid[near], report.link_solid[i][near], atol=1e-7)
            assert np.all(solid <= report.link_solid[i] + 1e-9)
            near = report.link_other[i] < 0.005
            np.testing.assert_allclose(other[near], report.link_other[i][near], atol=1e-7)
            assert _collides_nb(seg, R, X[i, 2:5], HAND.radius, HAND.palm_centre, HAND.palm_half, HAND.palm_samples, packed, 0.001) == report.collides[i]


def test_packed_sdf_matches_the_solids(rng):
    solids = [Sphere(0.03, [0.1, 0, 0.1]), Cylinder(0.04, 0.22, [0, 0, 0.11]), catalogue_scene("box").target]
    pts = rng.uniform(-0.2, 0.3, (300, 3))
    for solid, row in zip(solids, pack_solids(solids)):
        d, g = solid.sdf_and_gradient(pts)
        got = np.array([solid_sdf_nb(row, *p) for p in pts])
        np.testing.assert_allclose(got[:, 0], d, atol=1e-12)
        np.testing.assert_allclose(got[:, 1:], g, atol=1e-12)


def test_segment_clearance_is_the_exact_minimum():
    cyl = Cylinder(0.04, 0.22, [0, 0, 0.11])
    a = np.array([[0.10, -0.2, 0.05]])
    b = np.array([[0.10, 0.2, 0.05]])
    assert segment_clearance(cyl, a, b)[0] == pytest.approx(0.06, abs=1e-6)  # closest at the segment's middle


def _placed(q, xyz, rpy=(0.0, 0.0, 0.0)):
    return HAND.forward(np.asarray(q, float), np.asarray(xyz, float), np.asarray(rpy, float))


def test_collision_cases():
    ball = catalogue_scene("ball")
    far = check(HAND, _placed(np.full(15, 0.1), [-0.4, -0.3, 0.13]), ball)
    assert not far.collides[0]
    # palm pushed into the ball: the ball's centre 1 cm in front of the palm's face
    centre = np.array([0.0, 0.0, 0.13])
    xyz = centre - HAND.palm_contact - np.array([0.0, 0.01, 0.0])
    inside = check(HAND, _placed(np.zeros(15), xyz), ball)
    assert inside.collides[0] and inside.palm_solid[0] < -0.01
    # below the table
    low = check(HAND, _placed(np.zeros(15), [-0.4, -0.3, 0.01]), ball)
    assert low.collides[0] and low.palm_table[0] < 0
    # the stand counts: the hand sweeping through it under the ball
    stand = check(HAND, _placed(np.zeros(15), [-0.15, -HAND.base_p[2, 1], 0.05 - HAND.base_p[2, 2]]), ball)
    assert stand.collides[0]
    # finger–finger: index and middle abducted towards each other cross; apart they do not
    free_space = catalogue_scene("ball", at=[1.0, 1.0, 0.5])
    clear = []
    for sign in (1, -1):
        q = np.full(15, 0.2)
        q[3], q[6] = sign * HAND.upper[3], -sign * HAND.upper[6]
        q[4] = q[7] = 0.0
        clear.append(check(HAND, _placed(q, [0, 0, 0.3]), free_space).link_other[0, 3:9].min())
    assert min(clear) < -0.001 < max(clear)
    ok = check(HAND, _placed(np.full(15, 0.2), [0, 0, 0.3]), free_space)
    assert not ok.collides[0]
    assert CollisionSettings().tolerance == 0.001


@pytest.mark.parametrize("name", ["ball", "cylinder", "box"])
def test_the_compiled_closing_equals_its_numpy_path(name):
    from synergrasp.synthesis._closing_kernels import close_nb
    from synergrasp.synthesis.closing import ClosingSettings, _Clearances, _close, _opposition_abduction
    from synergrasp.synthesis.planner import PlannerSettings, plan

    hand, scene, s = hand_model(), catalogue_scene(name), ClosingSettings()
    grasp = plan(scene, load_synergies(), PlannerSettings.flat(seed=1, iterations=300))
    q0 = hand.clamp(np.array([grasp.preshape[j] for j in JOINT_NAMES]))
    R, t = rpy_to_matrix(grasp.wrist_world["rpy"]), np.asarray(grasp.wrist_world["xyz"])
    goal = _opposition_abduction(hand, scene.target, R, t)
    compiled = _Clearances(hand, scene, R, t)
    q_nb = close_nb(q0.copy(), hand.upper, goal, compiled.placement, np.empty((3, 15)), s.step, s.max_steps, s.bisections,
                    s.collision.tolerance)
    numpy_path = _Clearances(hand, scene, R, t)
    numpy_path.compiled = False
    q_np = _close(hand, q0.copy(), goal, numpy_path, s)
    assert np.abs(q_nb - q0).max() > 0.02       # the fingers closed
    np.testing.assert_allclose(q_nb, q_np, atol=1e-9)
