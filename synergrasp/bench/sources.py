"""``synergrasp bench sources``: synthesis on each synergy source, the planner's own choice held in MuJoCo.

Each source's robot-space set is built through the routes the README shows a user (kinematic
retargeting, the default mapping, everywhere):

- ``west_hogan``: the West–Hogan CyberGlove grasps (``db import-glove --format west-hogan``, 140
  grasps of 7 subjects × 5 objects × 4 repetitions) and the PCA of all of them, pooled (``synergies``);
- ``syngrasp_santello``: SynGrasp's Santello S and qm (``db import-synergies --format syngrasp -o``);
- ``graspit_human_eigen`` and ``graspit_cgdb``: GraspIt!'s human eigengrasp XML files
  (``db import-synergies --format graspit -o``, one robot set per file);
- ``generated_study``: the demo's study (2 subjects × ball, cylinder, box × power, tridigital,
  lateral, random seed 0: 18 generated sessions) ingested (detect, track, grasp) and its PCA;
- ``shipped``: the package's default set (what ``synthesize`` uses without ``--synergies``).

A source whose files are absent (../shared/reference in a fresh clone) is skipped with a note.

Then each object × random seed is planned with the planner's defaults (``synthesize`` without
``--verify``: its own choice) and that plan executed in MuJoCo from the reach's end as
``bench robot --study hold`` does (bench/held.py: approach, closing, envelop, lift, hold and the
disturbance test; the reach planned and checked, not simulated). Per source × object:

- ``plans``, ``found`` (a plan returned; target: all), ``lifted``, ``held`` (lifted and through the
  disturbance test; target ≥ 90 % of the source's plans, a plan not found is not held);
- ``median_plan_s`` / ``median_plan_cpu_s``: wall / process CPU time of one plan (execution excluded);
- ``misses``: why each plan that did not hold missed (``no plan: …``, ``refused: …``,
  ``unphysical: …``, ``not lifted``, ``disturbance failed at <axis>``), reason → count;
- ``links_planned_not_touched`` / ``links_touched_not_planned``: over the executed plans that did
  not hold, how often each contact link the planner's closing predicted was not touched in the
  simulation, and each link only the simulation touched (which fingers the grasp lost or gained);
- per source, the same summed over its objects, with ``all_found``, ``held_target_met`` and the
  set's ``self_collision_fraction`` (the share of its amplitude box where the hand collides with
  itself: robot_hand/free_region.py, the map the planner draws from; the shipped file stores none).
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from synergrasp.bench.retarget import REFERENCE

SOURCES = ("west_hogan", "syngrasp_santello", "graspit_human_eigen", "graspit_cgdb", "generated_study", "shipped")
OBJECTS = ("ball", "cylinder", "box")
#: The share of a source's plans that must hold (issue 13).
HELD_TARGET = 0.9
#: The demo's study (synergrasp/demo.py's defaults): subjects, objects, grasp types, trials, random seed.
STUDY = (2, ("ball", "cylinder", "box"), ("power", "tridigital", "lateral"), 1, 0)


def _pca_set(db_path: Path, out: Path):
    """``synergrasp synergies --db DB -o OUT`` on every grasp of the database, read back as ``synthesize --synergies`` does."""
    from synergrasp.database.pca import extract_synergies, store_synergies
    from synergrasp.database.store import GraspDatabase
    from synergrasp.synthesis.planner import load_synergies

    with GraspDatabase(db_path) as db:
        fit, grasps = extract_synergies(db)
        store_synergies(db, fit, grasps["id"].astype(int).tolist(), out)
    return load_synergies(out)


def _west_hogan(folder: Path, reference: Path):
    from synergrasp.database.glove import import_glove
    from synergrasp.database.store import GraspDatabase

    raw = reference / "handdata" / "west_hogan_cyberglove" / "X_R2G_SUBJECTbyOBJECT_raw.mat"
    if not raw.is_file():
        return None
    with GraspDatabase(folder / "wh.sqlite") as db:
        import_glove(db, raw, "west-hogan")
    return _pca_set(folder / "wh.sqlite", folder / "wh.json")


def _published(folder: Path, reference: Path, files: tuple[str, ...], fmt: str, out: str) -> dict:
    """``db import-synergies FILES --format FMT -o OUT``: {file stem: the robot set written}, {} without the files."""
    from synergrasp.database.published import import_synergies
    from synergrasp.database.store import GraspDatabase
    from synergrasp.synthesis.planner import load_synergies

    paths = [reference / "synergies" / f for f in files]
    if not all(p.is_file() for p in paths):
        return {}
    with GraspDatabase(folder / "published.sqlite") as db:
        records = import_synergies(db, paths, fmt, out=folder / out)
    return {r["name"]: load_synergies(r["out"]) for r in records}


def _generated_study(folder: Path, quick: bool):
    """The demo's study generated, ingested and its PCA (quick: one subject, ball and cylinder, short sessions)."""
    from synergrasp.database.ingest import ingest
    from synergrasp.datasets.generator import GeneratorSettings, iter_generate, study_specs

    subjects, objects, grasps, trials, seed = STUDY
    generator = None
    if quick:   # the demo's --quick study
        subjects, objects = 1, ("ball", "cylinder")
        generator = GeneratorSettings(calibration_s=1.0, reach_s=1.0, close_s=0.5, hold_s=1.0)
    sessions = iter_generate(study_specs(subjects, list(objects), list(grasps), trials, seed), folder / "sessions", generator)
    ingest([s.mcap for s in sessions], folder / "study.sqlite")
    return _pca_set(folder / "study.sqlite", folder / "study.json")


def source_sets(folder: Path, reference: Path = REFERENCE, sources=SOURCES, quick: bool = False) -> tuple[dict, dict]:
    """({source: robot-space Synergies}, {source: why it was skipped}) for ``sources``, built in ``folder``."""
    from synergrasp.synthesis.planner import load_synergies

    sets, skipped = {}, {}
    if "west_hogan" in sources:
        sets["west_hogan"] = _west_hogan(folder, reference)
    if "syngrasp_santello" in sources:
        santello = _published(folder, reference, ("syngrasp_santello_S.mat", "syngrasp_santello_qm.mat"), "syngrasp",
                              "santello.json")
        sets["syngrasp_santello"] = next(iter(santello.values()), None)
    if {"graspit_human_eigen", "graspit_cgdb"} & set(sources):
        eigen = _published(folder, reference, ("graspit_human_eigen.xml", "graspit_human_eigen_cgdb.xml"), "graspit",
                           "eigen.json")
        for name, stem in (("graspit_human_eigen", "graspit_human_eigen"), ("graspit_cgdb", "graspit_human_eigen_cgdb")):
            if name in sources:
                sets[name] = eigen.get(stem)
    if "generated_study" in sources:
        sets["generated_study"] = _generated_study(folder, quick)
    if "shipped" in sources:
        sets["shipped"] = load_synergies()
    for name in [n for n, s in sets.items() if s is None]:
        del sets[name]
        skipped[name] = f"its files are not in {reference}"
    return {n: sets[n] for n in sources if n in sets}, skipped


def _reason(row: dict) -> str | None:
    """Why a row's plan did not hold (None: it held)."""
    if row["held"]:
        return None
    for key, label in (("error", "no plan"), ("refused", "refused"), ("sim_problem", "unphysical")):
        if row.get(key):   # its first clause, without the measured depth, so that like misses count together
            return f"{label}: {re.sub(r' of -?[0-9.]+ mm', '', row[key].split(':')[0].split(' (')[0]).strip()}"
    if not row["lifted"]:
        return "not lifted"
    return f"disturbance failed at {row['failed_axes'][0]}" if row.get("failed_axes") else "disturbance failed"


def _case(scene, synergies, obj: str, seed: int, execute_settings) -> dict:
    """One plan of the planner's own choice, timed, and its execution (bench/held.py's run_plan)."""
    from synergrasp.bench.held import run_plan
    from synergrasp.errors import SynergraspError
    from synergrasp.synthesis.planner import PlannerSettings, plan

    wall, cpu = time.perf_counter(), time.process_time()
    try:
        p = plan(scene, synergies, PlannerSettings(seed=seed))
    except SynergraspError as exc:
        return {"object": obj, "seed": seed, "found": False, "held": False, "lifted": False, "error": str(exc),
                "plan_s": time.perf_counter() - wall, "plan_cpu_s": time.process_time() - cpu}
    row = {"object": obj, "seed": seed, "found": True, "plan_s": time.perf_counter() - wall,
           "plan_cpu_s": time.process_time() - cpu, "quality": p.quality, "grasp_type": p.grasp_type,
           "planned_links": sorted({c["link"] for c in p.closed_contacts})}
    return row | run_plan(p, execute_settings)


def _summary(rows: list[dict]) -> dict:
    """Counts, plan times, misses and the lost and gained contact links of ``rows``."""
    found = [r for r in rows if r["found"]]
    lost = [r["divergence"] for r in rows if "divergence" in r and not r["held"]]
    held = sum(r["held"] for r in rows)
    return {
        "plans": len(rows), "found": len(found), "lifted": sum(r["lifted"] for r in rows), "held": held,
        "held_rate": held / len(rows) if rows else float("nan"),
        "median_plan_s": float(np.median([r["plan_s"] for r in found])) if found else None,
        "median_plan_cpu_s": float(np.median([r["plan_cpu_s"] for r in found])) if found else None,
        "misses": dict(Counter(m for m in map(_reason, rows) if m).most_common()),
        "links_planned_not_touched": dict(Counter(k for d in lost for k in d["links_planned_only"]).most_common()),
        "links_touched_not_planned": dict(Counter(k for d in lost for k in d["links_sim_only"]).most_common()),
    }


def sources_table(sets: dict, objects=OBJECTS, seeds=range(10)) -> dict:
    """Per source × object and per source (:func:`_summary`), with one row per plan."""
    from synergrasp.robot.execute import ExecuteSettings
    from synergrasp.robot_hand.free_region import free_region
    from synergrasp.synthesis.objects import catalogue_scene

    settings, table, rows = ExecuteSettings(skip_reach=True), {}, {}
    for name, synergies in sets.items():
        rows[name] = [_case(catalogue_scene(obj), synergies, obj, int(seed), settings) for obj in objects for seed in seeds]
        per_object = {obj: _summary([r for r in rows[name] if r["object"] == obj]) for obj in objects}
        total = _summary(rows[name])
        table[name] = {**total, "all_found": total["found"] == total["plans"],
                       "held_target_met": total["held_rate"] >= HELD_TARGET,
                       "self_collision_fraction": free_region(synergies).fraction, "per_object": per_object}
    return {"table": table, "rows": rows}


def run(quick: bool = False, reference: Path = REFERENCE, sources=SOURCES) -> dict:
    """The table over ``sources`` (quick: the ball and random seed 0 only, the quick generated study)."""
    from synergrasp.synthesis.objects import catalogue_scene
    from synergrasp.synthesis.planner import load_synergies, plan

    objects, seeds = (("ball",), range(1)) if quick else (OBJECTS, range(10))
    start, load_start = time.perf_counter(), os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        sets, skipped = source_sets(Path(tmp), Path(reference), sources, quick)
        built_s = time.perf_counter() - start
        plan(catalogue_scene("ball"), load_synergies())   # JIT compilation, out of the first plan's time
        figures = sources_table(sets, objects, seeds)
    table = figures["table"]
    return {
        "sources": list(table), "skipped": skipped, "objects": list(objects), "seeds": [int(s) for s in seeds],
        "held_rate": {n: t["held_rate"] for n, t in table.items()},
        "found_rate": {n: t["found"] / t["plans"] for n, t in table.items()},
        "held_target": HELD_TARGET, "held_target_met": {n: t["held_target_met"] for n, t in table.items()},
        "all_found": {n: t["all_found"] for n, t in table.items()},
        "median_plan_s": {n: t["median_plan_s"] for n, t in table.items()},
        "table": table, "rows": figures["rows"],
        "sets_built_s": built_s, "wall_s": time.perf_counter() - start,
        "load_average_start": list(load_start), "load_average_end": list(os.getloadavg()),
    }
