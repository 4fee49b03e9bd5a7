"""Executions from the reach's end as parallel MuJoCo rollouts (``mujoco.rollout``): ``--verify``'s runs.

:func:`synergrasp.robot.execute.execute` with ``skip_reach`` steps one plan at a time and computes
every torque in Python each millisecond. Here many plans of one scene (candidates, and each with its
wrist displaced) are stepped together by ``mujoco.rollout`` on a pool of threads, ``period`` control
steps at a time, with the same phases, references and verdicts (preshape, approach, closing,
envelop, lift, hold, the disturbance test). The control laws are the executor's, moved into MuJoCo:

- the hand's PD law is a servo actuator per joint (force = ctrl − kp·q − kd·q̇, clamped to the same
  torque limits) evaluated by MuJoCo every step; ctrl = kp·q_ref + kd·q̇_ref + τ_ff gives exactly
  kp (q_ref − q) + kd (q̇_ref − q̇) + τ_ff. The bias feed-forward τ_ff is sampled once per period;
- the arm's computed-torque law τ = M (q̈_r + Kd ė + Kp e) + b − p is split into its diagonal part,
  a servo per joint with gains M_ii·Kp, M_ii·Kd evaluated every step, and the rest (the
  off-diagonal feedback, M q̈_r, the bias and passive forces), sampled once per period with M at
  the period's start;
- the closing command, the preshape's and envelop's guards, the physics checks and the
  disturbance test's measurements read the state once per period (the executor: every step; the
  physics checks and the disturbance's samples every 10 steps there too). Its references within
  a period are the command advanced step by step on that reading
  (:meth:`ClosingCommand.advance`);
- the disturbance force is applied through the rollout's ``xfrc_applied`` control.

So with ``period`` = 1 the laws are the executor's except that MuJoCo integrates the servos'
damping implicitly (``implicitfast``) where the executor's motor torques are explicit; with the
default period of 5 steps (5 ms) a finger's touch, a joint reaching its grip force and the palm's
contact are seen up to 4 ms late. On the robot stage's 10 hand-built plans (5 ball grasps held, 5
cylinder grasps lifted and failing the first disturbance axis) the verdicts agreed with the
executor's in 10 of 10 at a period of 5 steps and in 9 of 10 at 10 steps (the cylinder as planned
was not lifted: a marginal grasp). ``tests/test_robot_rollout.py`` compares the verdicts (lifted,
held) with the executor's on known grasps.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from synergrasp.checks import check_fields
from synergrasp.errors import RobotError, SynergraspError
from synergrasp.hardware import load_hand
from synergrasp.robot.execute import ExecuteSettings, MotionPlan, _accelerations, lift_measures, plan_motion
from synergrasp.robot.hand import FINGERS
from synergrasp.robot.hand_control import ClosingCommand, gains, grip_force
from synergrasp.robot.mjcf import SceneSettings, build_mjcf
from synergrasp.robot.simulation import DISTURBANCE_AXES, Simulation
from synergrasp.synthesis.plan import GraspPlan


#: A rollout's controls per step: the actuators' ctrl (nu), then every body's applied wrench (6·nbody).
CONTROL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL.value | mujoco.mjtState.mjSTATE_XFRC_APPLIED.value)


@dataclass(frozen=True)
class RolloutSettings:
    """How the runs are stepped: ``period`` control steps per rollout call (the controllers' and
    checks' sampling period), on ``threads`` threads (0: the cores, at most 4)."""

    period: int = 5
    threads: int = 0

    def __post_init__(self):
        check_fields(self, RobotError, at_least={"period": 1, "threads": 0})


@dataclass
class RolloutOutcome:
    """One run's verdict: lifted and held as the executor's report defines them (``held``: lifted and
    passed the disturbance test), the physics check's problem, the disturbance test's axes."""

    lifted: bool = False
    held: bool = False
    sim_problem: str | None = None
    per_axis: list = field(default_factory=list)
    rise_m: float = float("nan")
    sim_time_s: float = 0.0
    refused: str = ""        # why the executor refused the plan (nothing was simulated)
    stopped: bool = False    # ended early: another run of its group failed first


def _scene(s: ExecuteSettings) -> SceneSettings:
    return s.scene if abs(s.scene.timestep * s.rate_hz - 1.0) <= 1e-9 else replace(s.scene, timestep=1.0 / s.rate_hz)


class _Run:
    """One plan's execution: its own model copy (the arm's servo gains follow its inertia), the
    bookkeeping simulation that reads each period's end state, and the phases as a generator of
    each period's controls (n, ncontrol)."""

    def __init__(self, plan: GraspPlan, motion: MotionPlan, model, s: ExecuteSettings, period: int):
        import copy

        import mujoco

        self._mj = mujoco
        self.plan, self.motion, self.settings, self.period = plan, motion, s, period
        self.model = copy.copy(model)
        scene = _scene(s)
        self.q_start = motion.reach.q[-1]
        self.sim = Simulation(plan.object, motion.robot_base_world, motion.mount, self.q_start, motion.hand_start,
                              scene, s.arm_control, s.hand, s.limits, model=self.model)
        sim, m = self.sim, self.model
        kp, kd = gains(s.hand)
        m.actuator_biasprm[sim.hand_u, 1] = -kp
        m.actuator_biasprm[sim.hand_u, 2] = -kd
        self.kp_hand, self.kd_hand = kp, kd
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
        self.state = np.empty(mujoco.mj_stateSize(m, self.spec))
        mujoco.mj_getState(m, sim.data, self.state, self.spec)
        self.warmstart = sim.data.qacc.copy()
        self.control_spec = CONTROL_SPEC
        self.ncontrol = mujoco.mj_stateSize(m, CONTROL_SPEC)
        assert self.ncontrol == m.nu + 6 * m.nbody
        self._full_m = np.zeros((m.nv, m.nv))
        self.force = np.zeros(3)          # the disturbance on the object's centre of mass (N, world)
        self.arm_offset = np.zeros(7)
        self.expected_time = float(sim.data.time)
        self.outcome = RolloutOutcome()

    # one period's controls ------------------------------------------------------------------------
    def controls(self, qa, dqa, ddqa, qh, dqh) -> np.ndarray:
        """(n, nu + 6·nbody): the servo targets that realise the executor's laws on arm references
        (n, 7) and hand references (n, 15) from the state now, then the applied body forces."""
        mj, m, sim = self._mj, self.model, self.sim
        d = sim.data
        n = len(qa)
        ac = self.settings.arm_control
        mj.mj_fullM(m, d, self._full_m)
        maa = self._full_m[np.ix_(sim.arm_v, sim.arm_v)]
        diag = np.diag(maa).copy()
        q, dq = d.qpos[sim.arm_q], d.qvel[sim.arm_v]
        e0 = ac.kp * (qa[0] - q) + ac.kd * (dqa[0] - dq)
        bias = d.qfrc_bias
        ff = ddqa @ maa.T + (maa @ e0 - diag * e0) + bias[sim.arm_v] - d.qfrc_passive[sim.arm_v]
        m.actuator_biasprm[sim.arm_u, 1] = -ac.kp * diag
        m.actuator_biasprm[sim.arm_u, 2] = -ac.kd * diag
        out = np.zeros((n, self.ncontrol))
        out[:, sim.arm_u] = ac.kp * diag * qa + ac.kd * diag * dqa + ff
        ff_hand = bias[sim.hand_v].copy()
        ff_hand[sim.pip_in_hand] += bias[sim.dip_v]
        out[:, sim.hand_u] = self.kp_hand * qh + self.kd_hand * dqh + ff_hand
        body = m.nu + 6 * sim.object_body
        out[:, body:body + 3] = self.force
        self.expected_time += n * sim.dt
        self.last = out[-1]
        return out

    def absorb(self, state: np.ndarray) -> None:
        """The state at the end of a period: read into the bookkeeping data with the period's last
        controls (forward dynamics for its contacts and forces), checked."""
        mj, sim = self._mj, self.sim
        d = sim.data
        self.state[:] = state
        mj.mj_setState(self.model, d, self.state, self.spec)
        mj.mj_setState(self.model, d, self.last, self.control_spec)
        d.qacc_warmstart[:] = self.warmstart
        mj.mj_forward(self.model, d)
        self.warmstart = d.qacc.copy()
        if sim.problem is None:
            if d.time < self.expected_time - sim.dt / 2:     # the rollout stopped stepping: a MuJoCo warning
                sim.problem = (f"the simulation diverged (MuJoCo warned and the rollout stopped) by "
                               f"t = {self.expected_time:.3f} s")
            else:
                sim._check_physics()

    # phases -----------------------------------------------------------------------------------------
    def _segment(self, qa, dqa, ddqa, hand, until=None) -> Iterator[np.ndarray]:
        """Follow arm references (N, 7) (offset by the envelop's advance) period by period; the hand
        follows references (qh, dqh) (N, 15) or a closing command. Stops early once ``until()``."""
        dt = self.sim.dt
        for k in range(0, len(qa), self.period):
            sl = slice(k, min(k + self.period, len(qa)))
            if isinstance(hand, ClosingCommand):
                sim = self.sim
                qh, dqh = hand.advance(dt, sl.stop - k, sim.data.qpos[sim.hand_q], *sim.finger_forces())
            else:
                qh, dqh = hand[0][sl], hand[1][sl]
            yield self.controls(qa[sl] + self.arm_offset, dqa[sl], ddqa[sl], qh, dqh)
            if until is not None and until():
                return

    def phases(self) -> Iterator[np.ndarray]:
        s, motion, sim = self.settings, self.motion, self.sim
        rate = s.rate_hz

        def hold(q, n):
            return np.broadcast_to(q, (n, len(q))), np.zeros((n, len(q))), np.zeros((n, len(q)))

        n = int(round(s.settle_s * rate))
        yield from self._segment(*hold(self.q_start, n), hold(motion.hand_start, n)[:2])
        # preshape: a guarded move, a finger that touches stops where it is
        frozen = np.zeros(len(FINGERS), dtype=bool)
        held_q = np.zeros(15)
        pq, pdq = motion.preshape_q, motion.preshape_dq
        arm = hold(self.q_start, len(pq))
        for k in range(0, len(pq), self.period):
            prox, dist, _ = sim.contacts()
            touched = (prox | dist) & ~frozen
            q_now = sim.hand_joints()
            for f in np.flatnonzero(touched):
                held_q[3 * f:3 * f + 3] = q_now[3 * f:3 * f + 3]
            frozen |= touched
            mask = np.repeat(frozen, 3)
            sl = slice(k, min(k + self.period, len(pq)))
            yield self.controls(arm[0][sl], arm[1][sl], arm[2][sl], np.where(mask, held_q, pq[sl]),
                                np.where(mask, 0.0, pdq[sl]))
        approach = motion.approach
        n = len(approach.t)
        yield from self._segment(approach.q, approach.dq, _accelerations(approach), hold(motion.preshape_open, n)[:2])
        q_hold = approach.q[-1]
        mass = float(self.model.body_mass[sim.object_body])
        command = ClosingCommand(motion.preshape_open, motion.closing_preshape,
                                 grip_force(s.hand, mass, _scene(s).friction), s.hand, load_hand())
        yield from self._segment(*hold(q_hold, int(round(s.hand.closing_duration_s * rate))), command)
        if s.envelop_speed_m_s > 0:
            yield from self._envelop(q_hold, command)
        object_closed, hand_closed = sim.object_position(), sim.hand_pose_world()
        lift = motion.lift
        yield from self._segment(lift.q, lift.dq, _accelerations(lift), command)
        object_lifted, hand_lifted = sim.object_position(), sim.hand_pose_world()
        yield from self._segment(*hold(lift.q[-1], int(round(s.hold_s * rate))), command)
        rise, _, drift = lift_measures(object_closed, hand_closed, object_lifted, hand_lifted,
                                       sim.object_position(), sim.hand_pose_world())
        out = self.outcome
        out.rise_m = rise
        out.lifted = (rise >= s.lift_tolerance * s.lift_height_m and drift <= s.hold_tolerance_m
                      and bool(sim.touching_links()) and sim.problem is None)
        if out.lifted:
            yield from self._disturb(lift.q[-1], command, s.disturbance_force_weights * mass * 9.81,
                                     int(round(s.disturbance_s * rate)))
        out.sim_problem = sim.problem
        out.lifted = out.lifted and sim.problem is None
        out.held = bool(out.lifted and len(out.per_axis) == len(DISTURBANCE_AXES) and all(a["passed"] for a in out.per_axis))
        out.sim_time_s = float(sim.data.time)

    def _envelop(self, q_hold: np.ndarray, command: ClosingCommand) -> Iterator[np.ndarray]:
        """:meth:`Simulation.envelop` period by period: the wrist advances towards the object until
        the palm touches it, then holds."""
        s, sim = self.settings, self.sim
        mj, m, d = self._mj, self.model, sim.data
        palm = m.geom("palm_box").id
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        dt, speed = sim.dt, s.envelop_speed_m_s
        total = int(np.ceil(s.envelop_max_m / (speed * dt)))
        if not sim.contacts()[2]:
            for k in range(0, total, self.period):
                n = min(self.period, total - k)
                u = d.xpos[sim.object_body] - d.geom_xpos[palm]
                u[2] = max(u[2], 0.0)
                mj.mj_jacSite(m, d, jp, jr, sim.hand_site)
                jac = np.vstack([jp[:, sim.arm_v], jr[:, sim.arm_v]])
                dq = np.linalg.lstsq(jac, np.concatenate([speed * u / np.linalg.norm(u), np.zeros(3)]), rcond=None)[0]
                steps = np.arange(1, n + 1)[:, None] * dt * dq
                qh, dqh = command.advance(dt, n, d.qpos[sim.hand_q], *sim.finger_forces())
                yield self.controls(q_hold + self.arm_offset + steps, np.broadcast_to(dq, (n, 7)), np.zeros((n, 7)), qh, dqh)
                self.arm_offset = self.arm_offset + n * dt * dq
                if sim.contacts()[2]:
                    break
        n = int(round(s.envelop_settle_s * s.rate_hz))
        yield from self._segment(np.broadcast_to(q_hold, (n, 7)), np.zeros((n, 7)), np.zeros((n, 7)), command)

    def _disturb(self, q_hold: np.ndarray, command: ClosingCommand, force_n: float, steps: int) -> Iterator[np.ndarray]:
        """:meth:`Simulation.disturb`: each axis in turn, sampled at the end of every period."""
        s, sim = self.settings, self.sim
        p0, r0 = sim.object_in_hand()
        for name, axis in DISTURBANCE_AXES.items():
            self.force = force_n * np.asarray(axis)
            moved = turned = 0.0

            def measure() -> bool:
                nonlocal moved, turned
                p, r = sim.object_in_hand()
                moved = max(moved, float(np.linalg.norm(p - p0)))
                turned = max(turned, float(Rotation.from_matrix(r0.T @ r).magnitude()))
                return moved >= s.disturbance_move_m or turned >= s.disturbance_turn_rad

            yield from self._segment(np.broadcast_to(q_hold, (steps, 7)), np.zeros((steps, 7)), np.zeros((steps, 7)),
                                     command, measure)
            passed = bool(moved < s.disturbance_move_m and turned < s.disturbance_turn_rad)
            self.outcome.per_axis.append({"axis": name, "moved_m": moved, "turned_rad": turned, "passed": passed})
            if not passed:
                break
        self.force = np.zeros(3)


def _model(plan: GraspPlan, motion: MotionPlan, s: ExecuteSettings):
    import mujoco

    return mujoco.MjModel.from_xml_string(build_mjcf(plan.object, motion.robot_base_world, motion.mount, _scene(s),
                                                     servo=True))


def rollout_executions(plans: list[GraspPlan], settings: ExecuteSettings | None = None,
                       rollout: RolloutSettings | None = None, groups: list[int] | None = None) -> list[RolloutOutcome]:
    """Execute ``plans`` from the reach's end (``skip_reach``) together, as parallel rollouts; each
    one's verdict. Plans of one object, robot base and mount share one compiled scene. A plan the
    executor refuses gets its reason in ``refused``. ``groups`` (one label per plan): once a run of
    a group fails (refused, or not held), the group's other runs stop (``stopped``)."""
    import mujoco.rollout

    s = replace(settings or ExecuteSettings(), skip_reach=True)
    r = rollout or RolloutSettings()
    threads = r.threads if r.threads > 0 else min(os.cpu_count() or 1, 4)
    groups = list(range(len(plans))) if groups is None else list(groups)
    outcomes: list[RolloutOutcome] = [RolloutOutcome() for _ in plans]
    failed: set = set()
    runs: dict[int, _Run] = {}
    models: dict[str, object] = {}
    for i, plan in enumerate(plans):
        if groups[i] in failed:
            outcomes[i].stopped = True
            continue
        run_s = s if plan.density_kg_m3 is None else replace(s, scene=replace(s.scene, object_density=float(plan.density_kg_m3)))
        try:
            motion = plan_motion(plan, run_s)
            key = repr((plan.object, motion.robot_base_world.tolist(), motion.mount.tolist(), run_s.scene))
            if key not in models:
                models[key] = _model(plan, motion, run_s)
            runs[i] = _Run(plan, motion, models[key], run_s, r.period)
        except SynergraspError as exc:
            outcomes[i].refused = str(exc)
            failed.add(groups[i])
    runs = {i: run for i, run in runs.items() if groups[i] not in failed}
    for i in set(range(len(plans))) - set(runs) - {i for i, o in enumerate(outcomes) if o.refused}:
        outcomes[i].stopped = True
    if not runs:
        return outcomes
    first = next(iter(runs.values()))
    datas = [mujoco.MjData(first.model) for _ in range(max(threads, 1))]
    phases = {i: run.phases() for i, run in runs.items()}
    pending = {i: next(gen) for i, gen in phases.items()}
    with mujoco.rollout.Rollout(nthread=threads if threads > 1 else 0) as pool:
        while pending:
            by_length: dict[int, list[int]] = {}
            for i, ctrl in pending.items():
                by_length.setdefault(len(ctrl), []).append(i)
            for n, ids in by_length.items():
                state, _ = pool.rollout([runs[i].model for i in ids], datas, np.stack([runs[i].state for i in ids]),
                                        np.stack([pending[i] for i in ids]), control_spec=CONTROL_SPEC, nstep=n,
                                        initial_warmstart=np.stack([runs[i].warmstart for i in ids]))
                for j, i in enumerate(ids):
                    runs[i].absorb(state[j, -1])
                    try:
                        pending[i] = next(phases[i])
                    except StopIteration:
                        del pending[i]
                        if not runs[i].outcome.held:
                            failed.add(groups[i])
            for i in [i for i in pending if groups[i] in failed]:
                del pending[i]
                runs[i].outcome.stopped = True
    for i, run in runs.items():
        outcomes[i] = run.outcome
    return outcomes
