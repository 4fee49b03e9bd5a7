"""The paper's five synthesis cases, the wrist against the fixed wrist and the robot validation, each
one function of the settings and a :class:`Runner` returning plain dicts (JSON-ready)."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from synergrasp.errors import SynergraspError, SynthesisError
from synergrasp.experiments.settings import FINGERS, START_ORIENTATIONS, ExperimentSettings
from synergrasp.rotations import mean_rpy
from synergrasp.synthesis.variables import WRIST_RPY, WRIST_XYZ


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
    """Plans with the shipped (or given) synergies inside the given bounds (``PlannerSettings.bounds``);
    one place that knows how the planner is called."""

    def __init__(self, synergies=None, bounds: str = "reconstructed"):
        from synergrasp.synthesis.planner import RECORD_FIELDS, PlannerSettings, load_synergies, plan

        self.synergies = synergies if synergies is not None else load_synergies()
        self.bounds = bounds
        self._plan = plan
        self._settings = PlannerSettings.flat
        self.fields = set(RECORD_FIELDS)

    def plan(self, scene, **settings) -> dict:
        """One plan; a single annealing chain like the paper's (no restarts) unless asked."""
        return self._plan(scene, self.synergies, self.settings(**settings))

    def settings(self, **settings):
        """The planner's settings for one run: a single chain, the runner's bounds, then ``settings``."""
        return self._settings(**{"restarts": 0, "bounds": self.bounds, **settings})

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
    from synergrasp.synthesis.planner import build_problem

    out = {"runnable": True, "objects": {}}
    for name in s.objects:
        groups = {}
        for d in s.distances_m:
            group = _group(runner.runs(name, s.run_seeds(), s.early_tolerance, iterations=s.iterations, distance_m=d))
            b = build_problem(catalogue_scene(name), runner.synergies, runner.settings(distance_m=d))[0].bounds
            group["wrist_x_bounds_m"] = [float(b.lower[WRIST_XYZ][0]), float(b.upper[WRIST_XYZ][0])]
            groups[f"{d:.2f}"] = group
        medians = {k: g["quality"]["median"] for k, g in groups.items()}
        best = min(medians, key=lambda k: math.inf if medians[k] is None else medians[k])
        out["objects"][name] = {"distances": groups, "best_distance_m": float(best)}
    return out


def case2_bounds(s: ExperimentSettings, runner: Runner) -> dict:
    """Case 2: the wide orientation bounds against the run's (Table I's); each with the angle bounds it used (deg)."""
    from synergrasp.synthesis.objects import catalogue_scene
    from synergrasp.synthesis.planner import build_problem

    out = {"objects": {}}
    for name in s.objects:
        per = {}
        for mode in (s.bounds, "wide"):
            group = _group(runner.runs(name, s.run_seeds(), s.early_tolerance, iterations=s.iterations, bounds=mode))
            b = build_problem(catalogue_scene(name), runner.synergies, runner.settings(bounds=mode))[0].bounds
            group["angle_bounds_deg"] = np.degrees(np.stack([b.lower[WRIST_RPY], b.upper[WRIST_RPY]], axis=1)).tolist()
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
    from synergrasp.synthesis.planner import build_problem

    out = {"starts": {label: list(deg) for label, deg in START_ORIENTATIONS}, "objects": {}}
    for name in s.objects:
        scene = catalogue_scene(name)
        per = {}
        for label, deg in START_ORIENTATIONS:
            rpy = tuple(math.radians(v) for v in deg)
            problem, notes = build_problem(scene, runner.synergies, runner.settings(wrist_rpy_start=rpy))
            group = _group(runner.runs(name, s.run_seeds(), s.early_tolerance, iterations=s.iterations,
                                       wrist_rpy_start=rpy))
            group["start_used_deg"] = np.degrees(problem.x0[WRIST_RPY]).tolist()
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
    """The paper's free wrist against the fixed wrist (Ciocarlie & Allen): planning time and closing distance."""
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
