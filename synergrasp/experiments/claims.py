"""The paper's claims, each with its numeric criterion, checked against the cases' results."""

from __future__ import annotations

from synergrasp.experiments.settings import FINGERS, ExperimentSettings


def _claim(cid: str, claim: str, criterion: str, figure: str, per_object: dict, verdicts: list[bool | None]) -> dict:
    known = [v for v in verdicts if v is not None]
    reproduced = None if not known or len(known) < len(verdicts) else all(known)
    return {"id": cid, "claim": claim, "criterion": criterion, "figure": figure, "measured": per_object,
            "reproduced": reproduced}


def _round(x, digits: int = 4):
    return None if x is None else round(x, digits)


def claims(results: dict, s: ExperimentSettings) -> list[dict]:
    """Each seed claim with its numeric criterion and verdict (True, False, or None: not testable)."""
    from scipy.stats import spearmanr

    cases = results["cases"]
    out = []

    c1 = cases.get("case1_distance", {})
    if c1.get("runnable"):
        m = {n: o["best_distance_m"] for n, o in c1["objects"].items()}
        v = [abs(d - 0.05) < 1e-9 for d in m.values()]
    else:
        m, v = {"not runnable": c1.get("reason", "case not run")}, [None]
    out.append(_claim("distance_5cm", "5 cm is the best hand–object distance (Case 1)",
                      "for every object the distance with the lowest median Q is 0.05 m",
                      "plots/case1_distance.png" if c1.get("runnable") else None, m, v))

    c3 = cases["case3_temperature"]["objects"]
    m, v = {}, []
    for name, g in c3.items():
        med = {t: g[t]["quality"]["median"] for t in g}
        m[name] = {f"median Q ({t})": _round(q) for t, q in med.items()}
        v.append(None if None in med.values() else med["eq5"] <= min(med.values()))
    out.append(_claim("eq5_best", "eq. 5 is the best start temperature (Case 3)",
                      "for every object the median final Q with eq. 5 is the lowest of eq5 / 100 / vector",
                      "plots/case3_temperature.png", m, v))

    c4 = cases["case4_start_orientation"]["objects"]
    m, v = {}, []
    for name, g in c4.items():
        modal = {lab: (g[lab]["modal_grasp_type"], g[lab]["modal_fraction"]) for lab in g}
        m[name] = {lab: f"{t} ({f or 0:.0%} of seeds)" for lab, (t, f) in modal.items()}
        types = [t for t, _ in modal.values()]
        v.append(None if None in types else len(set(types)) == len(types) and all(f > 0.5 for _, f in modal.values()))
    out.append(_claim("start_decides_type", "the start orientation decides the grasp type (Case 4)",
                      "for every object the most frequent grasp type differs between the two start orientations, "
                      "and each start gives its type in more than half of the seeds",
                      "plots/case4_start_orientation.png", m, v))

    c5 = cases["case5_iterations"]["objects"]
    grid = cases["case5_iterations"]["grid"]
    m, v = {}, []
    for name, g in c5.items():
        med = [g["iterations"][str(n)]["quality"]["median"] for n in grid]
        if None in med or len(grid) < 3:
            m[name] = {"median Q": dict(zip(map(str, grid), med))}
            v.append(None)
            continue
        rho = float(spearmanr(grid, med).statistic)
        m[name] = {"median Q": {str(n): _round(q) for n, q in zip(grid, med)}, "spearman_rho": _round(rho, 3)}
        v.append(bool(rho <= -0.8 and med[-1] < med[0]))
    out.append(_claim("more_iterations_lower_q", "more iterations give a lower Q (Case 5)",
                      f"for every object the median Q falls from {grid[0]} to {grid[-1]} iterations and its Spearman "
                      "rank correlation with the iteration count is ≤ −0.8",
                      "plots/q_vs_iterations.png", m, v))

    m, v = {}, []
    longest = str(max(grid))
    for name, g in c5.items():
        frac = g["iterations"][longest]["near_fraction"]["median"]
        m[name] = {f"median fraction of N = {longest} to come within {s.early_tolerance:.0%} of the final Q": _round(frac)}
        v.append(None if frac is None else frac <= s.early_fraction)
    out.append(_claim("minimum_early", "the minimum comes early (Case 5)",
                      f"for every object, in the {longest}-iteration runs, the best Q is within {s.early_tolerance:.0%} "
                      f"of its final value by {s.early_fraction:.0%} of the iterations (median over seeds)",
                      "plots/q_vs_iterations.png", m, v))

    wf = cases["wrist_vs_fixed"]["objects"]
    m, v = {}, []
    for name, g in wf.items():
        free, fixed = g["free"]["closing_distance_rad"]["median"], g["fixed"]["closing_distance_rad"]["median"]
        m[name] = {"median closing distance free (rad)": _round(free), "fixed (rad)": _round(fixed)}
        v.append(None if None in (free, fixed) else free < fixed)
    out.append(_claim("free_wrist_closes_less", "the free wrist beats the fixed wrist on closing distance",
                      "for every object the median ‖closed − preshape‖ (rad) is smaller with the free wrist",
                      "plots/wrist_vs_fixed.png", m, v))

    rv = cases["robot_validation"]["objects"]
    m, v = {}, []
    for name, g in rv.items():
        load = {f: g["finger_torque_nm"][f]["mean"] for f in FINGERS}
        if g["executed"] == 0:
            m[name] = "no trial executed"
            v.append(None)
            continue
        top = sorted(load, key=lambda f: -load[f])[:2]
        m[name] = {"finger load Σ|τ| (N·m), mean over trials": {f: round(x, 4) for f, x in load.items()},
                   "largest two": top}
        v.append(set(top) == {"thumb", "index"})
    out.append(_claim("thumb_index_torques", "thumb and index carry the largest torques (Fig. 10)",
                      "for every object the two fingers with the largest Σ|mean joint torque| over their joints "
                      "(mean over the executed trials) are the thumb and the index",
                      "plots/fig10_torques.png", m, v))
    return out
