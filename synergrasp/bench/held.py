"""Held in simulation: the planner's own choice and the hold predictor against MuJoCo's outcomes.

"Held" always means: executed in MuJoCo (robot/execute.py), the object lifted and then through the
disturbance test (m·g along ±x, ±y, ±z for 1 s each, moving < 2 cm and turning < 15° in the hand).
Every execution here starts at the reach's end (``ExecuteSettings.skip_reach``: the reach is planned
and checked, not simulated; approach, closing, envelop, lift, hold and the test are), so the wrist
error reported is the simulated wrist against the plan's at the end of the approach, and the CLIK
error the reach's planned end against the plan. An unphysical run (``sim_ok`` false) and a refused
plan count as not held.

- :func:`held_figures`: the planner's own choice (no ``--verify``) per object and seed;
- :func:`predictor_figures`: every closed candidate of a plan's first chain (16 per plan,
  ``candidates(..., every=True)``), predicted to hold when its hold margin (synthesis/hold.py) is
  ≥ 1, against its simulated outcome (the candidates of a plan rolled out together,
  robot/rollout.py): precision = predicted and held / predicted, recall = predicted and held / held.
"""

from __future__ import annotations

import numpy as np

#: The catalogue objects of the held-rate target (issue 15).
CATALOGUE = ("ball", "cylinder", "box", "can", "bottle", "tennis_ball", "cube")


#: A plan's contact link (synthesis/closing.py) -> the simulation's geom (robot/mjcf.py).
SIM_LINK = {"proximal": "mcp_link", "medial": "pip_link", "distal": "dip_link"}


def sim_link(name: str) -> str:
    """The MuJoCo geom of a planned contact's link: ``index_distal`` -> ``index_dip_link``, ``palm`` -> ``palm_box``."""
    if name == "palm":
        return "palm_box"
    finger, part = name.split("_")
    return f"{finger}_{SIM_LINK[part]}"


def closing_divergence(plan, report) -> dict:
    """How the simulated closing differs from the planned one, for one plan and its execution report
    (at the end of closing and the envelop, before the lift): the flexion joints' largest and mean
    |simulated − planned| (rad), the planned contact links the simulation touched with, those it
    did not, the links only it touched, the links' overlap (Jaccard: shared / either), how far the
    object moved before the lift (mm), the envelop's wrist travel (mm), the share of the object's
    support load (table, stand) in its contacts' normal forces, and what the closing and then the
    envelop added to the support's load (N; the report's ``support_load_n``, the weight at the
    approach's end: what the hand presses into the support)."""
    from synergrasp.robot.hand import JOINT_NAMES

    flex = [n for n in JOINT_NAMES if not n.endswith("_abd")]
    dq = np.array([report.closed_posture[n] - plan.closed[n] for n in flex])
    planned = {sim_link(c["link"]) for c in plan.closed_contacts}
    simulated = set(report.closed_links)
    loads = report.contact_loads_closed or {}
    total = sum(v["normal_n"] for v in loads.values())
    support = sum(v["normal_n"] for k, v in loads.items() if k == "table" or k.startswith("stand"))
    return {"joint_error_max_rad": float(np.abs(dq).max()), "joint_error_mean_rad": float(np.abs(dq).mean()),
            "links_shared": sorted(planned & simulated), "links_planned_only": sorted(planned - simulated),
            "links_sim_only": sorted(simulated - planned),
            "links_jaccard": len(planned & simulated) / len(planned | simulated) if planned | simulated else 1.0,
            "object_moved_mm": 1e3 * float(report.object_moved_before_lift_m),
            "envelop_mm": 1e3 * float(report.envelop_travel_m), "support_load_share": support / total if total > 0 else 0.0,
            **_support_added(report.support_load_n)}


def _support_added(load: dict | None) -> dict:
    """N the closing and the envelop added to the support's load (NaN without the report's ``support_load_n``)."""
    if not load:
        return {"support_added_closing_n": float("nan"), "support_added_envelop_n": float("nan")}
    return {"support_added_closing_n": float(load["closed"] - load["approach"]),
            "support_added_envelop_n": float(load["enveloped"] - load["closed"])}


def run_plan(plan, settings) -> dict:
    """One plan executed: {held, lifted, sim_ok, refused, wrist_error_mm, clik_error_mm, failed_axes,
    divergence (:func:`closing_divergence`)}."""
    from synergrasp.errors import SynergraspError
    from synergrasp.robot.execute import execute

    try:
        r = execute(plan, settings)
    except SynergraspError as exc:
        return {"held": False, "lifted": False, "sim_ok": True, "refused": str(exc)}
    return {"held": bool(r.held), "lifted": bool(r.lifted), "sim_ok": bool(r.sim_ok), "sim_problem": r.sim_problem,
            "wrist_error_mm": 1e3 * r.wrist_position_error_m, "clik_error_mm": 1e3 * r.clik_final_position_error_m,
            "failed_axes": [a["axis"] for a in r.disturbance["per_axis"] if not a["passed"]],
            "divergence": closing_divergence(plan, r)}


def divergence_summary(rows: list[dict]) -> dict:
    """Medians over the executed rows' :func:`closing_divergence` (refused plans left out), and how
    often a planned contact link was not touched in the simulation, with the held and the not held apart."""
    run = [r["divergence"] for r in rows if "divergence" in r]
    if not run:
        return {"plans": 0}
    med = lambda key, sel=run: float(np.median([d[key] for d in sel])) if sel else float("nan")  # noqa: E731
    held = [r["divergence"] for r in rows if "divergence" in r and r["held"]]
    lost = [r["divergence"] for r in rows if "divergence" in r and not r["held"]]
    return {"plans": len(run), **{f"median_{k}": med(k) for k in ("joint_error_max_rad", "joint_error_mean_rad",
                                                                  "links_jaccard", "object_moved_mm", "envelop_mm",
                                                                  "support_load_share", "support_added_closing_n",
                                                                  "support_added_envelop_n")},
            "median_links_jaccard_held": med("links_jaccard", held), "median_links_jaccard_not_held": med("links_jaccard", lost),
            "median_support_load_share_held": med("support_load_share", held),
            "median_support_load_share_not_held": med("support_load_share", lost),
            "plans_missing_a_planned_link": sum(bool(d["links_planned_only"]) for d in run)}


def _cases(objects, seeds, mesh_folder, planning):
    """(object, seed, plans) for each object and seed: ``planning(scene, synergies, PlannerSettings, seed)``'s."""
    from synergrasp.synthesis.objects import load_scene
    from synergrasp.synthesis.planner import PlannerSettings, load_synergies

    syn = load_synergies()
    for name in objects:
        scene = load_scene(str(mesh_folder / f"{name}.stl") if mesh_folder is not None else name)
        for seed in seeds:
            yield name, seed, planning(scene, syn, PlannerSettings, seed)


def held_figures(objects=CATALOGUE, seeds=range(10), rank: str | None = None, mesh_folder=None) -> dict:
    """The planner's own choice (``PlannerSettings(seed, rank)``; rank None: the planner's default,
    the one ``synthesize`` uses) per object and seed, executed: held_rate, lift_success_rate, the
    worst wrist errors (mm), how the simulated closing differed from the planned one
    (``closing_divergence``), one row per plan. ``mesh_folder``: the objects are that folder's NAME.stl meshes."""
    from synergrasp.robot.execute import ExecuteSettings
    from synergrasp.synthesis.planner import plan
    from synergrasp.synthesis.selection import SelectionSettings

    rank = rank or SelectionSettings().rank

    settings, rows = ExecuteSettings(skip_reach=True), []
    for name, seed, p in _cases(objects, seeds, mesh_folder,
                                lambda scene, syn, ps, seed: plan(scene, syn, ps.flat(seed=seed, rank=rank))):
        rows.append({"object": name, "seed": seed, "margin": p.hold_margin, "holds": p.selection["holds"],
                     **run_plan(p, settings)})
    run = [r for r in rows if "refused" not in r]
    return {
        "held_rate": float(np.mean([r["held"] for r in rows])),
        "lift_success_rate": float(np.mean([r["lifted"] for r in rows])),
        "plans": len(rows), "refused": len(rows) - len(run), "unphysical": sum(not r["sim_ok"] for r in rows),
        "refusals": [f"{r['object']} seed {r['seed']}: {r['refused']}" for r in rows if "refused" in r],
        "max_wrist_error_mm": float(max((r["wrist_error_mm"] for r in run), default=float("nan"))),
        "max_clik_error_mm": float(max((r["clik_error_mm"] for r in run), default=float("nan"))),
        "wrist_within_1mm": all(r["wrist_error_mm"] <= 1.0 and r["clik_error_mm"] <= 1.0 for r in run),
        "per_object": {n: float(np.mean([r["held"] for r in rows if r["object"] == n])) for n in objects},
        "closing_divergence": divergence_summary(rows),
        "rank": rank, "seeds": [int(s) for s in seeds], "rows": rows,
    }


def predictor_figures(objects=CATALOGUE, seeds=(100, 101), mesh_folder=None) -> dict:
    """The hold predictor against simulation over every closed candidate of each plan's first chain.
    A plan's candidates are executed together as parallel MuJoCo rollouts from the reach's end
    (robot/rollout.py: the executor's phases, control laws and verdicts, its controllers sampled
    every 5 ms; about a tenth of the executor's CPU time, which makes a few hundred candidates a
    matter of minutes)."""
    from synergrasp.robot.execute import ExecuteSettings
    from synergrasp.robot.rollout import rollout_executions
    from synergrasp.synthesis.planner import candidates

    settings, rows = ExecuteSettings(skip_reach=True), []
    for name, seed, every in _cases(objects, seeds, mesh_folder, lambda scene, syn, ps, seed: list(
            candidates(scene, syn, ps.flat(seed=seed, rank="hold"), every=True))):
        for p, o in zip(every, rollout_executions(every, settings)):
            outcome = ({"held": False, "lifted": False, "sim_ok": True, "refused": o.refused} if o.refused else
                       {"held": bool(o.held), "lifted": bool(o.lifted), "sim_ok": o.sim_problem is None,
                        "sim_problem": o.sim_problem})
            rows.append({"object": name, "seed": seed, "rank": p.selection["rank"], "margin": p.hold_margin,
                         "predicted": bool(p.selection["holds"]), "contacts": p.contacts, **outcome})
    predicted = np.array([r["predicted"] for r in rows], dtype=bool)
    held = np.array([r["held"] for r in rows], dtype=bool)
    both = int((predicted & held).sum())
    return {
        "precision": both / int(predicted.sum()) if predicted.any() else float("nan"),
        "recall": both / int(held.sum()) if held.any() else float("nan"),
        "candidates": len(rows), "predicted": int(predicted.sum()), "held": int(held.sum()),
        "held_rate_all_candidates": float(held.mean()) if len(rows) else float("nan"),
        "seeds": [int(s) for s in seeds], "rows": rows,
    }


def study(quick: bool = False) -> dict:
    """``bench robot --study hold``: the predictor over every closed candidate (tuning seeds 100–101;
    quick: ball and cylinder, seed 100), the planner's own choice on the catalogue (seeds 0–9; quick:
    ball and cylinder, seed 0) and on our mesh set (bench/meshes.py, seeds 0–1; quick: 4 meshes, seed 0)."""
    import tempfile
    from pathlib import Path

    from synergrasp.bench.meshes import mesh_set

    objects = ("ball", "cylinder") if quick else CATALOGUE
    predictor = predictor_figures(objects, (100,) if quick else (100, 101))
    held = held_figures(objects, range(1 if quick else 10))
    with tempfile.TemporaryDirectory() as tmp:
        meshes = [name for name, *_ in mesh_set(Path(tmp))][:4 if quick else None]
        held_meshes = held_figures(meshes, range(1 if quick else 2), mesh_folder=Path(tmp))
    return {
        "hold_predictor": {k: v for k, v in predictor.items() if k != "rows"},
        "held_rate": held["held_rate"], "lift_success_rate": held["lift_success_rate"],
        "held_rate_meshes": held_meshes["held_rate"],
        "held": held, "held_meshes": held_meshes, "predictor_rows": predictor["rows"],
    }
