"""The seed paper's experiments, reproduced in simulation: its five synthesis cases, the wrist against
the fixed wrist, and the counterparts of its robot validation (Figs. 7, 9, 10); each claim checked.

Every case runs over several seeds (``ExperimentSettings.seeds``) and both validation objects, so
that each verdict rests on medians, not on one run. Each case is one function returning plain dicts
(JSON-ready); :func:`claims` turns them into verdicts by the numeric criteria stated with each
claim; :func:`write_report` writes ``report.md``, ``results.json`` and the plots. Everything but
the timings (keys ending in ``_ms`` or ``_s``) is deterministic for a seed.

Choices where the seed is silent (stated in the report too):

- Case 1 passes the hand–object distance to the planner as ``PlannerSettings.distance_m``;
- the fixed wrist of the wrist-against-fixed-wrist comparison is the free-wrist result (same
  object, same number of iterations) nearest the mean of all free-wrist results (position
  distance + 5 cm per radian of rotation): a typical pose beside the object that a user would
  choose from experience, and one where some hand posture is known to be collision-free (the
  mean pose itself often collides);
- the closing distance is the Euclidean norm of (closed − preshape) over the hand's 15 joints (rad);
- the robot trials place the object at a random point of a 5 cm × 10 cm patch of the table the
  arm reaches (x −0.05…0 m, y −0.05…+0.05 m from the catalogue placement) and plan with the
  trial's seed; a plan the robot refuses (unreachable, a joint limit) is reported as such.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from synergrasp.atomic import atomic_path, write_json
from synergrasp.errors import SynergraspError, SynthesisError
from synergrasp.rotations import mean_rpy

FORMAT = "synergrasp.experiments/1"
#: Table II's start wrist orientations (deg, roll pitch yaw as given by the seed).
START_ORIENTATIONS = (("Santello database", (8.87, 30.0, 0.0)), ("motion analysis", (-0.48, -45.0, 0.0)))
FINGERS = ("thumb", "index", "middle", "ring", "little")


@dataclass(frozen=True)
class ExperimentSettings:
    """What the paper run does. Lengths in m, durations in s. Defaults: the full run."""

    seed: int = 0
    seeds: int = 10                                  # runs per configuration (seed, seed+1, ...)
    objects: tuple[str, ...] = ("ball", "cylinder")
    iterations: int = 1000                           # annealing iterations outside Case 5
    distances_m: tuple[float, ...] = (0.03, 0.05, 0.08)
    temperatures: tuple[str, ...] = ("eq5", "100", "vector")
    iteration_grid: tuple[int, ...] = (100, 200, 500, 1000, 2000, 5000, 10000)
    early_fraction: float = 0.2                      # "the minimum comes early": by this fraction of N ...
    early_tolerance: float = 0.01                    # ... the best Q is within this of the final
    trials: int = 3                                  # robot trials per object (Figs. 7, 9, 10)
    placement_dx_m: tuple[float, float] = (-0.05, 0.0)    # offsets from the catalogue placement
    placement_dy_m: tuple[float, float] = (-0.05, 0.05)
    reach_duration_s: float = 20.0
    quick: bool = False

    @classmethod
    def full(cls, seed: int = 0) -> "ExperimentSettings":
        return cls(seed=seed)

    @classmethod
    def reduced(cls, seed: int = 0) -> "ExperimentSettings":
        """The ``--quick`` setting: fewer seeds, a coarser iteration grid, two short robot trials."""
        return cls(seed=seed, seeds=3, iteration_grid=(100, 300, 1000, 3000, 10000), trials=2,
                   reach_duration_s=3.0, quick=True)

    def run_seeds(self) -> list[int]:
        return [self.seed + i for i in range(self.seeds)]


# --- one planner run, summarised --------------------------------------------------------------------


def _stats(values) -> dict:
    """Median, quartiles, mean, SD (population) and count of finite values."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"n": 0, "median": None, "q1": None, "q3": None, "mean": None, "sd": None}
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"n": int(v.size), "median": float(med), "q1": float(q1), "q3": float(q3),
            "mean": float(v.mean()), "sd": float(v.std())}


def closing_distance(preshape: dict, closed: dict) -> float:
    """‖closed − preshape‖ over the hand's joints (name → rad): how far the fingers travel to close."""
    pre = np.array([preshape[k] for k in preshape])
    post = np.array([closed[k] for k in preshape])
    return float(np.linalg.norm(post - pre))


def trace_iterations(trace, tolerance: float) -> tuple[int, int]:
    """(first iteration reaching the final best Q, first iteration within ``tolerance`` of it), 1-based."""
    trace = np.asarray(trace, dtype=float)
    final = trace[-1]
    first_min = int(np.flatnonzero(trace <= final)[0]) + 1
    first_near = int(np.flatnonzero(trace <= final + tolerance * abs(final))[0]) + 1
    return first_min, first_near


def summarise(plan: dict, tolerance: float = 0.01) -> dict:
    """The figures of one plan that the cases compare (angles in degrees, as a person reads them)."""
    first_min, first_near = trace_iterations(plan.trace, tolerance)
    t = plan.timings
    return {
        "seed": plan.seed,
        "quality": float(plan.quality),
        "grasp_type": plan.grasp_type,
        "contacts": len(plan.closed_contacts),
        "epsilon": float(plan.epsilon),
        "collision_free": bool(plan.collision_free),
        "wrist_xyz": [float(v) for v in plan.wrist_world["xyz"]],
        "wrist_rpy_deg": [math.degrees(v) for v in plan.wrist_world["rpy"]],
        "closing_distance_rad": closing_distance(plan.preshape, plan.closed),
        "iterations": len(plan.trace),
        "min_iteration": first_min,
        "near_iteration": first_near,
        "warnings": list(plan.warnings or ()),
        "plan_ms": t["anneal_ms"] + t["closing_ms"],
        "plan_cpu_ms": t["anneal_cpu_ms"] + t["closing_cpu_ms"],
    }


class Runner:
    """Plans with the shipped (or given) synergies; one place that knows how the planner is called."""

    def __init__(self, synergies=None):
        from synergrasp.synthesis.planner import PlannerSettings, load_synergies, plan

        self.synergies = synergies if synergies is not None else load_synergies()
        self._plan = plan
        self._settings = PlannerSettings
        self.fields = {f.name for f in fields(PlannerSettings)}

    def plan(self, scene, **settings) -> dict:
        """One plan; a single annealing chain like the paper's (no restarts) unless asked."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # the plan carries its warnings; the report shows them
            return self._plan(scene, self.synergies, self._settings(**{"restarts": 0, **settings}))

    def runs(self, name: str, seeds: list[int], tolerance: float, **settings) -> list[dict]:
        """One summary per seed; a run the planner refuses is ``{"seed", "error"}``."""
        from synergrasp.synthesis.objects import catalogue_scene

        scene = catalogue_scene(name)
        out = []
        for seed in seeds:
            try:
                out.append(summarise(self.plan(scene, seed=seed, **settings), tolerance))
            except SynthesisError as exc:
                out.append({"seed": seed, "error": str(exc)})
        return out

    def warm_up(self) -> None:
        """Load the compiled kernels once so the first timed run is not charged for it."""
        from synergrasp.synthesis.objects import catalogue_scene

        self.plan(catalogue_scene("ball"), iterations=20, seed=0)


def _group(all_runs: list[dict]) -> dict:
    """Statistics over the runs that succeeded; ``failed`` counts the others."""
    runs = [r for r in all_runs if "error" not in r]
    types = [r["grasp_type"] for r in runs]
    modal = max(sorted(set(types)), key=types.count) if types else None
    return {
        "quality": _stats([r["quality"] for r in runs]),
        "plan_ms": _stats([r["plan_ms"] for r in runs]),
        "plan_cpu_ms": _stats([r["plan_cpu_ms"] for r in runs]),
        "closing_distance_rad": _stats([r["closing_distance_rad"] for r in runs]),
        "grasp_types": {t: types.count(t) for t in sorted(set(types))},
        "modal_grasp_type": modal,
        "modal_fraction": types.count(modal) / len(types) if types else None,
        "mean_wrist_rpy_deg": (np.degrees(mean_rpy(np.radians([r["wrist_rpy_deg"] for r in runs]))).tolist()
                               if runs else None),
        "failed": len(all_runs) - len(runs),
        "runs": all_runs,
    }


# --- the cases ----------------------------------------------------------------------------------------


def case1_distance(s: ExperimentSettings, runner: Runner) -> dict:
    """Case 1: the hand–object distance along the reaching direction (3, 5, 8 cm); the best by median Q."""
    if "distance_m" not in runner.fields:
        return {"runnable": False,
                "reason": "PlannerSettings has no distance_m field (the hand-object distance of Case 1) in this build"}
    from synergrasp.synthesis.objects import catalogue_scene
    from synergrasp.synthesis.planner import PlannerSettings, build_problem

    out = {"runnable": True, "objects": {}}
    for name in s.objects:
        groups = {}
        for d in s.distances_m:
            group = _group(runner.runs(name, s.run_seeds(), s.early_tolerance, iterations=s.iterations, distance_m=d))
            b = build_problem(catalogue_scene(name), runner.synergies, PlannerSettings(distance_m=d))[0].bounds
            group["wrist_x_bounds_m"] = [float(b.lower[2]), float(b.upper[2])]
            groups[f"{d:.2f}"] = group
        medians = {k: g["quality"]["median"] for k, g in groups.items()}
        best = min(medians, key=lambda k: math.inf if medians[k] is None else medians[k])
        out["objects"][name] = {"distances": groups, "best_distance_m": float(best)}
    return out


def case2_bounds(s: ExperimentSettings, runner: Runner) -> dict:
    """Case 2: the wide orientation bounds against Table I's; each with the angle bounds it used (deg)."""
    from synergrasp.synthesis.objects import catalogue_scene
    from synergrasp.synthesis.planner import PlannerSettings, build_problem

    out = {"objects": {}}
    for name in s.objects:
        per = {}
        for mode in ("reconstructed", "wide"):
            group = _group(runner.runs(name, s.run_seeds(), s.early_tolerance, iterations=s.iterations, bounds=mode))
            b = build_problem(catalogue_scene(name), runner.synergies, PlannerSettings(bounds=mode))[0].bounds
            group["angle_bounds_deg"] = np.degrees(np.stack([b.lower[5:8], b.upper[5:8]], axis=1)).tolist()
            per[mode] = group
        out["objects"][name] = per
    return out


def case3_temperature(s: ExperimentSettings, runner: Runner) -> dict:
    """Case 3: the start temperature from eq. 5, fixed at 100, and per-variable (vector)."""
    return {"objects": {name: {t: _group(runner.runs(name, s.run_seeds(), s.early_tolerance,
                                                     iterations=s.iterations, temperature=t))
                               for t in s.temperatures} for name in s.objects}}


def case4_start_orientation(s: ExperimentSettings, runner: Runner) -> dict:
    """Case 4: Table II's start wrist orientations; the resulting grasp type and final orientation.

    A start outside the active bounds is clipped into them by the planner, with a warning that the
    plan carries (and this case reports). ``start_collision_free`` says whether the chain actually
    started at the given orientation (a colliding start keeps it and redraws amplitudes and position).
    """
    from synergrasp.synthesis.objects import catalogue_scene
    from synergrasp.synthesis.planner import PlannerSettings, build_problem

    out = {"starts": {label: list(deg) for label, deg in START_ORIENTATIONS}, "objects": {}}
    for name in s.objects:
        scene = catalogue_scene(name)
        per = {}
        for label, deg in START_ORIENTATIONS:
            rpy = tuple(math.radians(v) for v in deg)
            problem, notes = build_problem(scene, runner.synergies, PlannerSettings(wrist_rpy_start=rpy))
            group = _group(runner.runs(name, s.run_seeds(), s.early_tolerance, iterations=s.iterations,
                                       wrist_rpy_start=rpy))
            group["start_used_deg"] = np.degrees(problem.x0[5:8]).tolist()
            group["clip_warnings"] = notes
            group["start_collision_free"] = bool(np.isfinite(problem.costs(problem.x0)[0]))
            per[label] = group
        out["objects"][name] = per
    return out


def _median_trace(traces: list[np.ndarray], points: int = 200) -> dict:
    """The median best-so-far Q over seeds at ~``points`` log-spaced iterations (for the plot)."""
    stack = np.stack(traces)
    n = stack.shape[1]
    idx = np.unique(np.geomspace(1, n, points).astype(int)) - 1
    return {"iteration": (idx + 1).tolist(), "median_q": np.median(stack[:, idx], axis=0).tolist()}


def case5_iterations(s: ExperimentSettings, runner: Runner) -> dict:
    """Case 5: iterations from 100 to 10,000: best Q and time, and where the minimum is reached."""
    from synergrasp.synthesis.objects import catalogue_scene

    out = {"grid": list(s.iteration_grid), "objects": {}}
    for name in s.objects:
        scene = catalogue_scene(name)
        per, traces = {}, []
        for n in s.iteration_grid:
            plans = [runner.plan(scene, iterations=n, seed=seed) for seed in s.run_seeds()]
            runs = [summarise(p, s.early_tolerance) for p in plans]
            group = _group(runs)
            group["min_fraction"] = _stats([r["min_iteration"] / n for r in runs])
            group["near_fraction"] = _stats([r["near_iteration"] / n for r in runs])
            per[str(n)] = group
            if n == max(s.iteration_grid):
                traces = [np.asarray(p.trace) for p in plans]
        out["objects"][name] = {"iterations": per, "longest_trace": _median_trace(traces)}
    return out


def typical_pose(runs: list[dict], metre_per_rad: float = 0.05) -> tuple[float, ...]:
    """(x, y, z, roll, pitch, yaw) m / rad of the run whose wrist is nearest the runs' mean pose
    (proper rotation mean), by position distance + ``metre_per_rad`` × rotation angle."""
    from scipy.spatial.transform import Rotation

    xyz = np.array([r["wrist_xyz"] for r in runs])
    rot = Rotation.from_euler("xyz", np.radians([r["wrist_rpy_deg"] for r in runs]))
    cost = np.linalg.norm(xyz - xyz.mean(0), axis=1) + metre_per_rad * (rot.mean().inv() * rot).magnitude()
    best = runs[int(np.argmin(cost))]
    return tuple(best["wrist_xyz"]) + tuple(math.radians(v) for v in best["wrist_rpy_deg"])


def wrist_vs_fixed(s: ExperimentSettings, runner: Runner) -> dict:
    """The seed's free wrist against the fixed wrist (Ciocarlie & Allen): planning time and closing distance."""
    out = {"objects": {}}
    for name in s.objects:
        free = runner.runs(name, s.run_seeds(), s.early_tolerance, iterations=s.iterations)
        pose = typical_pose([r for r in free if "error" not in r])
        fixed = runner.runs(name, s.run_seeds(), s.early_tolerance, iterations=s.iterations, fixed_wrist=pose)
        out["objects"][name] = {
            "free": _group(free), "fixed": _group(fixed),
            "fixed_pose": {"xyz": list(pose[:3]), "rpy_deg": [math.degrees(v) for v in pose[3:]],
                           "chosen_as": "the free-wrist result nearest the free-wrist mean pose"},
        }
    return out


def _placement(s: ExperimentSettings, name: str, trial: int) -> np.ndarray:
    from synergrasp.synthesis.objects import CATALOGUE, catalogue_scene

    rng = np.random.default_rng([s.seed, list(CATALOGUE).index(name), trial])
    centre = catalogue_scene(name).target.centre
    return centre + np.array([rng.uniform(*s.placement_dx_m), rng.uniform(*s.placement_dy_m), 0.0])


def _joint_stats(trials: list[dict], key: str) -> dict:
    names = list(trials[0][key]) if trials else []
    return {n: _stats([t[key][n] for t in trials]) for n in names}


def robot_validation(s: ExperimentSettings, runner: Runner) -> dict:
    """Figs. 7, 9, 10: plan and execute ``trials`` grasps of each object in MuJoCo.

    Per trial: the wrist position and orientation errors at the end of the reach, the preshape
    joint errors and the closing torques (each the report's window mean), whether it lifted.
    Across trials: mean and SD (and median) of each.
    """
    from synergrasp.robot.execute import ExecuteSettings, execute
    from synergrasp.synthesis.objects import catalogue_scene

    ex = ExecuteSettings(reach_duration_s=s.reach_duration_s)
    out = {"reach_duration_s": s.reach_duration_s, "objects": {}}
    for name in s.objects:
        trials = []
        for k in range(s.trials):
            centre = _placement(s, name, k)
            row = {"trial": k, "seed": s.seed + k, "centre": centre.tolist(), "quality": None, "grasp_type": None}
            try:
                plan = runner.plan(catalogue_scene(name, at=centre), iterations=s.iterations, seed=s.seed + k)
                row |= {"quality": float(plan.quality), "grasp_type": plan.grasp_type}
                report = execute(plan, ex, sim="mujoco")
            except SynergraspError as exc:   # the planner or the robot refused (unreachable, a limit, ...)
                trials.append(row | {"refused": str(exc)})
                continue
            trials.append(row | {
                "wrist_position_error_m": float(report.wrist_position_error_m),
                "wrist_orientation_error_rad": float(report.wrist_orientation_error_rad),
                "preshape_error_rad": {j: float(v["mean"]) for j, v in report.preshape_joint_error_rad.items()},
                "torque_nm": {j: float(v["mean"]) for j, v in report.torques_nm.items()},
                "lifted": bool(report.lifted),
                "simulate_s": float(report.timings.get("simulate_s", float("nan"))),
            })
        done = [t for t in trials if "refused" not in t]
        out["objects"][name] = {
            "trials": trials,
            "executed": len(done),
            "lifted": sum(t["lifted"] for t in done),
            "wrist_position_error_m": _stats([t["wrist_position_error_m"] for t in done]),
            "wrist_orientation_error_rad": _stats([t["wrist_orientation_error_rad"] for t in done]),
            "preshape_error_rad": _joint_stats(done, "preshape_error_rad"),
            "torque_nm": _joint_stats(done, "torque_nm"),
            "finger_torque_nm": {f: _stats([sum(abs(v) for j, v in t["torque_nm"].items() if j.startswith(f + "_"))
                                            for t in done]) for f in FINGERS},
        }
    return out


#: The cases in report order: (key, title, function).
CASES: tuple[tuple[str, str, Callable], ...] = (
    ("case1_distance", "Case 1: hand–object distance", case1_distance),
    ("case2_bounds", "Case 2: wide orientation bounds", case2_bounds),
    ("case3_temperature", "Case 3: start temperature", case3_temperature),
    ("case4_start_orientation", "Case 4: start wrist orientation", case4_start_orientation),
    ("case5_iterations", "Case 5: iterations", case5_iterations),
    ("wrist_vs_fixed", "Wrist against fixed wrist", wrist_vs_fixed),
    ("robot_validation", "Robot validation (Figs. 7, 9, 10)", robot_validation),
)


# --- the claims -----------------------------------------------------------------------------------


def _claim(cid: str, claim: str, criterion: str, figure: str, per_object: dict, verdicts: list[bool | None]) -> dict:
    known = [v for v in verdicts if v is not None]
    reproduced = None if not known or len(known) < len(verdicts) else all(known)
    return {"id": cid, "claim": claim, "criterion": criterion, "figure": figure, "measured": per_object,
            "reproduced": reproduced}


def _round(x, digits: int = 4):
    return None if x is None else round(x, digits)


def claims(results: dict, s: ExperimentSettings) -> list[dict]:
    """Each seed claim with its numeric criterion and verdict (True, False, or None: not testable)."""
    from scipy.stats import spearmanr

    cases = results["cases"]
    out = []

    c1 = cases.get("case1_distance", {})
    if c1.get("runnable"):
        m = {n: o["best_distance_m"] for n, o in c1["objects"].items()}
        v = [abs(d - 0.05) < 1e-9 for d in m.values()]
    else:
        m, v = {"not runnable": c1.get("reason", "case not run")}, [None]
    out.append(_claim("distance_5cm", "5 cm is the best hand–object distance (Case 1)",
                      "for every object the distance with the lowest median Q is 0.05 m",
                      "plots/case1_distance.png" if c1.get("runnable") else None, m, v))

    c3 = cases["case3_temperature"]["objects"]
    m, v = {}, []
    for name, g in c3.items():
        med = {t: g[t]["quality"]["median"] for t in g}
        m[name] = {f"median Q ({t})": _round(q) for t, q in med.items()}
        v.append(None if None in med.values() else med["eq5"] <= min(med.values()))
    out.append(_claim("eq5_best", "eq. 5 is the best start temperature (Case 3)",
                      "for every object the median final Q with eq. 5 is the lowest of eq5 / 100 / vector",
                      "plots/case3_temperature.png", m, v))

    c4 = cases["case4_start_orientation"]["objects"]
    m, v = {}, []
    for name, g in c4.items():
        modal = {lab: (g[lab]["modal_grasp_type"], g[lab]["modal_fraction"]) for lab in g}
        m[name] = {lab: f"{t} ({f or 0:.0%} of seeds)" for lab, (t, f) in modal.items()}
        types = [t for t, _ in modal.values()]
        v.append(None if None in types else len(set(types)) == len(types) and all(f > 0.5 for _, f in modal.values()))
    out.append(_claim("start_decides_type", "the start orientation decides the grasp type (Case 4)",
                      "for every object the most frequent grasp type differs between the two start orientations, "
                      "and each start gives its type in more than half of the seeds",
                      "plots/case4_start_orientation.png", m, v))

    c5 = cases["case5_iterations"]["objects"]
    grid = cases["case5_iterations"]["grid"]
    m, v = {}, []
    for name, g in c5.items():
        med = [g["iterations"][str(n)]["quality"]["median"] for n in grid]
        if None in med or len(grid) < 3:
            m[name] = {"median Q": dict(zip(map(str, grid), med))}
            v.append(None)
            continue
        rho = float(spearmanr(grid, med).statistic)
        m[name] = {"median Q": {str(n): _round(q) for n, q in zip(grid, med)}, "spearman_rho": _round(rho, 3)}
        v.append(bool(rho <= -0.8 and med[-1] < med[0]))
    out.append(_claim("more_iterations_lower_q", "more iterations give a lower Q (Case 5)",
                      f"for every object the median Q falls from {grid[0]} to {grid[-1]} iterations and its Spearman "
                      "rank correlation with the iteration count is ≤ −0.8",
                      "plots/q_vs_iterations.png", m, v))

    m, v = {}, []
    longest = str(max(grid))
    for name, g in c5.items():
        frac = g["iterations"][longest]["near_fraction"]["median"]
        m[name] = {f"median fraction of N = {longest} to come within {s.early_tolerance:.0%} of the final Q": _round(frac)}
        v.append(None if frac is None else frac <= s.early_fraction)
    out.append(_claim("minimum_early", "the minimum comes early (Case 5)",
                      f"for every object, in the {longest}-iteration runs, the best Q is within {s.early_tolerance:.0%} "
                      f"of its final value by {s.early_fraction:.0%} of the iterations (median over seeds)",
                      "plots/q_vs_iterations.png", m, v))

    wf = cases["wrist_vs_fixed"]["objects"]
    m, v = {}, []
    for name, g in wf.items():
        free, fixed = g["free"]["closing_distance_rad"]["median"], g["fixed"]["closing_distance_rad"]["median"]
        m[name] = {"median closing distance free (rad)": _round(free), "fixed (rad)": _round(fixed)}
        v.append(None if None in (free, fixed) else free < fixed)
    out.append(_claim("free_wrist_closes_less", "the free wrist beats the fixed wrist on closing distance",
                      "for every object the median ‖closed − preshape‖ (rad) is smaller with the free wrist",
                      "plots/wrist_vs_fixed.png", m, v))

    rv = cases["robot_validation"]["objects"]
    m, v = {}, []
    for name, g in rv.items():
        load = {f: g["finger_torque_nm"][f]["mean"] for f in FINGERS}
        if g["executed"] == 0:
            m[name] = "no trial executed"
            v.append(None)
            continue
        top = sorted(load, key=lambda f: -load[f])[:2]
        m[name] = {"finger load Σ|τ| (N·m), mean over trials": {f: round(x, 4) for f, x in load.items()},
                   "largest two": top}
        v.append(set(top) == {"thumb", "index"})
    out.append(_claim("thumb_index_torques", "thumb and index carry the largest torques (Fig. 10)",
                      "for every object the two fingers with the largest Σ|mean joint torque| over their joints "
                      "(mean over the executed trials) are the thumb and the index",
                      "plots/fig10_torques.png", m, v))
    return out


# --- running everything ---------------------------------------------------------------------------


def run_paper(settings: ExperimentSettings | None = None, synergies=None, cases: tuple[str, ...] | None = None,
              iterate: Callable[[list], Iterable] | None = None) -> dict:
    """Run the cases (all, or the named ones) and, when all ran, check the claims; the results dict.

    ``iterate`` wraps the list of cases, e.g. in a progress bar.
    """
    s = settings or ExperimentSettings()
    runner = Runner(synergies)
    runner.warm_up()
    chosen = [c for c in CASES if cases is None or c[0] in cases]
    results = {"format": FORMAT, "settings": asdict(s), "synergies_source": runner.synergies.source,
               "cases": {}, "timings": {}}
    for key, _, fn in (iterate or list)(chosen):
        t0 = time.perf_counter()
        results["cases"][key] = fn(s, runner)
        results["timings"][f"{key}_s"] = time.perf_counter() - t0
    if cases is None:
        results["claims"] = claims(results, s)
    return results


def deterministic_view(obj):
    """``obj`` without its timings (keys ending in ``_ms`` or ``_s``): what a seed fixes."""
    if isinstance(obj, dict):
        return {k: deterministic_view(v) for k, v in obj.items()
                if not (k.endswith("_ms") or (k.endswith("_s") and k != "reach_duration_s") or k == "timings")}
    if isinstance(obj, list):
        return [deterministic_view(v) for v in obj]
    return obj


# --- the report -----------------------------------------------------------------------------------


def _fmt(x, digits: int = 3) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _iqr(st: dict, digits: int = 3, scale: float = 1.0) -> str:
    if st["median"] is None:
        return "–"
    return f"{st['median'] * scale:.{digits}f} [{st['q1'] * scale:.{digits}f}, {st['q3'] * scale:.{digits}f}]"


def _types(g: dict) -> str:
    text = ", ".join(f"{t} {n}" for t, n in g["grasp_types"].items())
    return text + (f"; {g['failed']} refused by the planner" if g.get("failed") else "")


def _refusals(obj, where: str = "") -> list[str]:
    """Every planner refusal in the results, as report lines."""
    if isinstance(obj, dict):
        if "error" in obj and "seed" in obj:
            return [f"- {where}, seed {obj['seed']}: {obj['error']}"]
        return [line for k, v in obj.items() for line in _refusals(v, f"{where} / {k}" if where else k)]
    if isinstance(obj, list):
        return [line for v in obj for line in _refusals(v, where)]
    return []


def _deg(v, digits: int = 1) -> str:
    return "–" if v is None else "[" + ", ".join(f"{x:.{digits}f}" for x in v) + "]"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]


def _verdict(c: dict) -> str:
    return {True: "**reproduced**", False: "**not reproduced**", None: "**not testable**"}[c["reproduced"]]


def render_markdown(results: dict) -> str:
    """The report's Markdown text."""
    s = results["settings"]
    cases = results["cases"]
    lines = [
        "# The seed's experiments, reproduced in simulation",
        "",
        f"Setting: {'reduced (--quick)' if s['quick'] else 'full'}; base seed {s['seed']}; {s['seeds']} seeds per "
        f"configuration ({s['seed']}…{s['seed'] + s['seeds'] - 1}); objects {', '.join(s['objects'])} "
        f"(catalogue placement); {s['iterations']} annealing iterations outside Case 5. "
        "Q is the seed's eq. 2 summed over the 11 contacts (lower is better). Tables give the median over seeds "
        "and, in brackets, the quartiles. Angles in degrees (roll, pitch, yaw); times are wall clock on a shared "
        "2-core machine (noisy).",
        f"Synergies: {results['synergies_source'].get('what', results['synergies_source'])}",
        "",
        "## Claims",
        "",
    ]
    lines += _table(["claim", "criterion", "measured", "verdict", "figure"],
                    [[c["claim"], c["criterion"], _measured(c["measured"]), _verdict(c),
                      f"[{c['figure']}]({c['figure']})" if c["figure"] else "–"]
                     for c in results["claims"]])
    verdicts = [c["reproduced"] for c in results["claims"]]
    lines += ["", f"{verdicts.count(True)} of {len(verdicts)} claims reproduced, {verdicts.count(False)} not reproduced, "
              f"{verdicts.count(None)} not testable in this build.", "",
              "Method notes (where the seed is silent):", "",
              "- Case 5's criterion for \"early\" reads the Q trace (best Q so far after each iteration) of the longest "
              "runs; the annealing's cooling schedule is scaled to N, so each N is its own run, not a prefix of a longer one.",
              "- The fixed wrist is the free-wrist result (same object and iterations) nearest the mean free-wrist pose "
              "(position distance + 5 cm per radian): a typical pose beside the object where some hand posture is known "
              "to be collision-free.",
              "- The closing distance is ‖closed − preshape‖ over the 15 hand joints (rad).",
              "- Finger load for Fig. 10 is Σ |mean joint torque| over the finger's three joints, each the execution "
              "report's window mean at the end of closing, averaged over the executed trials.",
              "- The robot trials differ by seed and by object placement; a plan the planner or the robot refuses is "
              "listed with its reason and left out of the means."]
    lines += ["", "## Case 1: hand–object distance along the reaching direction", "",
              "The distance is the planner's `distance_m`: the gap along X between the palm's leading edge and the "
              "object's near surface at zero orientation; it narrows the wrist's x bounds to a band about the wrist "
              "that sets it (column 3).", ""]
    c1 = cases["case1_distance"]
    if not c1.get("runnable"):
        lines += [f"**Not runnable**: {c1['reason']}.", ""]
    else:
        rows = []
        for name, o in c1["objects"].items():
            for d, g in o["distances"].items():
                rows.append([name, d, _deg(g["wrist_x_bounds_m"], 3), _iqr(g["quality"]), _types(g),
                             _deg(g["mean_wrist_rpy_deg"]), "best" if abs(float(d) - o["best_distance_m"]) < 1e-9 else ""])
        lines += _table(["object", "distance (m)", "wrist x bounds (m)", "Q", "grasp types", "mean final rpy (°)", ""],
                        rows)
        lines += ["", "![Case 1](plots/case1_distance.png)", ""]

    lines += ["## Case 2: wide orientation bounds", "",
              "Table I's bounds against the wide bounds (the seed's Case 2: φ −70°…65°, θ −15°…30°, ψ −90°…90°); "
              "the angle bounds column shows what the planner's `bounds` setting actually used.", ""]
    rows = []
    for name, o in cases["case2_bounds"]["objects"].items():
        for mode, g in o.items():
            ang = ", ".join(f"{lo:.0f}…{hi:.0f}" for lo, hi in g["angle_bounds_deg"])
            rows.append([name, mode, ang, _iqr(g["quality"]), _types(g), _deg(g["mean_wrist_rpy_deg"]),
                         _iqr(g["plan_ms"], 1)])
    lines += _table(["object", "bounds", "roll, pitch, yaw bounds (°)", "Q", "grasp types", "mean final rpy (°)",
                     "planning time (ms)"], rows)
    lines += ["", "![Case 2](plots/case2_bounds.png)", ""]

    lines += ["## Case 3: start temperature", ""]
    rows = []
    for name, o in cases["case3_temperature"]["objects"].items():
        for t, g in o.items():
            rows.append([name, t, _iqr(g["quality"]), _types(g), _iqr(g["plan_ms"], 1)])
    lines += _table(["object", "start temperature", "Q", "grasp types", "planning time (ms)"], rows)
    lines += ["", "![Case 3](plots/case3_temperature.png)", ""]

    lines += ["## Case 4: start wrist orientation (Table II)", ""]
    rows, notes = [], []
    for name, o in cases["case4_start_orientation"]["objects"].items():
        for label, g in o.items():
            rows.append([name, label, _deg(cases["case4_start_orientation"]["starts"][label]), _deg(g["start_used_deg"]),
                         "yes" if g["start_collision_free"] else "no (amplitudes and position redrawn)",
                         _types(g), g["modal_grasp_type"], _deg(g["mean_wrist_rpy_deg"]), _iqr(g["quality"])])
            notes += [f"- {name}, {label}: warning: {w}" for w in g["clip_warnings"]]
    lines += _table(["object", "start", "given (°)", "used (°)", "start collision-free", "grasp types",
                     "most frequent", "mean final rpy (°)", "Q"], rows)
    lines += [""] + (notes or ["Both starts lie inside Table I's bounds: nothing was clipped."])
    if not all(g["start_collision_free"] for o in cases["case4_start_orientation"]["objects"].values() for g in o.values()):
        lines += ["", "Where the start is not collision-free (the hand at the start orientation, zero amplitudes and the "
                  "centre of Table I's box intersects the object), the planner keeps the start orientation and "
                  "redraws the amplitudes and the position until the hand is collision-free."]
    lines += ["", "![Case 4](plots/case4_start_orientation.png)", ""]

    c5 = cases["case5_iterations"]
    lines += ["## Case 5: iterations", "",
              f"`min iteration` is the first iteration whose best Q equals the run's final best; `within "
              f"{s['early_tolerance']:.0%}` the first within {s['early_tolerance']:.0%} of it (as fractions of N).", ""]
    rows = []
    for name, o in c5["objects"].items():
        for n, g in o["iterations"].items():
            rows.append([name, n, _iqr(g["quality"]), _iqr(g["plan_ms"], 1), _iqr(g["min_fraction"], 3),
                         _iqr(g["near_fraction"], 3)])
    lines += _table(["object", "iterations N", "best Q", "planning time (ms)", "min iteration / N",
                     f"within {s['early_tolerance']:.0%} / N"], rows)
    lines += ["", "![Q against iterations](plots/q_vs_iterations.png)", ""]

    lines += ["## Wrist against fixed wrist", "",
              "Closing distance: ‖closed − preshape‖ over the 15 hand joints (rad). Planning time: annealing "
              "plus closing (ms).", ""]
    rows = []
    for name, o in cases["wrist_vs_fixed"]["objects"].items():
        for mode in ("free", "fixed"):
            g = o[mode]
            rows.append([name, mode, _iqr(g["plan_ms"], 1), _iqr(g["plan_cpu_ms"], 1),
                         _iqr(g["closing_distance_rad"]), _iqr(g["quality"]), _types(g)])
    lines += _table(["object", "wrist", "planning time (ms)", "CPU time (ms)", "closing distance (rad)", "Q",
                     "grasp types"], rows)
    lines += [""] + [f"- {name}: fixed wrist at xyz {_deg(o['fixed_pose']['xyz'], 3)} m, rpy "
                     f"{_deg(o['fixed_pose']['rpy_deg'])}° ({o['fixed_pose']['chosen_as']})"
                     for name, o in cases["wrist_vs_fixed"]["objects"].items()]
    lines += ["", "![Wrist against fixed wrist](plots/wrist_vs_fixed.png)", ""]

    rv = cases["robot_validation"]
    lines += ["## Robot validation in MuJoCo (Figs. 7, 9, 10)", "",
              f"{s['trials']} trials per object; each trial plans with its own seed for the object placed at a random "
              f"point (x {s['placement_dx_m'][0]:+.2f}…{s['placement_dx_m'][1]:+.2f} m, y {s['placement_dy_m'][0]:+.2f}…"
              f"{s['placement_dy_m'][1]:+.2f} m from the catalogue placement) and executes it with a "
              f"{rv['reach_duration_s']:g} s reach. Mean ± SD over the executed trials.", ""]
    rows = []
    for name, o in rv["objects"].items():
        for t in o["trials"]:
            if "refused" in t:
                rows.append([name, str(t["trial"]), _deg(t["centre"], 3), _fmt(t["quality"]), str(t["grasp_type"]),
                             f"refused: {t['refused']}", "", "", ""])
            else:
                rows.append([name, str(t["trial"]), _deg(t["centre"], 3), _fmt(t["quality"]), t["grasp_type"], "executed",
                             f"{t['wrist_position_error_m'] * 1e3:.3g}",
                             f"{math.degrees(t['wrist_orientation_error_rad']):.3g}", "yes" if t["lifted"] else "no"])
    lines += _table(["object", "trial", "centre (m)", "Q", "grasp type", "execution", "wrist error (mm)",
                     "wrist error (°)", "lifted"], rows)
    lines += ["", "![Fig. 7](plots/fig7_wrist_error.png)", "", "![Fig. 9](plots/fig9_preshape_error.png)", "",
              "![Fig. 10](plots/fig10_torques.png)", ""]
    for name, o in rv["objects"].items():
        if not o["executed"]:
            continue
        lines += [f"### {name}: per joint, mean ± SD over {o['executed']} trials", ""]
        lines += _table(["joint", "preshape error (°)", "torque (N·m)"],
                        [[j, _pm(o["preshape_error_rad"][j], math.degrees(1)), _pm(o["torque_nm"][j])]
                         for j in o["torque_nm"]])
        lines.append("")
    refused = _refusals(cases)
    if refused:
        lines += ["## Planner refusals", ""] + refused + [""]
    t = results.get("timings", {})
    lines += ["## Run time", "", ", ".join(f"{k.removesuffix('_s')} {v:.1f} s" for k, v in t.items()), ""]
    return "\n".join(lines) + "\n"


def _pm(st: dict, scale: float = 1.0) -> str:
    return "–" if st["mean"] is None else f"{st['mean'] * scale:.3f} ± {st['sd'] * scale:.3f}"


def _measured(m) -> str:
    if isinstance(m, dict):
        return "; ".join(f"{k}: {_measured(v)}" for k, v in m.items())
    if isinstance(m, list):
        return ", ".join(map(str, m))
    return str(m)


def _savefig(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def _bars(ax, labels: list[str], groups: list[dict], key: str, scale: float = 1.0) -> None:
    """Median bars with quartile whiskers, one per group."""
    med = np.array([(g[key]["median"] or np.nan) * scale for g in groups])
    lo = np.array([(g[key]["q1"] or np.nan) * scale for g in groups])
    hi = np.array([(g[key]["q3"] or np.nan) * scale for g in groups])
    x = np.arange(len(groups))
    ax.bar(x, med, yerr=[med - lo, hi - med], capsize=4, color="tab:blue", alpha=0.8)
    ax.set_xticks(x, labels, rotation=20)


def write_plots(results: dict, out: Path) -> list[Path]:
    """The report's PNG plots in ``out`` (matplotlib, Agg); returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = results["cases"]
    objects = results["settings"]["objects"]
    written = []

    def save(fig, name):
        fig.tight_layout()
        _savefig(fig, out / name)
        written.append(out / name)

    def per_object_bars(case, name, sub: Callable[[dict], dict], key="quality", ylabel="Q (eq. 2)", scale=1.0):
        fig, axes = plt.subplots(1, len(objects), figsize=(4.5 * len(objects), 3.6), squeeze=False)
        for ax, obj in zip(axes[0], objects):
            groups = sub(cases[case]["objects"][obj])
            _bars(ax, list(groups), list(groups.values()), key, scale)
            ax.set_title(obj)
            ax.set_ylabel(ylabel)
        fig.suptitle(f"{name}: median, quartiles over seeds")
        save(fig, f"{case}.png")

    if cases["case1_distance"].get("runnable"):
        per_object_bars("case1_distance", "Case 1: hand–object distance (m)", lambda o: o["distances"])
    per_object_bars("case2_bounds", "Case 2: bounds", lambda o: o)
    per_object_bars("case3_temperature", "Case 3: start temperature", lambda o: o)

    fig, axes = plt.subplots(1, len(objects), figsize=(4.5 * len(objects), 3.6), squeeze=False)
    c4 = cases["case4_start_orientation"]["objects"]
    kinds = sorted({t for o in c4.values() for g in o.values() for t in g["grasp_types"]})
    for ax, obj in zip(axes[0], objects):
        labels = list(c4[obj])
        bottom = np.zeros(len(labels))
        for kind in kinds:
            n = np.array([c4[obj][lab]["grasp_types"].get(kind, 0) for lab in labels], float)
            ax.bar(labels, n, bottom=bottom, label=kind)
            bottom += n
        ax.set_title(obj)
        ax.set_ylabel("seeds")
        ax.legend(fontsize=8)
    fig.suptitle("Case 4: grasp type by start wrist orientation")
    save(fig, "case4_start_orientation.png")

    c5 = cases["case5_iterations"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for obj in objects:
        g = c5["objects"][obj]["iterations"]
        grid = np.array(c5["grid"])
        med = np.array([g[str(n)]["quality"]["median"] for n in grid])
        lo = np.array([g[str(n)]["quality"]["q1"] for n in grid])
        hi = np.array([g[str(n)]["quality"]["q3"] for n in grid])
        a1.plot(grid, med, "o-", label=obj)
        a1.fill_between(grid, lo, hi, alpha=0.2)
        tr = c5["objects"][obj]["longest_trace"]
        a2.plot(tr["iteration"], tr["median_q"], label=obj)
    a1.set(xscale="log", xlabel="iterations N", ylabel="best Q", title="Case 5: best Q against N (median, IQR)")
    n_max = max(c5["grid"])
    a2.axvline(results["settings"]["early_fraction"] * n_max, color="grey", ls="--", lw=1,
               label=f"{results['settings']['early_fraction']:.0%} of N")
    a2.set(xscale="log", xlabel="iteration", ylabel="best Q so far", title=f"Q trace, N = {n_max} (median over seeds)")
    a1.legend()
    a2.legend()
    save(fig, "q_vs_iterations.png")

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    wf = cases["wrist_vs_fixed"]["objects"]
    labels = [f"{o}\n{m}" for o in objects for m in ("free", "fixed")]
    groups = [wf[o][m] for o in objects for m in ("free", "fixed")]
    _bars(axes[0], labels, groups, "plan_cpu_ms")
    axes[0].set(ylabel="planning CPU time (ms)", title="planning time")
    _bars(axes[1], labels, groups, "closing_distance_rad")
    axes[1].set(ylabel="‖closed − preshape‖ (rad)", title="closing distance")
    fig.suptitle("Free wrist against fixed wrist: median, quartiles over seeds")
    save(fig, "wrist_vs_fixed.png")

    rv = cases["robot_validation"]["objects"]
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.4))
    for ax, key, scale, unit in ((axes[0], "wrist_position_error_m", 1e3, "mm"),
                                 (axes[1], "wrist_orientation_error_rad", math.degrees(1), "°")):
        mean = [(rv[o][key]["mean"] or np.nan) * scale for o in objects]
        sd = [(rv[o][key]["sd"] or 0.0) * scale for o in objects]
        ax.bar(objects, mean, yerr=sd, capsize=5)
        ax.set(ylabel=f"wrist {'position' if unit == 'mm' else 'orientation'} error ({unit})")
    fig.suptitle("Fig. 7 counterpart: wrist pose error at the end of the reach (mean ± SD over trials)")
    save(fig, "fig7_wrist_error.png")

    for fname, key, scale, ylabel, title in (
        ("fig9_preshape_error.png", "preshape_error_rad", math.degrees(1), "reached − planned (°)",
         "Fig. 9 counterpart: preshape joint errors (mean ± SD over trials)"),
        ("fig10_torques.png", "torque_nm", 1.0, "torque (N·m)",
         "Fig. 10 counterpart: joint torques at closing (mean ± SD over trials)"),
    ):
        fig, ax = plt.subplots(figsize=(11, 3.8))
        width = 0.8 / len(objects)
        joints = next((list(rv[o][key]) for o in objects if rv[o][key]), [])
        x = np.arange(len(joints))
        for i, obj in enumerate(objects):
            st = rv[obj][key]
            if not st:
                continue
            mean = [st[j]["mean"] * scale for j in joints]
            sd = [st[j]["sd"] * scale for j in joints]
            ax.bar(x + (i - (len(objects) - 1) / 2) * width, mean, width, yerr=sd, capsize=2, label=obj)
        ax.set_xticks(x, joints, rotation=60, fontsize=8)
        ax.axhline(0, color="k", lw=0.5)
        ax.set(ylabel=ylabel, title=title)
        ax.legend()
        save(fig, fname)
    return written


def write_report(out: str | Path, results: dict) -> dict:
    """Write ``out/report.md``, ``out/results.json`` and ``out/plots/*.png`` (each atomically)."""
    out = Path(out)
    plots = write_plots(results, out / "plots")
    write_json(out / "results.json", _finite(results))
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text(render_markdown(results))
    return {"report": str(out / "report.md"), "results": str(out / "results.json"), "plots": [str(p) for p in plots]}


def _finite(obj):
    """JSON-safe: NaN and infinities become None."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj
