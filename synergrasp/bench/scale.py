"""``synergrasp bench scale``: the grasp set and ingest on 1 and 2 local workers and on an embedded
Ray (2 CPUs), the same tasks through the real ``generate``/``ingest`` path, and a projection to a
64-core cluster from the measured per-task costs.

- plans: ball and cylinder × the shipped synergies × seeds, each planned and executed in MuJoCo
  (seconds per task, the real workload of ``generate``); rates are plans per minute of wall time
  from the first claim to the last commit, Ray's start-up (``ray_start_s``) apart;
- ``ray_overhead`` = (Ray − pool) / pool wall time on those same tasks at 2 workers;
- ``same_rows``: the plans and execution reports of the three runs compared bit for bit (all but
  their wall-clock timings);
- sessions: generated sessions ingested with 2 local workers and on Ray;
- ``driver_ms_per_plan``: what the driver spends per row (claim and commit transactions) when the
  results come at once (the 1-worker run's results replayed): the ceiling of one driver;
- ``projection_64_cores``: per-task CPU cost × Ray's measured overhead, and the driver's ceiling.
  A projection, not a measurement: no 64-core cluster was run.

The machine may be shared: ``load_average`` is reported beside the figures.
"""

from __future__ import annotations

import json
import os
import sqlite3
import tempfile
import time
from pathlib import Path

#: Results replayed by :func:`_replay` (in-process, keyed by object and seed).
_REPLAY: dict = {}


def _generate(db: Path, seeds: int, *, workers: int = 1, ray=None, task=None) -> dict:
    from synergrasp.executors import ExecutorSettings
    from synergrasp.generate import PRELOAD, GenerateSettings, generate, plan_task, resolve_objects, resolve_synergies

    settings = GenerateSettings(seeds=seeds, compute=ExecutorSettings(workers=workers, ray=ray, preload=PRELOAD))
    report = generate(resolve_objects(["ball", "cylinder"]), resolve_synergies(None, db), db, settings, task=task or plan_task)
    wall = report.elapsed_s - report.start_s
    return {"done": report.count("done"), "failed": report.count("failed"), "wall_s": wall, "start_s": report.start_s,
            "plans_per_min": 60.0 * report.count("done") / wall}


def _rows(db: Path) -> list[tuple]:
    """(object, seed, status, plan, execution report) with their wall-clock timings left out."""
    def strip(text):
        if text is None:
            return None
        data = json.loads(text)
        data.pop("timings", None)
        return json.dumps(data, sort_keys=True)

    with sqlite3.connect(db) as conn:
        return [(o, s, st, strip(p), strip(e)) for o, s, st, p, e in
                conn.execute("SELECT object, seed, status, plan, execution FROM plans ORDER BY object, seed")]


def _replay(obj, synergies, seed, iterations, execute) -> dict:
    return _REPLAY[(obj.name, seed)]


def _driver_ms(source: Path, target: Path, seeds: int) -> float:
    """The driver's time per row, the 1-worker run's results replayed in this process."""
    from synergrasp.robot.report import ExecutionReport
    from synergrasp.synthesis.plan import GraspPlan

    with sqlite3.connect(source) as conn:
        for name, seed, plan, execution, plan_s, execute_s in conn.execute(
                "SELECT object, seed, plan, execution, plan_s, execute_s FROM plans WHERE status = 'done'"):
            _REPLAY[(name, seed)] = {"plan": GraspPlan.from_dict(json.loads(plan)),
                                     "execution": ExecutionReport.from_dict(json.loads(execution)) if execution else None,
                                     "plan_s": plan_s, "execute_s": execute_s, "worker": "replay"}
    run = _generate(target, seeds, task=_replay)
    _REPLAY.clear()
    return 1e3 * run["wall_s"] / max(run["done"], 1)


def _task_s(db: Path) -> float:
    with sqlite3.connect(db) as conn:
        return float(conn.execute("SELECT avg(plan_s + coalesce(execute_s, 0)) FROM plans WHERE status = 'done'").fetchone()[0])


def _ingest(paths: list[Path], db: Path, **settings) -> dict:
    from synergrasp.database.ingest import IngestSettings, ingest

    report = ingest(paths, db, settings=IngestSettings(**settings))
    wall = report.elapsed_s - report.start_s
    return {"done": report.count("done"), "wall_s": wall, "start_s": report.start_s,
            "sessions_per_min": 60.0 * report.count("done") / wall}


def run(quick: bool = False) -> dict:
    from synergrasp.bench.ingest import _sessions
    from synergrasp.raycluster import RaySettings

    seeds = 1 if quick else 6  # 12 tasks: enough that 2 workers' makespans are not one task's luck
    ray = RaySettings("local", num_cpus=2)
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="synergrasp-bench-scale-") as tmp:
        folder = Path(tmp)
        one = _generate(folder / "one.sqlite", seeds, workers=1)
        two = _generate(folder / "two.sqlite", seeds, workers=2)
        on_ray = _generate(folder / "ray.sqlite", seeds, ray=ray)
        rows = [_rows(folder / f"{n}.sqlite") for n in ("one", "two", "ray")]
        same = rows[0] == rows[1] == rows[2] and len(rows[0]) == 2 * seeds
        reports = [json.loads(r[4]) for r in rows[0] if r[4]]
        lifted, held = sum(r["lifted"] for r in reports), sum(r.get("held", False) for r in reports)
        task_s = {n: _task_s(folder / f"{n}.sqlite") for n in ("one", "two", "ray")}
        driver_ms = _driver_ms(folder / "one.sqlite", folder / "replay.sqlite", seeds)
        paths = _sessions(folder / "sessions", 4 if quick else 8)
        s_two = _ingest(paths, folder / "s_two.sqlite", workers=2)
        s_ray = _ingest(paths, folder / "s_ray.sqlite", ray=ray)
    overhead = (on_ray["wall_s"] - two["wall_s"]) / two["wall_s"]
    load_after = os.getloadavg()
    cores = 64
    by_cpu = cores * 60.0 / (task_s["one"] * (1.0 + max(overhead, 0.0)))
    by_driver = 60e3 / driver_ms
    projected = min(by_cpu, by_driver)
    return {
        "plans_per_min_1_worker": one["plans_per_min"],
        "plans_per_min_2_workers": two["plans_per_min"],
        "plans_per_min_ray_local": on_ray["plans_per_min"],
        "sessions_per_min_ray_local": s_ray["sessions_per_min"],
        "ray_overhead": overhead,
        "ray_start_s": on_ray["start_s"],
        "ray_overhead_target": 0.10,
        "ray_overhead_met": overhead <= 0.10,
        "sessions_per_min_2_workers": s_two["sessions_per_min"],
        "ray_start_s_ingest": s_ray["start_s"],
        "plans": 2 * seeds,
        "plans_lifted": lifted,
        "plans_held": held,
        "failed": one["failed"] + two["failed"] + on_ray["failed"],
        "same_rows": same,
        "wall_s": {"1_worker": one["wall_s"], "2_workers": two["wall_s"], "ray_local": on_ray["wall_s"]},
        "task_s_mean": task_s["one"],
        # the workers' own seconds per task under each executor: an overhead that shows here is the
        # workers computing slower (threads, load), not the executor's scheduling
        "task_s_mean_by_executor": {"1_worker": task_s["one"], "2_workers": task_s["two"], "ray_local": task_s["ray"]},
        "driver_ms_per_plan": driver_ms,
        "projection_64_cores": {
            "label": "projection, not a measurement",
            "plans_per_min": projected,
            "limited_by": "cpu" if by_cpu <= by_driver else "driver",
            "cpu_bound_plans_per_min": by_cpu,
            "driver_bound_plans_per_min": by_driver,
            "days_per_million_plans": 1e6 / projected / 1440.0,
            "assumes": "64 workers each at this machine's measured per-task cost (plan + MuJoCo execution), "
                       "Ray's overhead as measured at 2 workers, one driver committing as measured; "
                       "no network or shared-file-system cost",
        },
        "load_average": {"before": [round(v, 2) for v in load_before], "after": [round(v, 2) for v in load_after]},
        "note": ("other jobs loaded the machine (load average over half its cores): rates are lower and noisier than on an idle one"
                 if max(load_before[0], load_after[0]) > 0.5 * (os.cpu_count() or 1) else "the machine was otherwise idle"),
        "bench_s": time.perf_counter() - t0,
    }
