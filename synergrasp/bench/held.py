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
  ≥ 1, against its simulated outcome: precision = predicted and held / predicted, recall =
  predicted and held / held.
"""

from __future__ import annotations

import numpy as np

#: The catalogue objects of the held-rate target (issue 15).
CATALOGUE = ("ball", "cylinder", "box", "can", "bottle", "tennis_ball", "cube")


def _run(plan, settings) -> dict:
    """One plan executed: {held, lifted, sim_ok, refused, wrist_error_mm, clik_error_mm, failed_axes}."""
    from synergrasp.errors import SynergraspError
    from synergrasp.robot.execute import execute

    try:
        r = execute(plan, settings)
    except SynergraspError as exc:
        return {"held": False, "lifted": False, "sim_ok": True, "refused": str(exc)}
    return {"held": bool(r.held), "lifted": bool(r.lifted), "sim_ok": bool(r.sim_ok), "sim_problem": r.sim_problem,
            "wrist_error_mm": 1e3 * r.wrist_position_error_m, "clik_error_mm": 1e3 * r.clik_final_position_error_m,
            "failed_axes": [a["axis"] for a in r.disturbance["per_axis"] if not a["passed"]]}


def _cases(objects, seeds, mesh_folder, planning):
    """(object, seed, plans) for each object and seed: ``planning(scene, synergies, PlannerSettings, seed)``'s."""
    from synergrasp.synthesis.objects import load_scene
    from synergrasp.synthesis.planner import PlannerSettings, load_synergies

    syn = load_synergies()
    for name in objects:
        scene = load_scene(str(mesh_folder / f"{name}.stl") if mesh_folder is not None else name)
        for seed in seeds:
            yield name, seed, planning(scene, syn, PlannerSettings, seed)


def held_figures(objects=CATALOGUE, seeds=range(10), rank: str = "hold", mesh_folder=None) -> dict:
    """The planner's own choice (``PlannerSettings(seed, rank)``) per object and seed, executed:
    held_rate, lift_success_rate, the worst wrist errors (mm), one row per plan. ``mesh_folder``: the
    objects are that folder's NAME.stl meshes."""
    from synergrasp.robot.execute import ExecuteSettings
    from synergrasp.synthesis.planner import plan

    settings, rows = ExecuteSettings(skip_reach=True), []
    for name, seed, p in _cases(objects, seeds, mesh_folder,
                                lambda scene, syn, ps, seed: plan(scene, syn, ps.flat(seed=seed, rank=rank))):
        rows.append({"object": name, "seed": seed, "margin": p.hold_margin, "holds": p.selection["holds"],
                     **_run(p, settings)})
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
        "rank": rank, "seeds": [int(s) for s in seeds], "rows": rows,
    }


def predictor_figures(objects=CATALOGUE, seeds=(100, 101), mesh_folder=None) -> dict:
    """The hold predictor against simulation over every closed candidate of each plan's first chain."""
    from synergrasp.robot.execute import ExecuteSettings
    from synergrasp.synthesis.planner import candidates

    settings, rows = ExecuteSettings(skip_reach=True), []
    for name, seed, every in _cases(objects, seeds, mesh_folder, lambda scene, syn, ps, seed: list(
            candidates(scene, syn, ps.flat(seed=seed, rank="hold"), every=True))):
        for p in every:
            rows.append({"object": name, "seed": seed, "rank": p.selection["rank"], "margin": p.hold_margin,
                         "predicted": bool(p.selection["holds"]), "contacts": p.contacts, **_run(p, settings)})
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
