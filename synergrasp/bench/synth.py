"""``synergrasp bench synth``: grasp synthesis speed and quality against its peers.

Ball and cylinder at their default placements, the package's default synergies, several seeds each.
Every method searches the same 8 variables within the same Table I bounds with the same Q (eq. 2)
and the same collision rules; for the peers a colliding candidate costs a fixed penalty.

- ours: one compiled sequential chain of 1000 iterations + closing, as ``synergrasp synthesize``
  runs it (:func:`synergrasp.synthesis.planner.plan`), with its success-aware final choice (the
  closing of up to ``max_closings`` kept states counts in the plan time; the ε evaluations of the
  choice are timed apart, ``median_epsilon_ms``, and together, ``median_total_ms_per_plan``). When
  no state of the chain holds, the planner anneals further chains (``restarts``); the plan time
  covers them all, ``median_ms_per_chain`` is the same per chain annealed.
  Times are this thread's CPU time (one core, robust to other load on the machine); JIT
  compilation (a warm-up plan) is timed apart. ``best_q_only``: the same plans keeping the best-Q
  state whatever its grasp (``max_closings = 1``), what the final choice is measured against.
- scipy's ``dual_annealing`` with ``maxfun`` = 1000 evaluations, ``no_local_search=True`` (the key
  ratio), with its local search (``dual_annealing_local``), and with as many calls as our chain made
  collision checks (its 1000 Q evaluations plus its colliding draws, ``dual_annealing_equal_checks``).
- a GraspIt!-style schedule: T₀ = 1e6, c = 7, D = 8, energies × 1e-6, 40,000 steps, same neighbours.
- batched: 16 chains of 400 iterations in lock-step (numpy bookkeeping, one compiled proposal call
  over all chains per iteration), best chain reported.
- ``case_one_4cm``: the same sequential plans with the Case 1 hand–object distance of 4 cm
  (``PlannerSettings.distance_m = 0.04``, the former default; the default is Table I's whole x
  interval): success rate, median Q and time, to show what the whole interval buys.

- ``mesh``: the mesh set of synergrasp/bench/meshes.py (12 procedural shapes 6–12 cm, convex and
  not, 4 of them open): per mesh the distance field's build time and its largest error within 1 cm
  of the surface, the first plan on the unseen mesh (field included) and plans with it cached.

- ``held_rate`` and ``lift_success_rate``: the planner's own choice executed in MuJoCo from the reach's
  end (bench/held.py) over the 7 catalogue objects × seeds 0–9 (quick: ball and cylinder, seed 0):
  held = lifted and through the disturbance test, as everywhere; details under ``held``.

Success (``success_rate``, per object ``per_object``): the plan is collision-free and its final
choice holds (selection.py: a palm grasp, or ≥ 3 contacts with the thumb opposing and ε > 0), what
the planner itself predicts. ``force_closure_rate`` is the former, stricter figure: collision-free,
≥ 3 contacts and ε > 0, whatever the kind of grasp; with the robot's lift (``bench robot``) as the
judge it predicts poorly (selection.py), which is why the planner no longer requires it.
"""

from __future__ import annotations

import time

import numpy as np

from synergrasp.synthesis.annealing import AnnealSettings, anneal, anneal_batched
from synergrasp.synthesis.objects import catalogue_scene
from synergrasp.synthesis.planner import PlannerSettings, build_problem, load_synergies, plan

OBJECTS = ("ball", "cylinder")
PENALTY = 100.0  # Q of a colliding candidate for the peers (above any collision-free Q in the bounds)
GRASPIT = AnnealSettings(iterations=40_000, fixed_t0=1e6, cooling_c=7.0, dimension=8, energy_scale=1e-6)
#: The batched mode: 16 chains of 400 iterations each (the schedule adapts c to N), lock-step.
BATCH_CHAINS = 16
BATCH_ITERATIONS = 400


def _cpu_ms(fn):
    c = time.thread_time()
    out = fn()
    return out, 1e3 * (time.thread_time() - c)


def _success(p) -> bool:
    return bool(p.collision_free and p.selection["holds"])


def _force_closure(p) -> bool:
    return bool(p.collision_free and p.contacts >= 3 and p.epsilon > 0)


def run(quick: bool = False) -> dict:
    from scipy.optimize import dual_annealing

    seeds = range(4 if quick else 20)
    peer_seeds = range(3 if quick else 10)
    syn = load_synergies()
    warm = {}
    _, warm["jit_warmup_ms"] = _cpu_ms(lambda: plan(catalogue_scene("ball"), syn, PlannerSettings.flat(iterations=50)))
    rows = {k: [] for k in ("ms", "ms_chain", "wall_ms", "q", "ok", "fc", "eps_ms", "draws", "rank", "holds", "closings", "chains", "ok_best_q",
                            "q_best_q")}
    per_object = {}
    da_q, dal_q, dae_q, gr_q, gr_ms, ba_q, ba_ms, ours_q_peer = ([] for _ in range(8))
    for name in OBJECTS:
        scene = catalogue_scene(name)
        obj = {"q": [], "ok": [], "fc": [], "palm": [], "ok_best_q": []}
        for seed in seeds:
            p, _ = _cpu_ms(lambda: plan(scene, syn, PlannerSettings(seed=seed)))
            t = p.timings
            rows["ms"].append(t["anneal_cpu_ms"] + t["closing_cpu_ms"])
            rows["ms_chain"].append(rows["ms"][-1] / p.selection["chains"])
            rows["wall_ms"].append(t["anneal_ms"] + t["closing_ms"])
            rows["eps_ms"].append(t["epsilon_cpu_ms"])
            rows["q"].append(p.quality)
            rows["draws"].append(p.settings["collision_draws"])
            rows["ok"].append(_success(p))
            rows["fc"].append(_force_closure(p))
            sel = p.selection
            rows["rank"].append(sel["rank"])
            rows["holds"].append(sel["holds"])
            rows["closings"].append(sel["closings"])
            rows["chains"].append(sel["chains"])
            obj["q"].append(p.quality)
            obj["ok"].append(_success(p))
            obj["fc"].append(_force_closure(p))
            obj["palm"].append(sel["kind"] == "palm")
            only = plan(scene, syn, PlannerSettings.flat(seed=seed, max_closings=1, restarts=0))
            rows["ok_best_q"].append(_success(only))
            rows["q_best_q"].append(only.quality)
            obj["ok_best_q"].append(_success(only))
        per_object[name] = {"median_q": float(np.median(obj["q"])), "success_rate": float(np.mean(obj["ok"])),
                            "force_closure_rate": float(np.mean(obj["fc"])), "palm_grasp_rate": float(np.mean(obj["palm"])),
                            "success_rate_best_q_only": float(np.mean(obj["ok_best_q"]))}

        problem, _ = build_problem(scene, syn, PlannerSettings())
        lo, hi = problem.bounds.lower, problem.bounds.upper

        def cost(x):
            q = problem.costs(x)[0]
            return float(q) if np.isfinite(q) else PENALTY

        for seed in peer_seeds:
            ours = anneal(problem, AnnealSettings(), seed=seed)
            ours_q_peer.append(ours.q)
            r = dual_annealing(cost, list(zip(lo, hi)), maxfun=1000 + ours.collision_draws, no_local_search=True, seed=seed,
                               x0=problem.x0)
            dae_q.append(r.fun)
            r = dual_annealing(cost, list(zip(lo, hi)), maxfun=1000, no_local_search=True, seed=seed, x0=problem.x0)
            da_q.append(r.fun)
            r = dual_annealing(cost, list(zip(lo, hi)), maxfun=1000, seed=seed, x0=problem.x0)
            dal_q.append(r.fun)
            g, ms = _cpu_ms(lambda: anneal(problem, GRASPIT, seed=seed))
            gr_q.append(g.q)
            gr_ms.append(ms)
            b, ms = _cpu_ms(lambda: anneal_batched(problem, AnnealSettings(iterations=BATCH_ITERATIONS), chains=BATCH_CHAINS, seed=seed))
            ba_q.append(b.q)
            ba_ms.append(ms)
    case_one = {"ms": [], "q": [], "ok": [], "fc": []}
    for name in OBJECTS:
        scene = catalogue_scene(name)
        for seed in seeds:
            p = plan(scene, syn, PlannerSettings(seed=seed, distance_m=0.04))
            case_one["ms"].append(p.timings["anneal_cpu_ms"] + p.timings["closing_cpu_ms"])
            case_one["q"].append(p.quality)
            case_one["ok"].append(_success(p))
            case_one["fc"].append(_force_closure(p))
    ours_peer = float(np.median(ours_q_peer))
    from synergrasp.bench.meshes import mesh_figures

    meshes = mesh_figures(quick)
    from synergrasp.bench.held import CATALOGUE, held_figures

    held = held_figures(("ball", "cylinder") if quick else CATALOGUE, range(1 if quick else 10))
    return {
        "held_rate": held["held_rate"],
        "lift_success_rate": held["lift_success_rate"],
        "median_ms_per_plan": float(np.median(rows["ms"])),
        "median_q": float(np.median(rows["q"])),
        "success_rate": float(np.mean(rows["ok"])),
        "q_ratio_vs_dual_annealing": ours_peer / float(np.median(da_q)),
        "graspit_style": {"median_q": float(np.median(gr_q)), "median_ms": float(np.median(gr_ms))},
        "batched": {"median_q": float(np.median(ba_q)), "median_ms": float(np.median(ba_ms)), "chains": BATCH_CHAINS,
                    "iterations": BATCH_ITERATIONS},
        "q_spread": {"p10": float(np.percentile(rows["q"], 10)), "p90": float(np.percentile(rows["q"], 90))},
        "median_wall_ms_per_plan": float(np.median(rows["wall_ms"])),
        "median_ms_per_chain": float(np.median(rows["ms_chain"])),
        "median_epsilon_ms": float(np.median(rows["eps_ms"])),
        "median_total_ms_per_plan": float(np.median(np.add(rows["ms"], rows["eps_ms"]))),
        # the final choice: how often a kept state held, which one (0: the best Q), states closed
        "force_closure_rate": float(np.mean(rows["fc"])),
        # the planner's own prediction that its choice holds (not a simulated hold: ``held_rate``)
        "selection": {"predicted_hold_rate": float(np.mean(rows["holds"])), "mean_rank": float(np.mean(rows["rank"])),
                      "mean_closings": float(np.mean(rows["closings"])), "mean_chains": float(np.mean(rows["chains"]))},
        "best_q_only": {"success_rate": float(np.mean(rows["ok_best_q"])), "median_q": float(np.median(rows["q_best_q"]))},
        # besides its 1000 Q evaluations a chain draws this many colliding neighbours (collision check only)
        "median_collision_draws_per_plan": float(np.median(rows["draws"])),
        "dual_annealing": {"median_q": float(np.median(da_q)), "maxfun": 1000},
        # the same but granting dual_annealing as many calls as our chain made collision checks
        "dual_annealing_equal_checks": {"median_q": float(np.median(dae_q)), "q_ratio": ours_peer / float(np.median(dae_q))},
        "dual_annealing_local": {"median_q": float(np.median(dal_q)), "q_ratio": ours_peer / float(np.median(dal_q))},
        "peer_runs_ours_median_q": ours_peer,
        "per_object": per_object,
        "case_one_4cm": {"distance_m": 0.04, "success_rate": float(np.mean(case_one["ok"])),
                         "force_closure_rate": float(np.mean(case_one["fc"])),
                         "median_q": float(np.median(case_one["q"])), "median_ms_per_plan": float(np.median(case_one["ms"])),
                         "per_object_success": {n: float(np.mean(case_one["ok"][i * len(seeds):(i + 1) * len(seeds)]))
                                                for i, n in enumerate(OBJECTS)}},
        "seeds": len(seeds),
        "peer_seeds": len(peer_seeds),
        # our mesh set (bench/meshes.py): distance-field build and accuracy, plans with the field cached
        "mesh": meshes,
        "held": {k: v for k, v in held.items() if k not in ("held_rate", "lift_success_rate")},
        **warm,
    }
