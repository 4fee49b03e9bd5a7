"""Robot stage: the MuJoCo scene, the hand's control, execution of plans, export and the CLI."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from synergrasp.errors import FormatError, RobotError
from synergrasp.robot.execute import HOME, ExecuteSettings, execute, plan_motion
from synergrasp.hardware import default_mount, load_hand
from synergrasp.robot.hand import FINGERS, JOINT_NAMES
from synergrasp.robot.plans import handbuilt_plan
from synergrasp.robot.simulation import Simulation
from synergrasp.rotations import pose_matrix
from synergrasp.synthesis.plan import load_plan, save_plan

pytestmark = pytest.mark.slow   # whole executions in MuJoCo

FAST = dict(reach_duration_s=2.0)


def _plan(name="ball", **kw):
    return handbuilt_plan(name, **kw)


@pytest.fixture(scope="module")
def ball_execution():
    """One simulated execution of the hand-built ball plan, shared by the tests that read it."""
    return execute(_plan("ball"), ExecuteSettings(**FAST))


def test_mujoco_fingertips_match_synthesis_hand_model(rng):
    import mujoco

    from synergrasp.robot_hand.model import forward_hand_frame, hand_model

    hand = load_hand()
    obj = {"kind": "sphere", "radius": 0.03, "centre": [0.3, 0.3, 0.13]}
    base = pose_matrix([-0.8, -0.1, 0.0], [0.0, 0.0, 0.0])
    sim = Simulation(obj, base, default_mount(), np.asarray(HOME), hand.lower)
    m, d = sim.model, sim.data
    for _ in range(3):
        q = rng.uniform(hand.lower, hand.upper)
        for k, name in enumerate(JOINT_NAMES):
            d.qpos[m.joint(name).qposadr[0]] = q[k]
        for f in FINGERS:
            d.qpos[m.joint(f"{f}_dip").qposadr[0]] = q[JOINT_NAMES.index(f"{f}_pip")]
        mujoco.mj_kinematics(m, d)
        hand_world = sim.hand_pose_world()
        tips = np.array([d.site_xpos[m.site(f"{f}_tip").id] for f in FINGERS])
        tips_hand = (tips - hand_world[:3, 3]) @ hand_world[:3, :3]
        expected = forward_hand_frame(hand_model(), q).joints[:, 3]
        # 1 µm: the datasheet rotations have 6 decimals; MuJoCo makes them orthonormal quaternions
        np.testing.assert_allclose(tips_hand, expected, atol=1e-6)


def test_the_simulated_fingers_collide_where_the_planner_model_says(rng):
    """The scene's hand collides with itself exactly where the planner's self-collision model
    (synergrasp/robot_hand/self_collision.py) says, with the same depth: every link against the
    other fingers' links, the palm against the thumb's links and the long fingers' medial and distal
    links; never a finger against itself or a long finger's proximal link against the palm."""
    import mujoco

    from synergrasp.robot_hand.model import LINK_NAMES, hand_model
    from synergrasp.robot_hand.self_collision import LINK_PAIRS, PALM_LINKS, self_clearances

    hand = load_hand()
    obj = {"kind": "sphere", "radius": 0.03, "centre": [0.3, 0.3, 0.13]}   # out of the hand's way
    base = pose_matrix([-0.8, -0.1, 0.0], [0.0, 0.0, 0.0])
    sim = Simulation(obj, base, default_mount(), np.asarray(HOME), hand.lower)
    m, d = sim.model, sim.data
    part = {"proximal": "mcp", "medial": "pip", "distal": "dip"}
    geom = [m.geom(f"{n.split('_')[0]}_{part[n.split('_')[1]]}_link").id for n in LINK_NAMES]
    palm = m.geom("palm_box").id
    hand_geoms = set(geom) | {palm}
    checked = {frozenset((geom[i], geom[j])) for i, j in LINK_PAIRS} | {frozenset((geom[k], palm)) for k in PALM_LINKS}
    touching = 0
    for q in rng.uniform(hand.lower, hand.upper, size=(60, 15)):
        sim.reset(np.asarray(HOME), q)                                   # mj_forward: the contacts at q
        depth = {}
        for c in d.contact[:d.ncon]:
            pair = frozenset((int(c.geom1), int(c.geom2)))
            if pair <= hand_geoms:
                assert pair in checked, [m.geom(g).name for g in pair]
                depth[pair] = max(depth.get(pair, 0.0), -float(c.dist))
        clear = self_clearances(hand_model(), q)[0]
        pairs = [frozenset((geom[i], geom[j])) for i, j in LINK_PAIRS] + [frozenset((geom[k], palm)) for k in PALM_LINKS]
        for pair, c in zip(pairs, clear):
            if c < -1e-4:
                touching += 1
                assert depth.get(pair, 0.0) == pytest.approx(-c, abs=1e-4)
            elif c > 1e-4:
                assert pair not in depth
    assert touching > 20                                                  # random postures collide often


def test_coupled_distal_joints_move_with_their_pip():
    hand = load_hand()
    obj = {"kind": "sphere", "radius": 0.03, "centre": [0.3, 0.3, 0.13]}   # out of the hand's way
    base = pose_matrix([-0.8, -0.1, 0.0], [0.0, 0.0, 0.0])
    q_home = np.asarray(HOME)
    sim = Simulation(obj, base, default_mount(), q_home, hand.lower)
    target = hand.lower.copy()
    target[2::3] = 0.9                                                    # every pip to 0.9 rad
    z7, z15 = np.zeros(7), np.zeros(15)
    dip = [sim.model.joint(f"{f}_dip").qposadr[0] for f in FINGERS]
    gaps = []
    for _ in range(1500):
        sim.step(q_home, z7, z7, target, z15)
        gaps.append(np.abs(sim.data.qpos[dip] - sim.hand_joints()[2::3]).max())
    pip = sim.hand_joints()[2::3]
    np.testing.assert_allclose(pip, 0.9, atol=0.02)                       # the PD law got there
    assert max(gaps) < 0.01                                               # dip followed all the way


def test_reach_preshape_close_lift_holds_the_ball(ball_execution):
    report = ball_execution
    assert report.to_dict()["format"] == "synergrasp.execution/1"
    assert report.wrist_position_error_m < 1e-3
    assert report.wrist_orientation_error_rad < np.radians(0.5)
    assert report.lifted is True
    assert report.object_rise_m > 0.08
    assert report.closed_links
    assert set(report.preshape_joint_error_rad) == set(JOINT_NAMES)
    assert all(abs(v["mean"]) < 0.02 for v in report.preshape_joint_error_rad.values())
    assert set(report.torques_nm) == set(JOINT_NAMES)
    hand = load_hand()
    for k, name in enumerate(JOINT_NAMES):
        assert abs(report.torques_nm[name]["mean"]) <= hand.effort[k] + 1e-9
    assert set(report.arm_joints) == {f"a{i}" for i in range(1, 8)}
    np.testing.assert_allclose(report.mount, default_mount())
    json.dumps(report.to_dict(), allow_nan=False)
    # physical, and the disturbance test (m·g along ±x, ±y, ±z) passed along all six axes
    assert report.sim_ok is True and report.sim_problem is None
    dist = report.disturbance
    assert report.held is True and dist["passed"] is True
    assert [a["axis"] for a in dist["per_axis"]] == ["+x", "-x", "+y", "-y", "+z", "-z"]
    assert all(a["moved_m"] < 0.02 and a["turned_rad"] < np.radians(15) for a in dist["per_axis"])
    assert dist["force_n"] == pytest.approx(report.object_mass_kg * 9.81)
    assert dist["contacts"] >= 3 and 0.0 < dist["max_penetration_mm"] < 5.0


def test_the_held_object_hangs_on_the_hand_and_the_squeeze_is_balanced(ball_execution):
    report = ball_execution
    weight = report.object_mass_kg * 9.81
    # held at rest: the hand's contacts carry exactly the weight, upwards (sign and frame of the forces)
    np.testing.assert_allclose(report.hold_hand_force_n, [0.0, 0.0, weight], atol=0.1 * weight)
    # the hand-built ball grasp opposes its fingers with the palm: the closed squeeze does not press
    # the ball into its stand (the hand's net force on it is at most about its weight, upwards)
    assert np.linalg.norm(report.closing_hand_force_n) < 1.1 * weight and report.closing_hand_force_n[2] > -0.1 * weight
    assert report.closing_hand_force_to_weight == pytest.approx(np.linalg.norm(report.closing_hand_force_n) / weight)
    # the palm already touches, so the wrist does not advance after closing
    assert report.envelop_palm_contact is True and report.envelop_travel_m == 0.0
    # the contact loads: the support carried the object at the end of closing unless the squeeze had
    # already lifted it off (then the hand carries its weight), the hand alone in the hold, every
    # contact inside its friction cone (μ = 1), and the hand's contact forces hold the weight
    closed, held = report.contact_loads_closed, report.contact_loads_hold
    assert (any(name == "table" or name.startswith("stand") for name in closed)
            or report.closing_hand_force_n[2] == pytest.approx(weight, rel=0.1))
    assert held and not any(name == "table" or name.startswith("stand") for name in held)
    # the support carried the ball's weight at the end of the approach (the open hand came in without
    # touching it); the squeeze then lifted it off, and the palm already touched, so no envelop
    load = report.support_load_n
    assert load["approach"] == pytest.approx(weight, rel=0.05)
    assert load["closed"] == pytest.approx(sum(v["normal_n"] for k, v in closed.items() if k == "table" or k.startswith("stand")), abs=0.05)
    assert load["enveloped"] == load["closed"]
    assert all(0.0 <= v["friction_use"] <= 1.0 + 1e-6 and v["normal_n"] > 0 for v in [*closed.values(), *held.values()])
    assert sum(v["normal_n"] * np.hypot(1.0, v["friction_use"]) for v in held.values()) >= 0.9 * weight


def test_simulated_motion_respects_the_joint_limits(ball_execution):
    from synergrasp.robot.arm import load_arm

    arm = load_arm()
    log = ball_execution.log
    assert np.all(log["q_arm"] >= arm.lower) and np.all(log["q_arm"] <= arm.upper)
    assert np.all(np.abs(log["dq_arm"]) <= arm.velocity_limit)
    reach = ball_execution.motion.reach
    assert np.all(np.abs(reach.dq) <= arm.velocity_limit)


def test_the_object_is_free_and_only_pushed_by_contacts(ball_execution):
    log = ball_execution.log
    phase = np.asarray(log["phase"])
    pos = log["object_pos"]
    # on its stand (at most nudged by a light touch) until the hand closes on it, then carried up
    before = pos[np.isin(phase, ["settle", "reach", "preshape", "approach"])]
    assert np.ptp(before, axis=0).max() < 5e-3
    assert pos[-1, 2] - pos[phase == "preshape"][-1, 2] > 0.08


def test_without_fingers_the_ball_is_not_lifted():
    plan = _plan("ball")
    hand = load_hand()
    limp = replace(ExecuteSettings().hand, kp=(6.0, 0.0, 0.0), kd=(0.25, 0.0, 0.0))   # a limp hand cannot hold anything
    settings = ExecuteSettings(**FAST, hand=limp)
    result = execute(plan, settings)
    assert result.lifted is False
    assert hand.effort.shape == (15,)


def _hand_at_home(obj: dict):
    """A simulation of ``obj`` with the arm at home and the hand open; the object's stand (which
    would pass through the hand) is taken out of the collisions, as if the object had been lifted off it."""
    from synergrasp.robot.hand_control import ClosingCommand

    hand = load_hand()
    base = pose_matrix([-0.8, -0.1, 0.0], [0.0, 0.0, 0.0])
    q_home, q_open = np.asarray(HOME), hand.open_posture()
    sim = Simulation(obj, base, default_mount(), q_home, q_open)
    for k in range(sim.model.ngeom):
        if sim.model.geom(k).name.startswith("stand"):
            sim.model.geom_contype[k] = sim.model.geom_conaffinity[k] = 0
    # a grip force this small stops a finger as soon as it touches: the hand holds its posture
    return sim, q_home, ClosingCommand(q_open, q_open, 0.02)


def test_an_object_held_by_one_finger_fails_the_disturbance_test():
    # a flat plate resting across the open thumb (the top finger with the hand's plane vertical):
    # one finger carries it against gravity and it stays put, but nothing opposes a push along the finger
    sim, q_home, command = _hand_at_home({"kind": "sphere", "radius": 0.02, "centre": [0.3, 0.3, 0.13]})
    thumb = sim.data.geom_xpos[sim.model.geom("thumb_pip_link").id]
    plate = {"kind": "box", "size": [0.06, 0.06, 0.01], "centre": (thumb + [0.0, 0.0, 0.015]).tolist()}
    sim, q_home, command = _hand_at_home(plate)
    zero = np.zeros((1000, 7))
    sim.grasp(np.broadcast_to(q_home, (1000, 7)), zero, zero, command, "hold")
    rest = sim.object_position()
    sim.grasp(np.broadcast_to(q_home, (500, 7)), zero[:500], zero[:500], command, "hold")
    assert np.linalg.norm(sim.object_position() - rest) < 1e-3          # held, at rest
    assert {name.split("_")[0] for name in sim.touching_links()} == {"thumb"}
    weight = float(sim.model.body_mass[sim.object_body]) * 9.81
    per_axis = sim.disturb(q_home, command, weight, 1000, 0.02, np.radians(15))
    assert not all(a["passed"] for a in per_axis)
    failed = per_axis[-1]
    assert failed["moved_m"] >= 0.02 or failed["turned_rad"] >= np.radians(15)
    assert sim.problem is None                                          # a failed grasp, not an unphysical run


def test_unphysical_states_are_named():
    ball = {"kind": "sphere", "radius": 0.02, "centre": [0.3, 0.3, 0.13]}
    cases = {"below the table top": lambda d, a: d.qpos.__setitem__(slice(a, a + 3), [0.3, 0.3, -0.2]),
             "energy blow-up": lambda d, a: d.qvel.__setitem__(slice(a, a + 3), [40.0, 0.0, 0.0]),
             "non-finite": lambda d, a: d.qvel.__setitem__(a, np.nan)}
    for what, spoil in cases.items():
        sim, q_home, command = _hand_at_home(ball)
        zero = np.zeros((20, 7))
        sim.grasp(np.broadcast_to(q_home, (20, 7)), zero, zero, command, "hold")
        assert sim.problem is None
        joint = sim.model.body_jntadr[sim.object_body]
        spoil(sim.data, int(sim.model.jnt_qposadr[joint]) if what == "below the table top"
              else int(sim.model.jnt_dofadr[joint]))
        sim.grasp(np.broadcast_to(q_home, (20, 7)), zero, zero, command, "hold")
        assert sim.problem is not None and (what in sim.problem or "diverged" in sim.problem and what == "non-finite"), (what, sim.problem)
    # a box sunk 2 cm into the table: a contact overlapping deeper than the limit
    sim, q_home, command = _hand_at_home({"kind": "box", "size": [0.05, 0.05, 0.05], "centre": [0.3, 0.3, 0.025]})
    joint = sim.model.body_jntadr[sim.object_body]
    sim.data.qpos[sim.model.jnt_qposadr[joint] + 2] = 0.005
    sim.grasp(np.broadcast_to(q_home, (20, 7)), zero, zero, command, "hold")
    assert sim.problem is not None and "penetration" in sim.problem and "table" in sim.problem


@pytest.mark.slow
def test_an_unphysical_run_fails_as_unphysical_not_as_not_lifted():
    from synergrasp.robot.simulation import PhysicsLimits

    # a penetration limit no grip can keep (0.01 mm): the same ball grasp is now an unphysical run
    report = execute(_plan("ball"), ExecuteSettings(**FAST, limits=PhysicsLimits(max_penetration_m=1e-5)))
    assert report.sim_ok is False and "penetration" in report.sim_problem
    assert report.lifted is False and report.held is False and report.disturbance["passed"] is False


@pytest.mark.slow
def test_a_mesh_object_is_planned_executed_and_disturbance_tested(tmp_path, capsys):
    import trimesh
    from dataclasses import replace

    from synergrasp.cli import main
    from synergrasp.synthesis.plan import load_plan

    # the hand-built cylinder grasp, 2 cm lower on the cylinder, on a 64-sided mesh of it: MuJoCo gets
    # its convex parts, the mass is the mesh's volume × the density, and the disturbance test runs
    # after the lift (at the default height the thumb, stopped by the index since the fingers collide
    # with each other, no longer closes over the lid and the mesh cylinder slips out)
    path = tmp_path / "cylinder.stl"
    trimesh.creation.cylinder(radius=0.04, height=0.22, sections=64).export(path)
    plan = _plan("cylinder", in_hand=[0.095, 0.06, -0.105])
    mesh_plan = replace(plan, object={"kind": "mesh", "file": str(path), "centre": plan.object["centre"]},
                        density_kg_m3=300.0)
    report = execute(mesh_plan, ExecuteSettings(**FAST, skip_reach=True))
    analytic = 300.0 * np.pi * 0.04 ** 2 * 0.22
    assert report.object_mass_kg == pytest.approx(analytic, rel=0.02)
    assert report.sim_ok is True and report.lifted is True
    assert report.disturbance["per_axis"] and report.disturbance["contacts"] > 0
    assert report.held == report.disturbance["passed"]
    # planned from the file (its field) and executed by the command line, kinematically here
    out = tmp_path / "mesh_plan.json"
    assert main(["synthesize", "--object", str(path), "--iterations", "30", "--density", "500", "-o", str(out)]) == 0
    planned = load_plan(out)
    assert planned.object["kind"] == "mesh" and planned.object["sha256"] and planned.density_kg_m3 == 500.0
    t = planned.timings
    assert t["total_ms"] == pytest.approx(t["field_ms"] + t["anneal_ms"] + t["closing_ms"] + t["epsilon_ms"] + t["hold_ms"]
                                          + t["setup_ms"])
    assert main(["execute", str(out), "--sim", "kinematic", "--reach-s", "2"]) == 0
    path.write_bytes(path.read_bytes() + b" ")                 # the file changed since it was planned
    capsys.readouterr()
    assert main(["execute", str(out), "--reach-s", "2"]) == 1
    assert "changed since it was planned" in capsys.readouterr().err


def test_kinematic_mode_reports_without_physics():
    result = execute(_plan("cylinder"), ExecuteSettings(**FAST), sim="kinematic")
    report = result
    assert report.physics is False and report.lifted is False
    assert report.wrist_position_error_m < 1e-5
    assert report.wrist_orientation_error_rad < np.radians(0.01)


def test_bad_plans_give_clear_errors(tmp_path):
    path = tmp_path / "x.json"
    path.write_text(json.dumps({"format": "something/else"}))
    with pytest.raises(FormatError, match="not a grasp plan"):
        execute(load_plan(path))
    plan = _plan("ball")
    plan = replace(plan, preshape={k: v for k, v in plan.preshape.items() if k != "thumb_mcp"})
    with pytest.raises(RobotError, match="thumb_mcp"):
        plan_motion(plan)
    below = _plan("ball", centre=[0.0, 0.0, 0.03], in_hand=[0.105, 0.042, 0.05])
    below = replace(below, object={**below.object, "centre": [0.0, 0.0, 0.13]})
    with pytest.raises(RobotError, match="below the table"):
        plan_motion(below)
    low = _plan("ball", centre=[0.0, 0.0, 0.035])
    with pytest.raises(RobotError, match="below the table"):
        plan_motion(low)
    far = _plan("ball", centre=[0.6, 0.0, 0.13])
    with pytest.raises(RobotError, match="unreachable"):
        plan_motion(far)
    skew = _plan("ball")
    xyz = skew.wrist_robot_base["xyz"]
    skew = replace(skew, wrist_robot_base={**skew.wrist_robot_base, "xyz": [xyz[0] + 0.05, *xyz[1:]]})
    with pytest.raises(RobotError, match="disagrees"):
        plan_motion(skew)
    bad_mount = _plan("ball")
    bad_mount = replace(bad_mount, settings={**bad_mount.settings, "mount": [[1, 0], [0, 1]]})
    with pytest.raises(FormatError, match="mount"):
        plan_motion(bad_mount)


def test_default_base_is_refused_with_the_reason():
    plan = _plan("ball", robot_base={"xyz": [-0.55, -0.10, 0.0], "rpy": [0.0, 0.0, 0.0]})
    with pytest.raises(RobotError, match="unreachable|position limit"):
        plan_motion(plan, ExecuteSettings(**FAST))


def test_mcap_and_csv_export_read_back(tmp_path, ball_execution):
    import pandas as pd
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from synergrasp.robot.export import write_csv, write_mcap

    path = tmp_path / "motion.mcap"
    counts = write_mcap(path, ball_execution)
    seen = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            seen.setdefault(channel.topic, []).append((schema.name, decoded))
    assert {t: len(v) for t, v in seen.items()} == counts
    name, traj = seen["/arm/joint_trajectory"][0]
    assert name == "trajectory_msgs/msg/JointTrajectory"
    assert list(traj.joint_names) == [f"a{i}" for i in range(1, 8)]
    reach = ball_execution.motion.reach
    assert len(traj.points) == len(reach.t)
    np.testing.assert_allclose(traj.points[-1].positions, reach.q[-1])
    last = traj.points[-1].time_from_start
    assert abs(last.sec + last.nanosec * 1e-9 - (reach.t[-1] - reach.t[0])) < 1e-6
    name, hand_traj = seen["/hand/joint_trajectory"][0]
    assert list(hand_traj.joint_names) == list(JOINT_NAMES)
    name, state = seen["/joint_states"][-1]
    assert name == "sensor_msgs/msg/JointState" and len(state.name) == 22 and len(state.effort) == 22
    np.testing.assert_allclose(state.position[:7], ball_execution.log["q_arm"][-1], atol=1e-3)
    rows = write_csv(tmp_path / "motion.csv", ball_execution)
    frame = pd.read_csv(tmp_path / "motion.csv")
    assert len(frame) == rows == len(ball_execution.log["t"])
    assert {"t", "phase", "a1", "thumb_mcp", "thumb_mcp_effort"} <= set(frame.columns)


def test_cli_execute_writes_report_mcap_and_rrd(tmp_path, capsys):
    from synergrasp.cli import main
    from synergrasp.viz import entity_paths

    plan_path = tmp_path / "plan.json"
    save_plan(plan_path, handbuilt_plan("ball"))
    report, mcap, rrd = tmp_path / "r.json", tmp_path / "m.mcap", tmp_path / "m.rrd"
    assert main(["execute", str(plan_path), "--sim", "kinematic", "--reach-s", "2", "--report", str(report),
                 "--mcap", str(mcap), "--rrd", str(rrd), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["format"] == "synergrasp.execution/1"
    assert json.loads(report.read_text())["wrist_planned"] == out["wrist_planned"]
    assert mcap.stat().st_size > 0
    assert {"/robot/arm", "/robot/hand", "/robot/object"} <= entity_paths(rrd)


def test_log_execution_puts_every_entity_under_its_prefix(tmp_path):
    from synergrasp.viz.execution import log_execution, record_execution
    from synergrasp.viz import entity_paths, recording

    settings = ExecuteSettings(**FAST)
    runs = {name: (execute(_plan(name), settings, sim="kinematic"), _plan(name)) for name in ("ball", "cylinder")}
    path = tmp_path / "two.rrd"
    with recording(path) as rec:
        for name, (execution, plan) in runs.items():
            log_execution(rec, execution, plan, prefix=f"robot/{name}")
    paths = entity_paths(path)
    for name in runs:
        assert {f"/robot/{name}/arm", f"/robot/{name}/hand", f"/robot/{name}/object",
                f"/robot/{name}/plots/wrist_z"} <= paths
    assert all(p.startswith(("/robot/ball/", "/robot/cylinder/")) for p in paths)
    single = tmp_path / "one.rrd"
    record_execution(single, *runs["ball"], prefix="exec")
    assert {"/exec/arm", "/exec/object"} <= entity_paths(single)


def test_cli_refuses_a_bad_plan_in_one_line(tmp_path, capsys):
    from synergrasp.cli import main

    path = tmp_path / "plan.json"
    path.write_text("{not json")
    assert main(["execute", str(path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not JSON" in err[0]
    save_plan(path, handbuilt_plan("ball", centre=[0.6, 0.0, 0.13]))
    assert main(["execute", str(path), "--reach-s", "2"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unreachable" in err[0]


def test_closing_command_closes_together_and_stops_at_the_grip_force():
    from synergrasp.robot.hand_control import ClosingCommand, HandControlSettings, opened_preshape, pd_torque

    hand = load_hand()
    settings = HandControlSettings(closing_speed=1.0, release_fraction=0.5, max_lead=(0.0, 10.0, 10.0))
    preshape = hand.lower + np.tile([0.1, 0.6, 0.3], 5)
    preshape[0::3] = 0.1
    start = opened_preshape(preshape, 0.25, hand)
    np.testing.assert_allclose(start[0::3], 0.1)                          # abductions as planned
    np.testing.assert_allclose(start[1::3], hand.lower[1::3] + 0.15)      # flexions a quarter of the way
    cmd = ClosingCommand(start, preshape, 4.0, settings)
    none = np.zeros(5)
    assert cmd.t_preshape == pytest.approx(0.45)                          # the longest travel at 1 rad/s
    q_ref, dq_ref = cmd.update(0.45, start, none, none)
    np.testing.assert_allclose(q_ref, preshape)                           # every joint there at once
    np.testing.assert_allclose(q_ref[0::3], preshape[0::3])
    q = q_ref.copy()
    prox, dist = none.copy(), none.copy()
    prox[1] = 0.5                                                         # index touches with its proximal link
    q_ref, _ = cmd.update(0.1, q, prox, dist)
    assert q_ref[4] == pytest.approx(q[4]) and q_ref[5] == pytest.approx(q[5] + 0.1)   # mcp waits, pip wraps
    assert q_ref[7] == pytest.approx(q[7] + 0.1)                          # the others go on
    assert cmd.fingers_in_contact == ["index"]
    q = q_ref.copy()
    dist[:] = 0.5                                                         # every finger touches: all squeeze
    q_ref, _ = cmd.update(0.1, q, prox, dist)
    np.testing.assert_allclose(q_ref[1::3], q[1::3] + 0.1)
    q = q_ref.copy()
    dist[2] = 5.0                                                         # middle presses with the grip force
    q_ref, _ = cmd.update(0.1, q, prox, dist)
    assert q_ref[7] == pytest.approx(q[7]) and q_ref[8] == pytest.approx(q[8])         # middle: both hold
    assert q_ref[10] == pytest.approx(q[10] + 0.1)                        # the others press on
    q = q_ref.copy()
    dist[2] = 3.0                                                         # above the release force: still held
    q_ref, _ = cmd.update(0.1, q, prox, dist)
    assert q_ref[8] == pytest.approx(q[8])
    dist[2] = 1.0                                                         # the object yielded: press again
    q_ref, _ = cmd.update(0.1, q, prox, dist)
    assert q_ref[8] == pytest.approx(q[8] + 0.1)
    assert cmd.fingers_in_contact == list(FINGERS)
    none = np.zeros(5)
    for _ in range(300):                                                  # the free fingers stop at their limits
        q_ref, dq_ref = cmd.update(0.01, q, none, none)
    np.testing.assert_allclose(q_ref[13::3], hand.upper[13::3])
    assert np.all(dq_ref[13::3] == 0.0)
    tau = pd_torque(np.zeros(15), np.zeros(15), np.full(15, 10.0), np.zeros(15), np.full(15, 5.0), np.zeros(15),
                    hand.effort)
    np.testing.assert_allclose(tau, hand.effort)                          # clipped to the datasheet torques


def test_grip_force_follows_the_object_weight():
    from synergrasp.robot.hand_control import HandControlSettings, grip_force

    settings = HandControlSettings(grip_safety=2.0, grip_force_min_n=2.0)
    assert grip_force(settings, 0.5, 1.0) == pytest.approx(2.0 * 0.5 * 9.81)
    assert grip_force(settings, 0.5, 0.5) == pytest.approx(4.0 * 0.5 * 9.81)      # slipperier: press harder
    assert grip_force(settings, 0.01, 1.0) == 2.0                                  # at least the minimum
    assert grip_force(HandControlSettings(grip_force_n=7.0), 0.5, 1.0) == 7.0


def test_closing_references_never_lead_a_blocked_joint_by_more_than_the_limit():
    from synergrasp.robot.hand_control import ClosingCommand, HandControlSettings

    hand = load_hand()
    settings = HandControlSettings(closing_speed=1.0, max_lead=(0.0, 0.1, 0.1))
    start = hand.open_posture()
    cmd = ClosingCommand(start, start, 4.0, settings)
    for _ in range(100):                                                  # the joints cannot move at all
        q_ref, _ = cmd.update(0.01, start, np.zeros(5), np.zeros(5))
    assert np.all(q_ref - start <= 0.1 + 0.01 + 1e-12)


def test_the_hand_approaches_open_and_ends_at_the_plan_pose():
    settings = ExecuteSettings(**FAST)
    motion = plan_motion(_plan("ball"), settings)
    from synergrasp.robot.arm import forward_kinematics

    end = forward_kinematics(motion.approach.q[-1]) @ motion.mount
    np.testing.assert_allclose(end, motion.wrist_planned, atol=1e-6)
    start = forward_kinematics(motion.reach.q[-1]) @ motion.mount
    back = motion.wrist_planned[:3, 3] - start[:3, 3]                     # the pre-grasp: back along the palm normal
    np.testing.assert_allclose(back, settings.approach_distance_m * motion.wrist_planned[:3, 1], atol=1e-6)
    assert motion.approach_clearance_m >= settings.approach_clearance_m
    assert np.all(motion.preshape_open <= motion.preshape + 1e-12)


def test_the_open_hand_never_comes_in_through_the_table():
    """A low ball, the palm turned 23° up: backing off along the palm's normal (the first approach
    direction) would start the open hand inside the table top; that direction is refused, and the
    next one that keeps it above is taken (the pre-grasp pose is above the grasp)."""
    p = handbuilt_plan("ball", wrist_rpy=[0.4, 0.0, 0.0], centre=[0.0, 0.0, 0.07])
    with pytest.raises(RobotError, match="into the table"):
        plan_motion(p, ExecuteSettings(**FAST, approach_directions=((0.0, -1.0, 0.0),)))
    motion = plan_motion(p, ExecuteSettings(**FAST))
    assert motion.pregrasp[2, 3] > motion.wrist_planned[2, 3] + 0.01


def test_a_synthesised_palm_grasp_of_the_ball_is_lifted():
    """synergrasp synthesize's plan (the shipped synergies, its defaults) wraps the ball onto the palm,
    and the executor lifts it: physics, no hand-made placement."""
    from synergrasp.synthesis.objects import catalogue_scene
    from synergrasp.synthesis.planner import PlannerSettings, load_synergies, plan

    p = plan(catalogue_scene("ball"), load_synergies(), PlannerSettings(seed=1))
    assert p.selection["kind"] == "palm"
    report = execute(p, ExecuteSettings(**FAST))
    assert report.lifted is True and report.object_rise_m > 0.08


def test_skip_reach_starts_where_the_reach_ends_and_simulates_the_rest(ball_execution):
    """ExecuteSettings.skip_reach (the lift check of robot/verify.py): reset at the reach's last
    configuration, the same phases after it, the same pose reached."""
    report = execute(_plan("ball"), ExecuteSettings(**FAST, skip_reach=True))
    full = ball_execution
    assert report.lifted and report.wrist_position_error_m < 1e-3
    reach_s = FAST["reach_duration_s"]
    assert report.timings["sim_time_s"] == pytest.approx(full.timings["sim_time_s"] - reach_s, abs=0.01)
    np.testing.assert_allclose(list(report.arm_joints_reached.values()), list(full.arm_joints_reached.values()), atol=1e-3)
