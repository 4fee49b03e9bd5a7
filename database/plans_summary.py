"""The plans table (``synergrasp generate``) summarised per synergy set × object: plans found, held
in the simulation, time per plan, and why each miss missed.

A row of the plans table is one (object, synergy set, seed, settings). Per group:

- ``plans``: rows; ``found``: rows with a plan (status done); ``pending``: rows still being
  computed (status processing), neither found nor missed; the others failed with the planner's or
  the robot's one-line reason;
- ``executed``, ``lifted``, ``held``: of the found plans, run on the simulated robot, lifted, and
  lifted *and* through the disturbance test (``held``; null while a report has no disturbance
  record); ``held_rate`` is held / plans (a plan not found is not held);
- ``median_plan_s`` (and ``max_plan_s``): the worker's wall time to plan, execution excluded;
- ``misses``: reason → count, for every row that did not hold: ``no plan: …`` (the first words
  of its error), ``unphysical: …``, ``not lifted`` and ``disturbance failed at <axis>`` (the first axis
  the held object left, moved or turned beyond the test's limits).
"""

from __future__ import annotations

import json
from collections import Counter

import numpy as np

from synergrasp.database.store import GraspDatabase


def _gist(text: str) -> str:
    """A one-line reason's first clause (before its details: a colon, semicolon or bracket)."""
    for mark in (":", ";", " ("):
        text = text.split(mark)[0]
    return text.strip()


def _miss_reason(status: str, error: str | None, execution: dict | None, disturbance: dict | None) -> str | None:
    """Why one row did not hold (None: it held, or was not executed)."""
    if status != "done":
        return f"no plan: {_gist(error or status)}"
    if execution is None:
        return None
    if execution.get("sim_ok") is False:
        return f"unphysical: {_gist(execution.get('sim_problem') or '')}"
    if not execution.get("lifted"):
        return "not lifted"
    if disturbance is None:
        return None
    if not disturbance.get("passed"):
        failed = [a["axis"] for a in disturbance.get("per_axis", []) if not a.get("passed")]
        return f"disturbance failed at {failed[0]}" if failed else "disturbance failed"
    return None


def plans_summary(db: GraspDatabase) -> list[dict]:
    """One record per (synergy source, object) of the plans table (module docstring), in table order."""
    table = db.read_sql("SELECT synergy_source, object, seed, status, error, executed, lifted, held, plan_s, "
                        "execution, disturbance FROM plans ORDER BY id")
    groups: dict[tuple[str, str], dict] = {}
    for row in table.itertuples(index=False):
        g = groups.setdefault((row.synergy_source, row.object), {
            "synergies": row.synergy_source, "object": row.object, "plans": 0, "found": 0, "executed": 0,
            "lifted": 0, "held": 0, "held_known": 0, "pending": 0, "plan_s": [], "misses": Counter(), "seeds": []})
        g["plans"] += 1
        g["seeds"].append(int(row.seed))
        if row.status == "processing":
            g["pending"] += 1
            continue
        execution = json.loads(row.execution) if isinstance(row.execution, str) else None
        disturbance = json.loads(row.disturbance) if isinstance(row.disturbance, str) else None
        if row.status == "done":
            g["found"] += 1
            g["plan_s"].append(float(row.plan_s))
            g["executed"] += int(execution is not None)
            g["lifted"] += int(bool(row.lifted))
            g["held"] += int(row.held == 1)
            g["held_known"] += int(row.held == 1 or row.held == 0)
        reason = _miss_reason(row.status, row.error, execution, disturbance)
        if reason:
            g["misses"][reason] += 1
    out = []
    for g in groups.values():
        times = np.asarray(g.pop("plan_s"))
        known = g.pop("held_known")
        out.append({**g, "held": g["held"] if known else None,
                    "held_rate": g["held"] / g["plans"] if known else None,
                    "median_plan_s": float(np.median(times)) if times.size else None,
                    "max_plan_s": float(times.max()) if times.size else None,
                    "misses": dict(g["misses"].most_common()), "seeds": sorted(set(g["seeds"]))})
    return out


def source_totals(records: list[dict]) -> list[dict]:
    """The records of :func:`plans_summary` summed per synergy source, over its objects."""
    totals: dict[str, dict] = {}
    for r in records:
        t = totals.setdefault(r["synergies"], {"synergies": r["synergies"], "objects": [], "plans": 0, "found": 0,
                                               "executed": 0, "lifted": 0, "pending": 0, "held": None,
                                               "misses": Counter()})
        t["objects"].append(r["object"])
        for key in ("plans", "found", "executed", "lifted", "pending"):
            t[key] += r[key]
        if r["held"] is not None:
            t["held"] = (t["held"] or 0) + r["held"]
        t["misses"].update(r["misses"])
    return [{**t, "held_rate": None if t["held"] is None else t["held"] / t["plans"],
             "misses": dict(t["misses"].most_common())} for t in totals.values()]
