"""The whole pipeline on generated data: ``synergrasp demo``.

generate a small study → ingest it (decode, detect, track, extract the grasp) into a database →
PCA synergies in the robot's joint space → synthesise grasps for the ball and the cylinder →
execute them in MuJoCo → a summary with the tracking error against the generator's truth.

Everything lands in one folder: ``grasps.sqlite``, ``synergies.json`` (+ scree plot), ``plans/``,
``reports/``, ``plots/``, ``demo.rrd`` (one rerun recording of the run, with the images of one
session) and ``sessions/`` (a couple of raw sessions kept for looking at, unless asked for all).
A run replaces the database of an earlier run into the same folder, and refuses a folder whose
``grasps.sqlite`` the demo did not write.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from synergrasp.atomic import write_json
from synergrasp.checks import check_fields
from synergrasp.errors import DatabaseError, SynergraspError


#: The file that marks a folder as the demo's own (its database may be replaced by the next run).
DEMO_MARKER = ".synergrasp-demo"


@dataclass(frozen=True)
class DemoSettings:
    """What the demo runs; the defaults took 4 min 18 s on two idle cores from a fresh clone (the
    3-minute target is missed: README)."""

    subjects: int = 2
    objects: tuple[str, ...] = ("ball", "cylinder", "box")
    grasps: tuple[str, ...] = ("power", "tridigital", "lateral")
    trials: int = 1
    seed: int = 0
    workers: int = 2
    synthesis_objects: tuple[str, ...] = ("ball", "cylinder")
    iterations: int = 1000
    reach_duration_s: float = 20.0
    kept_sessions: int = 2           # raw sessions kept in sessions/ (the rest are deleted)
    keep_sessions: bool = False      # keep every raw session
    generator: object | None = None  # GeneratorSettings; None: the generator's defaults
    execute: bool = True
    # check candidate plans in MuJoCo before one is kept (robot/verify.py; with execute only)
    verify: bool = True
    recording: bool = True

    def __post_init__(self):
        check_fields(self, SynergraspError, positive=("reach_duration_s",), at_least={"subjects": 1, "trials": 1, "workers": 1, "iterations": 1, "kept_sessions": 0})


def run_demo(out: str | Path, settings: DemoSettings | None = None,
             step: Callable[[str], None] | None = None) -> dict:
    """Run the demo into ``out``; returns the summary (also written to ``out/summary.json``)."""
    from synergrasp.database.ingest import IngestSettings, ingest
    from synergrasp.database.pca import SynergySettings, extract_synergies, store_synergies
    from synergrasp.database.store import GraspDatabase
    from synergrasp.datasets.generator import iter_generate, study_specs
    from synergrasp.datasets.evaluation import compare_trajectory, pooled_figures
    from synergrasp.estimation.handmodel import JOINT_NAMES
    from synergrasp.synthesis.objects import catalogue_scene
    from synergrasp.synthesis.plan import load_plan, save_plan
    from synergrasp.synthesis.annealing import AnnealSettings
    from synergrasp.synthesis.planner import PlannerSettings, plan as synthesize

    s = settings or DemoSettings()
    step = step or (lambda message: None)
    out = Path(out)
    sessions_dir = out / "sessions"
    db_path = out / "grasps.sqlite"
    marker = out / DEMO_MARKER
    if db_path.exists() and not marker.exists():
        # the demo replaces its own database; one it did not write may be somebody's data
        raise DatabaseError(f"{db_path} was not written by the demo (no {DEMO_MARKER} beside it); "
                            "choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    marker.touch()
    timings: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[name] = round(now - clock, 2)
        clock = now

    specs = study_specs(s.subjects, list(s.objects), list(s.grasps), s.trials, s.seed)
    step(f"generating {len(specs)} sessions")
    generated = list(iter_generate(specs, sessions_dir, s.generator, workers=s.workers))
    lap("generate_s")

    step(f"ingesting {len(generated)} sessions")
    # A run of the demo is its own study: into a database left by an earlier run, the sessions
    # generated again (new files, so new sessions to the database) would go in a second time.
    for stale in (db_path, db_path.with_name(db_path.name + "-wal"), db_path.with_name(db_path.name + "-shm")):
        stale.unlink(missing_ok=True)
    report = ingest([g.mcap for g in generated], db_path, settings=IngestSettings(workers=s.workers))
    failed = [o for o in report.outcomes if o.status == "failed"]
    lap("ingest_s")

    session_ids = {o.path: o.session_id for o in report.outcomes if o.status in ("done", "skipped")}
    with GraspDatabase(db_path) as db:
        rows = []
        for g in generated:
            sid = session_ids.get(str(g.mcap))
            if sid is None:
                continue
            grasp = db.session_grasps(sid)
            joints = window = None
            if len(grasp):
                joints = grasp.iloc[0][JOINT_NAMES].to_numpy(float)
                window = (int(grasp.iloc[0]["frame_start"]), int(grasp.iloc[0]["frame_end"]))
            rows.append(compare_trajectory(db.trajectory(sid), g.truth, joints, window))
        tracking = pooled_figures(rows)
        step("extracting synergies")
        fit, grasps = extract_synergies(db, None, SynergySettings(space="robot", n_components=2))
        synergies_path = out / "synergies.json"
        store_synergies(db, fit, grasps["id"].astype(int).tolist(), synergies_path)
    lap("synergies_s")

    plans, executions = {}, {}   # the planner's warnings are kept in each plan ("warnings") and the summary
    # Load the compiled annealing kernels before timing anything (they are cached after the first run).
    synthesize(catalogue_scene(s.synthesis_objects[0]), fit.synergies, PlannerSettings(seed=s.seed, anneal=AnnealSettings(iterations=5)))
    for name in s.synthesis_objects:
        planner = PlannerSettings(seed=s.seed, anneal=AnnealSettings(iterations=s.iterations))
        if s.execute and s.verify:
            from synergrasp.robot.execute import ExecuteSettings
            from synergrasp.robot.verify import VerifySettings, verified_plan

            step(f"synthesising a grasp of the {name}, checking candidates in MuJoCo")
            plan = verified_plan(catalogue_scene(name), fit.synergies, planner,
                                 VerifySettings(execute=ExecuteSettings(reach_duration_s=s.reach_duration_s)))
        else:
            step(f"synthesising a grasp of the {name}")
            plan = synthesize(catalogue_scene(name), fit.synergies, planner)
        save_plan(out / "plans" / f"{name}.json", plan)
        plans[name] = load_plan(out / "plans" / f"{name}.json")  # what the robot reads is the file
    lap("synthesis_s")

    if s.execute:
        from synergrasp.robot.execute import ExecuteSettings, execute

        for name, plan in plans.items():
            step(f"executing the {name} plan in MuJoCo")
            execution = execute(plan, ExecuteSettings(reach_duration_s=s.reach_duration_s), sim="mujoco")
            write_json(out / "reports" / f"{name}.json", execution.to_dict())
            executions[name] = execution
        lap("execute_s")

    _plots(out / "plots", plans, executions, rows)
    if s.recording:
        step("writing the rerun recording")
        _record(out / "demo.rrd", generated[0], plans, executions)
        lap("recording_s")

    if not s.keep_sessions:
        for g in generated[s.kept_sessions:]:
            g.mcap.unlink(missing_ok=True)
            g.truth.unlink(missing_ok=True)

    summary = {
        "out": str(out),
        "sessions": len(generated),
        "ingested": report.count("done"),
        "failed": [f"{Path(o.path).name}: {o.error}" for o in failed],
        "tracking": tracking,
        "synergies": {
            "explained_variance_ratio": fit.synergies.explained_variance_ratio.tolist(),
            "grasps": int(len(grasps)),
            "wrist_rpy_start_deg": np.degrees(fit.synergies.wrist_rpy_start).round(2).tolist(),
        },
        "plans": {
            name: {
                "quality": p.quality, "contacts": len(p.closed_contacts), "epsilon": p.epsilon,
                "grasp_type": p.grasp_type, "collision_free": p.collision_free,
                "planning_ms": round(p.timings["anneal_ms"] + p.timings["closing_ms"], 2),
                "warnings": list(p.warnings or ()),
                "verification": p.verification.to_dict() if p.verification else None,
            }
            for name, p in plans.items()
        },
        "executions": {
            name: {
                "lifted": e.lifted,
                "held": e.held,
                "wrist_position_error_mm": 1000 * e.wrist_position_error_m,
                "wrist_orientation_error_deg": float(np.degrees(e.wrist_orientation_error_rad)),
                "realtime_factor": e.timings.get("realtime_factor"),
            }
            for name, e in executions.items()
        },
        "timings_s": timings,
        "output_mb": round(sum(f.stat().st_size for f in out.rglob("*") if f.is_file()) / 1e6, 1),
    }
    write_json(out / "summary.json", summary)
    return summary


def _plots(folder: Path, plans: dict, executions: dict, tracking_rows: list[dict]) -> None:
    """PNG plots: the Q trace of each plan, the preshape joint errors (mean ± SD), tracking errors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from synergrasp.atomic import atomic_path

    folder.mkdir(parents=True, exist_ok=True)

    def save(fig, name: str) -> None:
        with atomic_path(folder / name) as tmp:
            fig.savefig(tmp, format="png", dpi=100)
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, p in plans.items():
        ax.plot(np.arange(1, len(p.trace) + 1), p.trace, label=name)
    ax.set_xlabel("iteration")
    ax.set_ylabel("best Q so far")
    ax.set_yscale("log")
    ax.set_title("simulated annealing: best quality per iteration")
    ax.legend()
    save(fig, "q_trace.png")

    if executions:
        fig, ax = plt.subplots(figsize=(9, 4))
        width = 0.8 / len(executions)
        for k, (name, e) in enumerate(executions.items()):
            errs = e.preshape_joint_error_rad
            joints = list(errs)
            mean = np.degrees([errs[j]["mean"] for j in joints])
            sd = np.degrees([errs[j]["sd"] for j in joints])
            ax.bar(np.arange(len(joints)) + k * width, mean, width, yerr=sd, capsize=2, label=name)
        ax.set_xticks(np.arange(len(joints)) + 0.4 - width / 2, joints, rotation=70, fontsize=7)
        ax.set_ylabel("preshape joint error (deg), mean ± SD")
        ax.set_title("hand preshape tracking in simulation")
        ax.legend()
        fig.tight_layout()
        save(fig, "preshape_joint_errors.png")

    if tracking_rows:
        from synergrasp.estimation.handmodel import JOINT_NAMES

        per_joint = np.degrees(np.sqrt(np.nanmean([r["joint_sq_err"] for r in tracking_rows], axis=0)))
        fig, ax = plt.subplots(figsize=(9, 4))
        ax.bar(JOINT_NAMES, per_joint)
        ax.set_ylabel("joint RMSE (deg)")
        ax.set_title("tracking error against the generator's truth")
        ax.tick_params(axis="x", rotation=70, labelsize=7)
        fig.tight_layout()
        save(fig, "tracking_joint_rmse.png")


def _record(path: Path, session, plans: dict, executions: dict) -> None:
    """One rerun recording: one session's images, detections and skeleton; the plans; the robot."""
    from synergrasp.capture.session import open_session
    from synergrasp.estimation.pipeline import process_session
    from synergrasp.viz import recording
    from synergrasp.viz.execution import log_execution
    from synergrasp.viz.plan import log_plan
    from synergrasp.viz.session import log_tracked_session

    # The database keeps trajectories, not detections: track this one session again to draw its blobs.
    result = process_session(session.mcap, keep_detections=True)
    with recording(path, "synergrasp-demo") as rec, open_session(session.mcap) as reader:
        log_tracked_session(rec, reader, result, prefix="capture")
        for name, plan in plans.items():
            log_plan(rec, plan, prefix=f"synthesis/{name}")
        for name, execution in executions.items():
            log_execution(rec, execution, plans[name], prefix=f"robot/{name}")


def quick_settings(seed: int = 0) -> DemoSettings:
    """A reduced demo: 1 subject × ball, cylinder × 3 grasp types, short sessions and reach."""
    from synergrasp.datasets.generator import GeneratorSettings

    return DemoSettings(
        subjects=1, objects=("ball", "cylinder"), seed=seed, iterations=300, reach_duration_s=2.0, verify=False,
        generator=GeneratorSettings(calibration_s=1.0, reach_s=1.0, close_s=0.5, hold_s=1.0),
    )
