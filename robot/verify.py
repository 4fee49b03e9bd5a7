"""Candidate plans checked in simulation before one is chosen: ``synergrasp synthesize --verify``.

The planner's final choice (synthesis/selection.py) predicts from geometry alone whether a closed
grasp will hold. On the MuJoCo executor its palm grasps lift the ball every time, but the
cylinder's are marginal: the hand holds the tall cylinder near its top, the thumb over the lid,
and whether it lifts flips with millimetres of wrist error (seed 1's choice lifted in 5 of 9
executions with the wrist displaced by up to ±3 mm, ±3°; the robot stage's hand-built cylinder
grasp in 9 of 9). A geometric test that separates the two was not found (selection.py says what
was tried); the simulation separates them directly.

Each candidate (:func:`synergrasp.synthesis.planner.candidates`, best choice first) is executed
``runs`` times, once as planned and then with the wrist displaced at random by up to
``position_m`` along each axis and ``angle_rad`` about each (more than the reach's own tracking
error, 0.4 mm / 0.1°, so a chosen grasp is not one that lifts only where it was planned). Each run
is the executor's own (robot/execute.py) from where the reach ends (``skip_reach``: the arm is reset
at the reach's last configuration; preshape, approach, closing, envelop, lift and hold are
simulated as ``synergrasp execute`` simulates them). The first candidate that lifts the object in
every run is chosen; the runs stop at a candidate's first failure, and after ``per_chain``
candidates of one annealed chain the next chain is annealed (up to one chain per candidate). When none of ``max_candidates``
passes, the candidate that lifted in the most runs is kept, with a warning in the plan.

The plan records the check under ``verification``. The physics does the judging: nothing is
welded or written; a plan that verified can still fail on another simulator or on hardware.
"""

from __future__ import annotations

import copy
import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from synergrasp.errors import RobotError, SynergraspError
from synergrasp.robot.execute import ExecuteSettings, execute
from synergrasp.synthesis.objects import Scene
from synergrasp.synthesis.plan import FORMAT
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
    execute: ExecuteSettings = field(default_factory=ExecuteSettings)


def displaced(plan: dict, offset: np.ndarray, rotation: np.ndarray) -> dict:
    """A copy of ``plan`` with its wrist moved by offset (3,) m and its roll, pitch, yaw by rotation (3,) rad."""
    out = copy.deepcopy(plan)
    xyz = np.asarray(plan["wrist_world"]["xyz"], dtype=float) + offset
    rpy = np.asarray(plan["wrist_world"]["rpy"], dtype=float) + rotation
    out["wrist_world"] = {"xyz": xyz.tolist(), "rpy": rpy.tolist()}
    out["wrist_robot_base"] = wrist_in_robot_base(xyz, rpy, plan["settings"]["robot_base_world"])
    return out


def lift_runs(plan: dict, settings: VerifySettings, rng: np.random.Generator) -> list[bool]:
    """Execute ``plan`` up to ``settings.runs`` times (as planned, then displaced); stop at the first
    run that does not lift. A plan the executor refuses counts as not lifted."""
    exe = replace(settings.execute, skip_reach=True)
    out = []
    for k in range(max(1, settings.runs)):
        run = plan if k == 0 else displaced(plan, rng.uniform(-settings.position_m, settings.position_m, 3),
                                            rng.uniform(-settings.angle_rad, settings.angle_rad, 3))
        try:
            lifted = bool(execute({"format": FORMAT, **run}, exe).report["lifted"])
        except SynergraspError:
            lifted = False
        out.append(lifted)
        if not lifted:
            break
    return out


def verified_plan(scene: Scene, synergies: Synergies, planner: PlannerSettings | None = None,
                  settings: VerifySettings | None = None) -> dict:
    """The first candidate plan of ``scene`` that lifts its object in every run (module docstring)."""
    planner = planner or PlannerSettings()
    settings = settings or VerifySettings()
    if settings.runs < 1 or settings.max_candidates < 1 or settings.per_chain < 1:
        raise RobotError("verification needs at least one run and one candidate (per chain)")
    rng = np.random.default_rng(planner.seed)
    # enough chains that every candidate could come from a chain of its own
    planner = replace(planner, restarts=max(planner.restarts, settings.max_candidates - 1))
    t0 = time.perf_counter()
    best, tried, per_chain, annealed = None, 0, {}, 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for plan in candidates(scene, synergies, planner):
            chain = plan["settings"]["selection"]["chain_seed"]
            annealed = plan["settings"]["selection"]["chains"]
            if per_chain.get(chain, 0) >= settings.per_chain and plan["settings"]["selection"]["holds"]:
                continue
            per_chain[chain] = per_chain.get(chain, 0) + 1
            tried += 1
            runs = lift_runs(plan, settings, rng)
            if best is None or sum(runs) > sum(best[1]):
                best = (plan, runs)
            if len(runs) == settings.runs and all(runs) or tried >= settings.max_candidates:
                break
    plan, runs = best
    passed = len(runs) == settings.runs and all(runs)
    plan["verification"] = {"sim": "mujoco", "passed": passed, "lifted_runs": int(sum(runs)), "runs": settings.runs,
                            "candidates_tried": tried, "chains_annealed": annealed, "position_m": settings.position_m,
                            "angle_rad": float(settings.angle_rad), "wall_s": time.perf_counter() - t0}
    if not passed:
        plan["warnings"].append(f"verification: none of {tried} candidate plans lifted the object in all {settings.runs} "
                                f"simulated runs; kept the one that lifted in {sum(runs)}")
    return plan
