"""The experiments' report: ``report.md`` (Markdown), ``results.json`` and the plots."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from synergrasp.atomic import atomic_path, write_json
from synergrasp.experiments.plots import write_plots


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
    return f"**{c['verdict']}**"


def _interval(m: dict) -> str:
    """One object's statistic: estimate [95 % interval] vs threshold (n)."""
    if m["interval"] is None:
        return m["statistic"]
    lo, hi = m["interval"]
    return (f"{m['statistic']}: {_fmt(m['estimate'])} [{_fmt(lo)}, {_fmt(hi)}] vs {m['threshold']:g} "
            f"(n = {m['n']}) → {m['verdict']}")


def render_markdown(results: dict) -> str:
    """The report's Markdown text."""
    s = results["settings"]
    cases = results["cases"]
    lines = [
        "# The paper's experiments, reproduced in simulation",
        "",
        f"Setting: {'reduced (--quick)' if s['quick'] else 'full'}; base seed {s['seed']}; {s['seeds']} seeds per "
        f"configuration ({s['seed']}…{s['seed'] + s['seeds'] - 1}); objects {', '.join(s['objects'])} "
        f"(catalogue placement); {s['iterations']} annealing iterations outside Case 5; bounds `{s['bounds']}` "
        f"({'Table I literally' if s['bounds'] == 'paper' else 'the reconstructed reading, synthesis/bounds.py'}). "
        "Q is the paper's eq. 2 summed over the 11 contacts (lower is better). Tables give the median over seeds "
        "and, in brackets, the quartiles. Angles in degrees (roll, pitch, yaw); times are wall clock on a shared "
        "2-core machine (noisy).",
        f"Synergies: {results['synergies_source'].get('what', results['synergies_source'])}",
        "",
        "## Claims",
        "",
    ]
    lines += _table(["claim", "criterion", "measured: estimate [95 % interval] vs threshold", "verdict",
                     "halves of the seeds (first / second)", "figure"],
                    [[c["claim"], c["criterion"], "; ".join(f"{name}: {_interval(m)}" for name, m in c["measured"].items()),
                      _verdict(c), f"{c['halves']['first_half']} / {c['halves']['second_half']}"
                      f"{'' if c['stable'] else ' (**unstable**)'}",
                      f"[{c['figure']}]({c['figure']})" if c["figure"] else "–"]
                     for c in results["claims"]])
    verdicts = [c["verdict"] for c in results["claims"]]
    lines += ["", f"Of {len(verdicts)} claims: {verdicts.count('holds')} hold, {verdicts.count('fails')} fail, "
              f"{verdicts.count('undecided')} undecided, {verdicts.count('not testable')} not testable.", "",
              "A verdict reads the claim's 95 % interval over seeds against its threshold: **holds** when the whole "
              "interval lies on the claim's side, **fails** when it lies wholly on the other side, **undecided** when "
              "it straddles the threshold (more seeds would decide it). Proportions: Wilson score interval; differences "
              "of medians and rank correlations: percentile bootstrap over seeds (2000 resamples, fixed generator; below 8 seeds too narrow to trust, so undecided). "
              "A claim over several objects holds when it holds for each and fails when it fails for one. The claims "
              "are checked again on each half of the seeds (and of the robot trials): a verdict is **unstable** when "
              "a half says the opposite (holds against fails).", "",
              "Method notes (where the paper is silent):", "",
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
              f"The run's bounds (`{s['bounds']}`) against the wide bounds (the paper's Case 2: φ −70°…65°, θ −15°…30°, ψ −90°…90°); "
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
