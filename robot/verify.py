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
error, 0.4 mm / 0.1°, so a chosen grasp is not one that lifts only where it was planned). Each run
is the executor's own (robot/execute.py) from where the reach ends (``skip_reach``: the arm is reset
at the reach's last configuration; preshape, approach, closing, envelop, lift and hold are
simulated as ``synergrasp execute`` simulates them). The first candidate that lifts the object in
every run is chosen; the runs stop at a candidate's first failure, and after ``per_chain``
candidates of one annealed chain the next chain is annealed (up to one chain per candidate). When
none of ``max_candidates`` passes, the candidate that lifted in the most runs is kept, with a
warning in the plan.

The plan records the check under ``verification``. The physics does the judging: nothing is
welded or written. The check filters marginal grasps; it does not make them robust: executed
whole (reach included), verified plans lifted the ball 5 of 5 and the cylinder 18 of 19 (seeds
1–20, the shipped synergies; one seed found no candidate that passed), the planner's choice alone
the cylinder 8 of 20. A plan that verified can still fail on another simulator or on hardware.
"""

from __future__ import annotations

import multiprocessing
import os
import time
import warnings
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from itertools import islice

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import RobotError, SynergraspError
from synergrasp.robot.execute import ExecuteSettings, execute
from synergrasp.robot.mjcf import SIMULATED_KINDS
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
    # when its best do not lift the rest seldom do; the next chain is annealed instead
    per_chain: int = 3
    workers: int = 0                  # processes executing candidates at once (0: the cores, at most 4)
    execute: ExecuteSettings = field(default_factory=ExecuteSettings)

    def __post_init__(self):
        check_fields(self, RobotError, non_negative=("position_m", "angle_rad"), at_least={"runs": 1, "max_candidates": 1, "per_chain": 1, "workers": 0})


def describe(verification: Verification) -> str:
    """One line for a plan's ``verification`` record."""
    v = verification
    return (f"{'lifted' if v.passed else 'NOT lifted'} in {v.lifted_runs} of {v.runs} MuJoCo runs (wrist displaced "
            f"±{v.position_m * 1e3:.0f} mm, ±{np.degrees(v.angle_rad):.0f}°); {v.candidates_tried} candidate(s) "
            f"tried in {v.wall_s:.1f} s")


def displaced(plan: GraspPlan, offset: np.ndarray, rotation: np.ndarray) -> GraspPlan:
    """``plan`` with its wrist moved by offset (3,) m and its roll, pitch, yaw by rotation (3,) rad."""
    xyz = np.asarray(plan.wrist_world["xyz"], dtype=float) + offset
    rpy = np.asarray(plan.wrist_world["rpy"], dtype=float) + rotation
    return replace(plan, wrist_world={"xyz": xyz.tolist(), "rpy": rpy.tolist()},
                   wrist_robot_base=wrist_in_robot_base(xyz, rpy, plan.settings["robot_base_world"]))


@dataclass
class LiftCheck:
    """The runs of one candidate: each run's outcome up to the first that did not lift."""

    runs: list[bool]
    refused: str = ""     # why the executor refused the plan as planned ("" if it did not)

    @property
    def lifted(self) -> int:
        return int(sum(self.runs))


def lift_runs(plan: GraspPlan, settings: VerifySettings, rng: np.random.Generator) -> LiftCheck:
    """Execute ``plan`` up to ``settings.runs`` times (as planned, then displaced); stop at the first
    run that does not lift. A run the executor refuses counts as not lifted."""
    exe = replace(settings.execute, skip_reach=True)
    check = LiftCheck([])
    for k in range(max(1, settings.runs)):
        run = plan if k == 0 else displaced(plan, rng.uniform(-settings.position_m, settings.position_m, 3),
                                            rng.uniform(-settings.angle_rad, settings.angle_rad, 3))
        try:
            lifted = execute(run, exe).lifted
        except SynergraspError as exc:
            lifted = False
            if k == 0:
                check.refused = str(exc)
        check.runs.append(lifted)
        if not lifted:
            break
    return check


def _to_try(scene: Scene, synergies: Synergies, planner: PlannerSettings, settings: VerifySettings) -> Iterator[GraspPlan]:
    """The candidates to execute, in order: at most ``per_chain`` of each chain, ``max_candidates`` in all."""
    per_chain: dict[int, int] = {}
    for plan in islice((p for p in candidates(scene, synergies, planner)
                        if not p.selection["holds"]
                        or per_chain.get(p.selection["chain_seed"], 0) < settings.per_chain), settings.max_candidates):
        chain = plan.selection["chain_seed"]
        per_chain[chain] = per_chain.get(chain, 0) + 1
        yield plan


def _job(plan: GraspPlan, settings: VerifySettings, seed: list[int]) -> LiftCheck:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return lift_runs(plan, settings, np.random.default_rng(seed))


def verified_plan(scene: Scene, synergies: Synergies, planner: PlannerSettings | None = None,
                  settings: VerifySettings | None = None) -> GraspPlan:
    """The first candidate plan of ``scene`` that lifts its object in every run (module docstring).

    Candidates are executed ``workers`` at a time in forked processes, ahead of the one whose
    result is awaited; each draws its displacements from its own generator (the planner's seed and
    the candidate's place in the order), so the plan chosen does not depend on ``workers``.
    """
    planner = planner or PlannerSettings()
    settings = settings or VerifySettings()
    if scene.target.kind not in SIMULATED_KINDS:
        raise RobotError(f"--verify: the simulation has no model of a {scene.target.kind} object "
                         f"({', '.join(SIMULATED_KINDS)} only)")
    # enough chains that every candidate could come from a chain of its own
    planner = replace(planner, restarts=max(planner.restarts, settings.max_candidates - 1))
    workers = settings.workers if settings.workers > 0 else min(os.cpu_count() or 1, 4)
    if "fork" not in multiprocessing.get_all_start_methods():
        workers = 1        # the workers inherit the compiled kernels by forking
    t0 = time.perf_counter()
    results: list[tuple[GraspPlan, LiftCheck]] = []

    def passed(check: LiftCheck) -> bool:
        return check.lifted == settings.runs

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        todo = enumerate(_to_try(scene, synergies, planner, settings))
        if workers == 1:
            for i, plan in todo:
                results.append((plan, _job(plan, settings, [planner.seed, i])))
                if passed(results[-1][1]):
                    break
        else:
            with multiprocessing.get_context("fork").Pool(workers) as pool:   # leaving it ends the jobs still running
                pending: deque = deque()

                def submit() -> None:
                    for i, plan in islice(todo, 1):
                        pending.append((plan, pool.apply_async(_job, (plan, settings, [planner.seed, i]))))

                for _ in range(workers):
                    submit()
                while pending:
                    plan, job = pending.popleft()
                    results.append((plan, job.get()))
                    if passed(results[-1][1]):
                        break
                    submit()
    if all(check.refused for _, check in results):
        raise RobotError(f"--verify: the robot refused all {len(results)} candidate plans; the last: {results[-1][1].refused}")
    plan, check = max(results, key=lambda r: r[1].lifted)      # the first of the most lifted (the passing one)
    verification = Verification(
        sim="mujoco", passed=passed(check), lifted_runs=check.lifted, runs=settings.runs,
        candidates_tried=len(results), chains_annealed=max(p.selection["chains"] for p, _ in results),
        position_m=settings.position_m, angle_rad=float(settings.angle_rad), workers=workers,
        wall_s=time.perf_counter() - t0,
        tried=tuple({"chain_seed": p.selection["chain_seed"], "rank": p.selection["rank"],
                     "kind": p.selection["kind"], "quality": p.quality, "lifted_runs": c.lifted,
                     **({"refused": c.refused} if c.refused else {})}
                    for p, c in results),
    )
    notes = plan.warnings
    if not passed(check):
        notes += (f"verification: none of {len(results)} candidate plans lifted the object in all "
                  f"{settings.runs} simulated runs; kept the one that lifted in {check.lifted}",)
    return replace(plan, verification=verification, warnings=notes)
