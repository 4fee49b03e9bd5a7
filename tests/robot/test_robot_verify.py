"""Candidate plans checked in simulation (robot/verify.py, ``synergrasp synthesize --verify``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from synergrasp.errors import RobotError
from synergrasp.robot.execute import ExecuteSettings, execute, plan_frames
from synergrasp.robot.plans import handbuilt_plans
from synergrasp.robot.verify import VerifySettings, _displaced, _hold_checks, _run_plans, verified_plan
from synergrasp.rotations import pose_matrix
from synergrasp.synthesis.objects import catalogue_scene
from synergrasp.synthesis.planner import PlannerSettings, load_synergies, plan

pytestmark = pytest.mark.slow   # candidate plans executed in MuJoCo

FAST = ExecuteSettings(reach_duration_s=2.0)


def _limp() -> ExecuteSettings:
    """A hand without flexion gains: it closes on nothing and can lift nothing."""
    return ExecuteSettings(reach_duration_s=2.0, hand=replace(ExecuteSettings().hand, kp=(6.0, 0.0, 0.0), kd=(0.25, 0.0, 0.0)))


@pytest.fixture(scope="module")
def ball_plan():
    return plan(catalogue_scene("ball"), load_synergies(), PlannerSettings(seed=4))


def test_displaced_moves_the_wrist_and_keeps_the_frames_consistent(ball_plan):
    offset, rotation = np.array([0.002, -0.001, 0.003]), np.radians([1.0, -2.0, 3.0])
    moved = _displaced(ball_plan, offset, rotation)
    np.testing.assert_allclose(np.subtract(moved.wrist_world["xyz"], ball_plan.wrist_world["xyz"]), offset, atol=1e-15)
    np.testing.assert_allclose(np.subtract(moved.wrist_world["rpy"], ball_plan.wrist_world["rpy"]), rotation, atol=1e-15)
    base_world, _, wrist_base = plan_frames(moved)   # the executor's own consistency check
    ww = moved.wrist_world
    np.testing.assert_allclose(base_world @ wrist_base, pose_matrix(ww["xyz"], ww["rpy"]), atol=1e-12)
    assert ball_plan.wrist_world["xyz"] != moved.wrist_world["xyz"]        # the original is left as it was


def test_hold_checks_roll_out_each_run_and_a_limp_hand_holds_nothing(ball_plan):
    plans = _run_plans(ball_plan, VerifySettings(runs=3), [4, 0])
    assert plans[0] is ball_plan and len({str(p.wrist_world) for p in plans}) == 3   # as planned, then displaced
    assert _run_plans(ball_plan, VerifySettings(runs=3), [4, 0])[2].wrist_world == plans[2].wrist_world   # its own generator
    handbuilt = dict(handbuilt_plans())["ball"]       # held in the executor (tests/test_robot_rollout.py)
    held, = _hold_checks([handbuilt], VerifySettings(runs=2, execute=FAST), [[4, 0]], workers=2)
    assert held.held == held.lifted == 2 and len(held.outcomes) == 2 and not held.refused
    limp, = _hold_checks([ball_plan], VerifySettings(runs=3, execute=_limp()), [[4, 0]], workers=2)
    assert limp.lifted == limp.held == 0 and 1 <= len(limp.outcomes) <= 3 and not limp.refused


def test_verified_plan_keeps_the_first_candidate_held_in_every_run():
    syn, scene = load_synergies(), catalogue_scene("ball")
    p = verified_plan(scene, syn, PlannerSettings(seed=4), VerifySettings(runs=2, execute=FAST, workers=2))
    v = p.verification
    assert v.passed and v.held_runs == v.lifted_runs == 2 and v.runs == 2 and v.candidates_tried == len(v.tried) >= 1
    assert [t["held_runs"] for t in v.tried][-1] == 2 and all(t["held_runs"] < 2 for t in v.tried[:-1])
    assert p.selection["holds"]
    one = verified_plan(scene, syn, PlannerSettings(seed=4), VerifySettings(runs=2, execute=FAST, workers=1, batch=2))
    assert one.wrist_world == p.wrist_world and one.verification.tried == v.tried   # whatever the workers and batch
    report = execute(p, FAST)     # the whole execution, reach included
    assert report.lifted


def test_verified_plan_that_never_lifts_says_so_and_keeps_a_candidate():
    syn, scene = load_synergies(), catalogue_scene("ball")
    p = verified_plan(scene, syn, PlannerSettings.flat(seed=4, iterations=200),
                      VerifySettings(runs=2, max_candidates=3, per_chain=1, execute=_limp(), workers=2))
    v = p.verification
    # one candidate per chain: at least 3 chains (a chain may close no state to a holding grasp)
    assert not v.passed and v.lifted_runs == v.held_runs == 0 and v.candidates_tried == 3 and v.chains_annealed >= 3
    assert any("verification" in w for w in p.warnings)
    with pytest.raises(RobotError, match=r"VerifySettings\.runs must be a number ≥ 1, got 0"):
        VerifySettings(runs=0)


def test_verify_of_an_object_the_robot_cannot_reach_is_one_error_line(tmp_path, capsys):
    from synergrasp.cli import main

    out = tmp_path / "far.json"
    code = main(["synthesize", "--object", "ball", "--at", "1.5,0,0.13", "-o", str(out), "--verify", "--iterations", "100"])
    err = capsys.readouterr().err.strip().splitlines()
    # refused before any search: 2.3 m from the shoulder is beyond the arm's reach with the hand
    assert code == 1 and len(err) == 1 and "beyond its reach" in err[0] and not out.exists()


def test_cli_synthesize_verify_writes_the_check_into_the_plan(tmp_path, capsys):
    from synergrasp.cli import main
    from synergrasp.synthesis.plan import load_plan

    out = tmp_path / "ball.json"
    assert main(["synthesize", "--object", "ball", "--seed", "4", "-o", str(out), "--verify", "--verify-runs", "1", "--json"]) == 0
    summary = __import__("json").loads(capsys.readouterr().out)
    v = load_plan(out).verification
    assert v.to_dict() == summary["verification"] and v.passed and v.runs == 1 and v.held_runs == v.lifted_runs == 1
