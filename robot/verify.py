"""Candidate plans checked in simulation before one is chosen: ``synergrasp synthesize --verify``.

The planner's final choice (synthesis/selection.py) predicts from geometry alone whether a closed
grasp will hold. On the MuJoCo executor its palm grasps lift the ball every time, but the
cylinder's are marginal: the hand holds the tall cylinder near its top, the thumb over the lid,
and whether it lifts flips with millimetres of wrist error (seed 1's choice lifted in 5 of 9
executions with the wrist displaced by up to ±3 mm, ±3°; the robot stage's hand-built cylinder
grasp in 9 of 9). No geometric test tried separates the two (a palm that can balance the squeeze,
the fingers pressing lighter or harder, the wrist capped at mid-height, the wide bounds, a deeper
enclosure over the palm); the simulation separates them directly.

Each candidate (:func:`synergrasp.synthesis.planner.candidates`, best choice first) is executed
``runs`` times, once as planned and then with the wrist displaced at random by up to
``position_m`` along each axis and ``angle_rad`` about each (more than the reach's own tracking
error, 0.4 mm / 0.1°, so a chosen grasp is not one that holds only where it was planned). Each run
is the executor's phases from where the reach ends (``skip_reach``: the arm is reset at the reach's
last configuration; preshape, approach, closing, envelop, lift, hold and the disturbance test),
stepped as parallel MuJoCo rollouts on ``workers`` threads (robot/rollout.py: the executor's
control laws as MuJoCo servos, its controllers sampled every 5 ms): the runs as planned of
``batch`` candidates together, then the displaced runs of those held. The first candidate whose object is held in every run (lifted, then through the
disturbance test) is chosen; a candidate's runs stop at its first run that fails, and after
``per_chain`` candidates of one annealed chain the next chain is annealed (up to one chain per
candidate). When none of ``max_candidates`` passes, the candidate held in the most runs (then
lifted in the most) is kept, with a warning in the plan.

The plan records the check under ``verification``. The physics does the judging: nothing is
welded or written. The check filters marginal grasps; it does not make them robust: with the lift
as the criterion (before the disturbance test was asked for), verified plans executed whole (reach
included) lifted the ball 5 of 5 and the cylinder 18 of 19 (seeds 1–20, the shipped synergies;
one seed found no candidate that passed), the planner's choice alone the cylinder 8 of 20. A plan
that verified can still fail on another simulator or on hardware.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from itertools import islice

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import RobotError
from synergrasp.robot.execute import ExecuteSettings
from synergrasp.robot.mjcf import SIMULATED_KINDS
from synergrasp.robot.rollout import RolloutOutcome, RolloutSettings, rollout_executions
from synergrasp.synthesis.objects import Scene
from synergrasp.synthesis.plan import GraspPlan, Verification
from synergrasp.synthesis.planner import PlannerSettings, candidates, wrist_in_robot_base
from synergrasp.synergies import Synergies


@dataclass(frozen=True)
class VerifySettings:
    runs: int = 4                     # executions per candidate: as planned, then displaced
    position_m: float = 0.003         # wrist displacement per axis, at most (m)
    angle_rad: float = np.radians(3.0)  # and rotation about each axis (rad)
    max_candidates: int = 30          # candidates executed at most
    # candidates executed per annealed chain at most: a chain's kept states lie in one basin, and
    # when its best do not hold the rest seldom do; the next chain is annealed instead
    per_chain: int = 3
    workers: int = 0                  # rollout threads (0: the cores, at most 4)
    batch: int = 2                    # candidates whose runs are rolled out together
    period: int = 5                   # control steps between the controllers' readings (robot/rollout.py)
    execute: ExecuteSettings = field(default_factory=ExecuteSettings)

    def __post_init__(self):
        check_fields(self, RobotError, non_negative=("position_m", "angle_rad"), at_least={"runs": 1, "max_candidates": 1, "per_chain": 1, "workers": 0,
                                                                                     "batch": 1, "period": 1})


def describe(verification: Verification) -> str:
    """One line for a plan's ``verification`` record."""
    v = verification
    held = "" if v.held_runs is None else f"held in {v.held_runs} and "
    return (f"{'passed' if v.passed else 'NOT passed'}: {held}lifted in {v.lifted_runs} of {v.runs} MuJoCo runs "
            f"(wrist displaced ±{v.position_m * 1e3:.0f} mm, ±{np.degrees(v.angle_rad):.0f}°); "
            f"{v.candidates_tried} candidate(s) tried in {v.wall_s:.1f} s")


def _displaced(plan: GraspPlan, offset: np.ndarray, rotation: np.ndarray) -> GraspPlan:
    """``plan`` with its wrist moved by offset (3,) m and its roll, pitch, yaw by rotation (3,) rad."""
    xyz = np.asarray(plan.wrist_world["xyz"], dtype=float) + offset
    rpy = np.asarray(plan.wrist_world["rpy"], dtype=float) + rotation
    return replace(plan, wrist_world={"xyz": xyz.tolist(), "rpy": rpy.tolist()},
                   wrist_robot_base=wrist_in_robot_base(xyz, rpy, plan.settings["robot_base_world"]))


@dataclass
class HoldCheck:
    """The runs of one candidate (each one's verdict; the runs stopped after its first failure are left out)."""

    outcomes: list[RolloutOutcome]
    refused: str = ""     # why the executor refused the plan as planned ("" if it did not)

    @property
    def lifted(self) -> int:
        return sum(o.lifted for o in self.outcomes)

    @property
    def held(self) -> int:
        return sum(o.held for o in self.outcomes)


def _run_plans(plan: GraspPlan, settings: VerifySettings, seed: list[int]) -> list[GraspPlan]:
    """The candidate's ``runs`` executions: as planned, then displaced by draws of its own generator."""
    rng = np.random.default_rng(seed)
    return [plan] + [_displaced(plan, rng.uniform(-settings.position_m, settings.position_m, 3),
                                rng.uniform(-settings.angle_rad, settings.angle_rad, 3))
                     for _ in range(max(1, settings.runs) - 1)]


def _hold_checks(plans: list[GraspPlan], settings: VerifySettings, seeds: list[list[int]], workers: int) -> list[HoldCheck]:
    """The runs of ``plans`` in two rounds of parallel rollouts: each one's run as planned, all
    together; then the displaced runs of those that held, together, a candidate's stopping at its
    first failure. Most candidates that fail fail as planned, so they cost one run, not ``runs``."""
    runs = [_run_plans(p, settings, seed) for p, seed in zip(plans, seeds)]
    how = RolloutSettings(period=settings.period, threads=workers)
    first = rollout_executions([r[0] for r in runs], settings.execute, how)
    again = [k for k, o in enumerate(first) if o.held and len(runs[k]) > 1]
    group = [k for k in again for _ in runs[k][1:]]
    rest = rollout_executions([r for k in again for r in runs[k][1:]], settings.execute, how, groups=group) if again else []
    return [HoldCheck([first[k]] + [o for o, g in zip(rest, group) if g == k and not o.stopped], first[k].refused)
            for k in range(len(plans))]


def _to_try(scene: Scene, synergies: Synergies, planner: PlannerSettings, settings: VerifySettings) -> Iterator[GraspPlan]:
    """The candidates to execute, in order: at most ``per_chain`` of each chain, ``max_candidates`` in all."""
    per_chain: dict[int, int] = {}
    for plan in islice((p for p in candidates(scene, synergies, planner)
                        if not p.selection["holds"]
                        or per_chain.get(p.selection["chain_seed"], 0) < settings.per_chain), settings.max_candidates):
        chain = plan.selection["chain_seed"]
        per_chain[chain] = per_chain.get(chain, 0) + 1
        yield plan


def verified_plan(scene: Scene, synergies: Synergies, planner: PlannerSettings | None = None,
                  settings: VerifySettings | None = None) -> GraspPlan:
    """The first candidate plan of ``scene`` that holds its object in every run (module docstring).

    Each candidate draws its displacements from its own generator (the planner's seed and the
    candidate's place in the order) and each run is rolled out alone in its own data, so the plan
    chosen depends neither on ``workers`` nor on ``batch``.
    """
    planner = planner or PlannerSettings()
    settings = settings or VerifySettings()
    if scene.target.kind not in SIMULATED_KINDS:
        raise RobotError(f"--verify: the simulation has no model of a {scene.target.kind} object "
                         f"({', '.join(SIMULATED_KINDS)} only)")
    # enough chains that every candidate could come from a chain of its own
    planner = replace(planner, restarts=max(planner.restarts, settings.max_candidates - 1))
    workers = settings.workers if settings.workers > 0 else min(os.cpu_count() or 1, 4)
    t0 = time.perf_counter()
    results: list[tuple[GraspPlan, HoldCheck]] = []

    def passed(check: HoldCheck) -> bool:
        return check.held == settings.runs

    todo = enumerate(_to_try(scene, synergies, planner, settings))
    while True:
        batch = list(islice(todo, settings.batch))
        if not batch:
            break
        checks = _hold_checks([p for _, p in batch], settings, [[planner.seed, i] for i, _ in batch], workers)
        results += [(p, c) for (_, p), c in zip(batch, checks)]
        if any(passed(c) for c in checks):
            results = results[:next(k for k, (_, c) in enumerate(results) if passed(c)) + 1]
            break
    if all(check.refused for _, check in results):
        raise RobotError(f"--verify: the robot refused all {len(results)} candidate plans; the last: {results[-1][1].refused}")
    # the first of the most held, then the most lifted (the passing one)
    plan, check = max(results, key=lambda r: (r[1].held, r[1].lifted))
    verification = Verification(
        sim="mujoco", passed=passed(check), lifted_runs=check.lifted, held_runs=check.held, runs=settings.runs,
        candidates_tried=len(results), chains_annealed=max(p.selection["chains"] for p, _ in results),
        position_m=settings.position_m, angle_rad=float(settings.angle_rad), workers=workers,
        wall_s=time.perf_counter() - t0,
        tried=tuple({"chain_seed": p.selection["chain_seed"], "rank": p.selection["rank"],
                     "kind": p.selection["kind"], "quality": p.quality, "lifted_runs": c.lifted, "held_runs": c.held,
                     **({"refused": c.refused} if c.refused else {})}
                    for p, c in results),
    )
    notes = plan.warnings
    if not passed(check):
        notes += (f"verification: none of {len(results)} candidate plans held the object in all "
                  f"{settings.runs} simulated runs (lifted, then the disturbance test); kept the one held in "
                  f"{check.held} (lifted in {check.lifted})",)
    return replace(plan, verification=verification, warnings=notes)
