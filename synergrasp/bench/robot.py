"""``synergrasp bench robot``: CLIK speed and accuracy, MuJoCo speed, lift success on ball and cylinder plans.

- ``clik_plan_s``: wall time to invert and check a 20 s minimum-jerk reach at 1 kHz (20,001 samples)
  from the home configuration to the ball plan's wrist pose (JIT compiled beforehand; the best of
  a few runs, since other processes share the machine);
- ``final_position_error_m`` / ``final_orientation_error_rad``: the worst CLIK end error over the plans;
- ``realtime_factor``: simulated time / wall time of the MuJoCo executions (median over the plans);
  ``realtime_factor_cpu`` and ``clik_plan_cpu_s`` are the same on this process's CPU time, which
  other jobs on a shared machine do not inflate;
- ``lift_success_rate``: fraction of the plans whose object was lifted and held;
- ``verify_median_s`` / ``verify_median_cpu_s``: median wall / CPU time (the process's, its rollout
  threads included) of one ``synergrasp synthesize --verify`` (annealing, candidates, their
  rollouts); ``verified_held``: how many of those plans passed their check (held in every run);
- ``held_rate``: fraction of the plans whose object was lifted and then passed the disturbance test
  (m·g along ±x, ±y, ±z for 1 s each, moving < 2 cm and turning < 15° in the hand); a run the
  physics sanity checks flag (``sim_ok`` false) counts as neither.

``--study hold`` (bench/held.py) instead: the hold predictor's precision and recall against MuJoCo
over every closed candidate (``hold_predictor``), and the planner's own choice executed from the
reach's end (``held_rate``, ``lift_success_rate`` over the 7 catalogue objects × seeds 0–9,
``held_rate_meshes`` over our mesh set), with each plan's wrist errors.

Plans: synthesised by ``synergrasp synthesize --verify`` (ball and cylinder, seeds 1–5, executed with
the robot base the plan carries; each plan's check in simulation under ``verification``) when the
planner is installed, otherwise the robot stage's hand-built plans; ``plans_source`` says which.
The same seeds without ``--verify`` (the planner's geometric choice alone) are run too, under
``unverified`` (the same figures), and the hand-built plans under ``handbuilt``, so the executor's
own figures stay visible whatever the synthesised grasps do. The verification executes from the
reach's end; the figures here execute the whole plan, reach included.
Each plan's row gives the friction use of the object's contacts at the end of closing
(``friction_use_closed``: tangential over μ × normal force per touching geom; 1 is sliding). The
simulated wrist errors at the end of the reach are reported too (``sim_wrist_position_error_m``,
``sim_wrist_orientation_error_rad``); a refused plan counts as not lifted.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import tempfile
import time
from pathlib import Path

import numpy as np


def _synthesised_plans(quick: bool, verify: bool) -> tuple[list[tuple[str, dict]], str, list[tuple[float, float]]]:
    """Plans from ``synergrasp synthesize [--verify]`` for the ball and the cylinder, or [] with the
    reason; and each synthesis's (wall s, CPU s of the process, its threads included)."""
    if importlib.util.find_spec("synergrasp.synthesis.planner") is None:
        return [], "synergrasp.synthesis.planner is not installed", []
    from synergrasp.cli import main
    from synergrasp.synthesis.plan import load_plan

    out, times = [], []
    seeds = (1,) if quick else (1, 2, 3, 4, 5)
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("ball", "cylinder"):
            for seed in seeds:
                path = Path(tmp) / f"{name}_{seed}.json"
                t0, c0 = time.perf_counter(), time.process_time()
                with contextlib.redirect_stdout(io.StringIO()):   # its summary would spoil the bench's JSON
                    code = main(["synthesize", "--object", name, "--seed", str(seed), "-o", str(path)]
                                + (["--verify"] if verify else []))
                times.append((time.perf_counter() - t0, time.process_time() - c0))
                if code != 0:
                    return [], f"synergrasp synthesize --object {name} failed", []
                out.append((f"{name} seed {seed}", load_plan(path)))
    return out, "", times


def _evaluate(plans: list[tuple[str, dict]], settings) -> dict:
    """Execute each plan in MuJoCo; the figures over them and one row per plan."""
    from synergrasp.errors import SynergraspError
    from synergrasp.robot.execute import execute

    rows, rtf, rtf_cpu, pos_err, ori_err, sim_pos, sim_ori = [], [], [], [], [], [], []
    for label, plan in plans:
        try:
            report = execute(plan, settings)
        except SynergraspError as exc:
            rows.append({"plan": label, "refused": str(exc), "lifted": False, "held": False})
            continue
        rtf.append(report.timings["realtime_factor"])
        rtf_cpu.append(report.timings["realtime_factor_cpu"])
        pos_err.append(report.clik_final_position_error_m)
        ori_err.append(report.clik_final_orientation_error_rad)
        sim_pos.append(report.wrist_position_error_m)
        sim_ori.append(report.wrist_orientation_error_rad)
        dist = report.disturbance
        rows.append({"plan": label, "lifted": report.lifted, "held": report.held,
                     "disturbance_failed_axes": [a["axis"] for a in dist["per_axis"] if not a["passed"]],
                     "max_penetration_mm": dist["max_penetration_mm"], "contacts": dist["contacts"],
                     "sim_problem": report.sim_problem, "rise_m": report.object_rise_m,
                     "slip_m": report.object_slip_m,
                     "hold_drift_m": report.object_hold_drift_m, "fingers_in_contact": report.fingers_in_contact,
                     "friction_use_closed": {k: v["friction_use"] for k, v in report.contact_loads_closed.items()},
                     "sim_wrist_error_mm": report.wrist_position_error_m * 1e3,
                     "sim_wrist_error_deg": float(np.degrees(report.wrist_orientation_error_rad)),
                     "realtime_factor": report.timings["realtime_factor"]})

    def worst(values):
        return float(max(values)) if values else float("nan")

    return {
        "final_position_error_m": worst(pos_err),
        "final_orientation_error_rad": worst(ori_err),
        "realtime_factor": float(np.median(rtf)) if rtf else float("nan"),
        "lift_success_rate": float(np.mean([r["lifted"] for r in rows])) if rows else float("nan"),
        "held_rate": float(np.mean([r["held"] for r in rows])) if rows else float("nan"),
        "realtime_factor_cpu": float(np.median(rtf_cpu)) if rtf_cpu else float("nan"),
        "refused": sum("refused" in r for r in rows),
        "sim_wrist_position_error_m": worst(sim_pos),
        "sim_wrist_orientation_error_rad": worst(sim_ori),
        "plans": rows,
    }


def run(quick: bool = False, study: str | None = None) -> dict:
    if study == "hold":
        from synergrasp.bench.held import study as held_study

        return held_study(quick)
    from synergrasp.robot.arm import forward_kinematics
    from synergrasp.robot.clik import plan_joint_path
    from synergrasp.robot.execute import ExecuteSettings, plan_frames
    from synergrasp.robot.plans import handbuilt_plans
    from synergrasp.robot.trajectory import minimum_jerk_pose_path

    settings = ExecuteSettings(reach_duration_s=5.0 if quick else 20.0)
    handbuilt = handbuilt_plans()
    if quick:
        handbuilt = handbuilt[:1] + handbuilt[5:6]
    synthesised, why, verify_times = _synthesised_plans(quick, verify=True)
    unverified, _, _ = _synthesised_plans(quick, verify=False)

    # CLIK timing: the 20 s reach at 1 kHz to the hand-built ball plan, whatever the execution setting
    ref = ExecuteSettings()
    _, mount, wrist = plan_frames(handbuilt[0][1])
    q0 = np.asarray(ref.home)
    path = minimum_jerk_pose_path(forward_kinematics(q0) @ mount, wrist, 20.0, 1000.0)
    plan_joint_path(q0, path, mount, ref.clik)                     # JIT warm-up
    clik_times, clik_cpu = [], []
    for _ in range(2 if quick else 5):
        t0, c0 = time.perf_counter(), time.process_time()
        plan_joint_path(q0, path, mount, ref.clik)
        clik_times.append(time.perf_counter() - t0)
        clik_cpu.append(time.process_time() - c0)

    hand_figures = _evaluate(handbuilt, settings)
    if synthesised:
        main_figures = _evaluate(synthesised, settings)
        source = "synthesised (synergrasp synthesize --verify, the plans' own robot base)"
    else:
        main_figures = hand_figures
        source = f"hand-built (synergrasp.robot.plans; {why})"
    keys = ("final_position_error_m", "final_orientation_error_rad", "realtime_factor", "lift_success_rate", "held_rate")
    return {
        "clik_plan_s": float(min(clik_times)),
        **{k: main_figures[k] for k in keys},
        "plans_source": source,
        "clik_plan_cpu_s": float(min(clik_cpu)),
        "reach_duration_s": settings.reach_duration_s,
        **{k: v for k, v in main_figures.items() if k not in keys},
        "verify_median_s": float(np.median([w for w, _ in verify_times])) if verify_times else float("nan"),
        "verify_median_cpu_s": float(np.median([c for _, c in verify_times])) if verify_times else float("nan"),
        "verified_held": sum(bool(p.verification.passed) for _, p in synthesised),
        "verification": [{"plan": label, **p.verification.to_dict()} for label, p in synthesised],
        "unverified": _evaluate(unverified, settings) if unverified else {},
        "handbuilt": hand_figures if synthesised else {"plans": "the same as above"},
    }
