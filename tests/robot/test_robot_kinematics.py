"""Robot stage: LWR 4+ kinematics, CLIK, trajectories and their limit checks."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from synergrasp.errors import RobotError
from synergrasp.robot import arm, clik, trajectory
from synergrasp.robot._kernels import fk_jacobian_nb
from synergrasp.robot.execute import HOME
from synergrasp.hardware import default_mount
from synergrasp.rotations import pose_matrix


def _urdf():
    yourdfpy = pytest.importorskip("yourdfpy")
    path = resources.files("synergrasp.robot").joinpath("data/lwr4plus.urdf")
    return yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True)


def test_fk_matches_urdf_at_random_joints(rng):
    urdf = _urdf()
    model = arm.load_arm()
    qs = rng.uniform(model.lower, model.upper, size=(25, 7))
    ours = arm.forward_kinematics(qs)
    for q, t in zip(qs, ours):
        urdf.update_cfg(dict(zip(model.urdf_joint_names, q)))
        np.testing.assert_allclose(t, urdf.get_transform("lwr_7_link", "world"), atol=1e-9)


def test_fk_matches_the_shared_reference_urdf(reference_dir, rng):
    yourdfpy = pytest.importorskip("yourdfpy")
    urdf = yourdfpy.URDF.load(str(reference_dir / "kinematics" / "lwr4plus_nomesh.urdf"), load_meshes=False,
                              build_scene_graph=True)
    model = arm.load_arm()
    q = rng.uniform(model.lower, model.upper, size=7)
    urdf.update_cfg(dict(zip(model.urdf_joint_names, q)))
    np.testing.assert_allclose(arm.forward_kinematics(q), urdf.get_transform("lwr_7_link", "world"), atol=1e-9)


def test_jacobian_matches_finite_differences(rng):
    eps = 1e-6
    for q in rng.uniform(-2.0, 2.0, size=(5, 7)):
        jac = arm.jacobian(q)
        num = np.zeros((6, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = eps
            tp, tm = arm.forward_kinematics(q + dq), arm.forward_kinematics(q - dq)
            num[:3, i] = (tp[:3, 3] - tm[:3, 3]) / (2 * eps)
            num[3:, i] = Rotation.from_matrix(tp[:3, :3] @ tm[:3, :3].T).as_rotvec() / (2 * eps)
        np.testing.assert_allclose(jac, num, atol=1e-7)


def test_numba_kernel_equals_numpy(rng):
    q = rng.uniform(-2.0, 2.0, size=7)
    pose, jac = np.empty((4, 4)), np.empty((6, 7))
    fk_jacobian_nb(q, arm.dh_arrays(), pose, jac)
    np.testing.assert_allclose(pose, arm.forward_kinematics(q), atol=1e-14)
    np.testing.assert_allclose(jac, arm.jacobian(q), atol=1e-14)


def test_vectorised_fk_keeps_batch_shape(rng):
    q = rng.uniform(-1, 1, size=(3, 4, 7))
    assert arm.forward_kinematics(q).shape == (3, 4, 4, 4)
    assert arm.jacobian(q).shape == (3, 4, 6, 7)
    np.testing.assert_allclose(arm.forward_kinematics(q)[1, 2], arm.forward_kinematics(q[1, 2]))


def test_minimum_jerk_boundary_conditions():
    duration = 2.0
    s, ds, dds = trajectory._minimum_jerk(np.array([0.0, duration]), duration)
    np.testing.assert_allclose(s, [0.0, 1.0])
    np.testing.assert_allclose(ds, [0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(dds, [0.0, 0.0], atol=1e-15)
    # the derivatives are the true derivatives of s
    t = np.linspace(0, duration, 2001)
    s, ds, dds = trajectory._minimum_jerk(t, duration)
    np.testing.assert_allclose(np.gradient(s, t)[1:-1], ds[1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(ds, t)[1:-1], dds[1:-1], atol=1e-4)


def test_pose_path_ends_and_velocities():
    start = pose_matrix([0.5, -0.2, 0.4], [0.0, 0.0, -0.3])
    goal = pose_matrix([0.6, 0.05, 0.15], [0.2, -0.1, 0.1])
    path = trajectory.minimum_jerk_pose_path(start, goal, 1.0, 500)
    mats = path.matrices()
    np.testing.assert_allclose(mats[0], start, atol=1e-12)
    np.testing.assert_allclose(mats[-1], goal, atol=1e-12)
    np.testing.assert_allclose(path.velocity[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(path.angular_velocity[[0, -1]], 0.0, atol=1e-12)
    # angular velocity integrates the slerp: R_{k+1} ≈ Exp(ω dt) R_k
    dt = path.t[1] - path.t[0]
    k = 250
    step = Rotation.from_matrix(mats[k + 1, :3, :3] @ mats[k, :3, :3].T).as_rotvec() / dt
    np.testing.assert_allclose(step, path.angular_velocity[k], rtol=1e-2)


def test_cubic_joint_path():
    t, q, dq = trajectory.cubic_joint_path(np.zeros(3), np.array([1.0, -0.5, 0.2]), 2.0, 100)
    np.testing.assert_allclose(q[0], 0.0)
    np.testing.assert_allclose(q[-1], [1.0, -0.5, 0.2])
    np.testing.assert_allclose(dq[[0, -1]], 0.0, atol=1e-12)
    assert len(t) == 201


def _at_home():
    """(hand mount, the home joints, the hand's pose there): where the reach tests start."""
    mount = default_mount()
    q0 = np.asarray(HOME)
    return mount, q0, arm.forward_kinematics(q0) @ mount


def _goal(xyz, rpy):
    return pose_matrix(xyz, rpy)


def test_clik_reaches_a_reachable_pose():
    mount, q0, start = _at_home()
    goal = _goal([0.66, 0.04, 0.13], [0.0, 0.1, 0.05])
    path = trajectory.minimum_jerk_pose_path(start, goal, 4.0, 1000)
    result = clik.plan_joint_path(q0, path, mount)
    reached = arm.forward_kinematics(result.q[-1]) @ mount
    assert np.linalg.norm(reached[:3, 3] - goal[:3, 3]) < 1e-5            # 0.01 mm
    angle = Rotation.from_matrix(goal[:3, :3].T @ reached[:3, :3]).magnitude()
    assert angle < np.radians(0.01)
    model = arm.load_arm()
    # no sample exceeds a joint position or velocity limit
    assert np.all(result.q >= model.lower) and np.all(result.q <= model.upper)
    assert np.all(np.abs(result.dq) <= model.velocity_limit)
    # the samples are consistent with the velocities they carry
    np.testing.assert_allclose(np.diff(result.q, axis=0), result.dq[:-1] * (path.t[1] - path.t[0]), atol=1e-12)


def test_clik_refuses_an_unreachable_pose():
    mount, q0, start = _at_home()
    goal = _goal([1.3, 0.0, 0.3], [0.0, 0.0, 0.0])
    path = trajectory.minimum_jerk_pose_path(start, goal, 4.0, 500)
    with pytest.raises(RobotError, match="unreachable"):
        clik.plan_joint_path(q0, path, mount)
    too_close = _goal([0.05, 0.0, 0.35], [0.0, 0.0, 0.0])
    with pytest.raises(RobotError, match="unreachable"):
        clik.plan_joint_path(q0, trajectory.minimum_jerk_pose_path(start, too_close, 4.0, 500), mount)


def test_clik_refuses_a_path_that_is_too_fast():
    mount, q0, start = _at_home()
    goal = _goal([0.66, 0.04, 0.13], [0.0, 0.0, 0.0])
    path = trajectory.minimum_jerk_pose_path(start, goal, 0.2, 1000)
    with pytest.raises(RobotError, match="velocity limit"):
        clik.plan_joint_path(q0, path, mount)


def test_joint_path_check_names_the_violated_limit():
    model = arm.load_arm()
    t = np.linspace(0, 1, 11)
    q = np.zeros((11, 7))
    q[5, 3] = model.upper[3] + 0.01
    path = clik.JointPath(t, q, np.zeros((11, 7)), np.ones(11), np.zeros(11), np.zeros(11))
    with pytest.raises(RobotError, match="position limit of a4"):
        clik._check_joint_path(path)
    path = clik.JointPath(t, np.zeros((11, 7)), np.zeros((11, 7)), np.full(11, 1e-4), np.zeros(11), np.zeros(11))
    with pytest.raises(RobotError, match="singularity"):
        clik._check_joint_path(path)
