"""Executions as parallel MuJoCo rollouts (robot/rollout.py) agree with the executor (robot/execute.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from synergrasp.robot.execute import ExecuteSettings, execute
from synergrasp.robot.hand_control import ClosingCommand
from synergrasp.robot.plans import handbuilt_plans
from synergrasp.robot.rollout import RolloutSettings, rollout_executions

FROM_REACH_END = ExecuteSettings(skip_reach=True)
LIMP = replace(FROM_REACH_END, hand=replace(FROM_REACH_END.hand, kp=(6.0, 0.0, 0.0), kd=(0.25, 0.0, 0.0)))


def test_advancing_several_steps_at_once_is_the_same_as_one_at_a_time():
    q0, pre = np.zeros(15), np.full(15, 0.6)
    one, many = ClosingCommand(q0, pre, 2.0), ClosingCommand(q0, pre, 2.0)
    q, prox, dist = np.full(15, 0.1), np.array([0.0, 3.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.5, 0.0, 0.0, 0.0])
    rows = [one.update(0.001, q, prox, dist) for _ in range(7)]
    q_ref, dq_ref = many.advance(0.001, 7, q, prox, dist)
    np.testing.assert_array_equal(q_ref, [r[0] for r in rows])
    np.testing.assert_array_equal(dq_ref, [r[1] for r in rows])
    np.testing.assert_array_equal(one.tau, many.tau)
    np.testing.assert_array_equal(one.pressing, many.pressing)


@pytest.mark.slow
def test_rollout_verdicts_agree_with_the_executor_on_known_grasps():
    """The hand-built ball grasp is held; the hand-built cylinder grasp lifts and fails the first
    disturbance axis (+x); a hand without flexion gains lifts nothing: so in the executor, so in the
    rollouts, and the disturbance moves agree within a few millimetres."""
    plans = dict(handbuilt_plans())
    cases = [(plans["ball"], FROM_REACH_END), (plans["cylinder"], FROM_REACH_END), (plans["ball"], LIMP)]
    reports = [execute(p, s) for p, s in cases]
    rolled = [rollout_executions([p], s, RolloutSettings(threads=2))[0] for p, s in cases]
    assert [(r.lifted, r.held) for r in reports] == [(True, True), (True, False), (False, False)]
    assert [(o.lifted, o.held) for o in rolled] == [(r.lifted, r.held) for r in reports]
    for report, outcome in zip(reports, rolled):
        axes = report.disturbance["per_axis"]
        assert [a["axis"] for a in outcome.per_axis] == [a["axis"] for a in axes]
        assert [a["passed"] for a in outcome.per_axis] == [a["passed"] for a in axes]
        np.testing.assert_allclose([a["moved_m"] for a in outcome.per_axis], [a["moved_m"] for a in axes], atol=0.005)
        assert outcome.sim_problem is None and abs(outcome.rise_m - report.object_rise_m) < 0.01


@pytest.mark.slow
def test_runs_of_a_group_stop_at_its_first_failure_and_refusals_are_named():
    plans = dict(handbuilt_plans())
    far = replace(plans["ball"], wrist_world={"xyz": [2.0, 0.0, 0.5], "rpy": [0.0, 0.0, 0.0]})
    out = rollout_executions([plans["ball"], plans["ball"], far], LIMP, RolloutSettings(threads=2), groups=[0, 0, 1])
    assert not out[0].lifted and not out[1].lifted and not out[0].stopped
    assert out[2].refused and not out[2].lifted
