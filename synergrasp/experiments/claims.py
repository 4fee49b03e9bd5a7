"""The paper's claims, each a statistic over seeds with its 95 % interval, checked against a threshold.

Per object, each claim gives ``{"statistic", "estimate", "interval", "threshold", "n", "verdict"}``
(intervals.py: Wilson for proportions, a percentile bootstrap over seeds otherwise); the claim's
verdict combines its objects (each must hold). A comparison of two settings (Cases 1, 3, wrist)
is the difference of their median Q (or closing distance) over seeds, the groups resampled
independently (each setting is its own run of the planner, so seeds pair nothing).
"""

from __future__ import annotations

import numpy as np

from synergrasp.experiments.intervals import bootstrap, combine, verdict, wilson
from synergrasp.experiments.settings import FINGERS, ExperimentSettings


def _claim(cid: str, claim: str, criterion: str, figure: str | None, per_object: dict) -> dict:
    v = combine([o["verdict"] for o in per_object.values()])
    return {"id": cid, "claim": claim, "criterion": criterion, "figure": figure if v != "not testable" else None,
            "measured": per_object, "verdict": v}


def _untestable(reason: str) -> dict:
    return {"statistic": reason, "estimate": None, "interval": None, "threshold": None, "n": 0,
            "verdict": "not testable"}


def _test(statistic: str, estimate: float, interval: tuple[float, float], threshold: float, n: int,
          holds_below: bool) -> dict:
    return {"statistic": statistic, "estimate": _round(estimate), "interval": [_round(x) for x in interval],
            "threshold": threshold, "n": n, "verdict": verdict(interval, threshold, holds_below)}


def _round(x, digits: int = 4):
    return None if x is None or not np.isfinite(x) else round(float(x), digits)


def _values(group: dict, key: str) -> list[float]:
    return [r[key] for r in group["runs"] if "error" not in r]


def _median_difference(a: list[float], b: list[float], label: str) -> dict:
    """median(a) − median(b) over seeds, its bootstrap interval; the claim: below 0."""
    if not a or not b:
        return _untestable(f"{label}: no plan on a side")
    stat = lambda x, y: float(np.median(x) - np.median(y))  # noqa: E731
    return _test(label, stat(a, b), bootstrap((a, b), stat), 0.0, min(len(a), len(b)), holds_below=True)


def _best_of(groups: dict, best: str, key: str, what: str) -> dict:
    """``best`` beats every other group: each difference's interval below 0 (the worst one is shown)."""
    if best not in groups or len(groups) < 2:
        return _untestable(f"no {best} group, or nothing to compare it with")
    tests = {other: _median_difference(_values(groups[best], key), _values(groups[other], key),
                                       f"median {what}({best}) − median {what}({other})")
             for other in groups if other != best}
    # the comparison nearest to failing speaks for the object
    shown = min(tests.values(), key=lambda t: _SEVERITY[t["verdict"]])
    return {**shown, "verdict": combine([t["verdict"] for t in tests.values()]), "comparisons": tests}


def _proportion(k: int, n: int, label: str, threshold: float = 0.5) -> dict:
    if n == 0:
        return _untestable(f"{label}: no run")
    return _test(label, k / n, wilson(k, n), threshold, n, holds_below=False)


def _rank_correlation(grid: list[int], q: np.ndarray) -> float:
    """Spearman ρ between the iteration counts and the median Q over the rows (seeds) of ``q`` (seeds × grid)."""
    from scipy.stats import spearmanr

    med = np.median(q, axis=0)
    if np.ptp(med) == 0:
        return float("nan")
    return float(spearmanr(grid, med).statistic)


_SEVERITY = {"fails": 0, "not testable": 1, "undecided": 2, "holds": 3}


def _modal(types: list[str]) -> str | None:
    return max(sorted(set(types)), key=types.count) if types else None


def _start_decides(g: dict) -> dict:
    """Two starts, each giving its own grasp type in most seeds: the first start's modal-type fraction
    (Wilson) above ½, and the second's fraction of its own, different, modal type above ½; when both
    starts share one modal type, the second start's fraction of the first's type must lie below ½."""
    (a, b) = list(g)
    ta, tb = _values(g[a], "grasp_type"), _values(g[b], "grasp_type")
    ma, mb = _modal(ta), _modal(tb)
    if ma is None or mb is None:
        return _untestable("a start gave no plan")
    tests = {a: _proportion(ta.count(ma), len(ta), f"fraction of seeds from the {a} start giving {ma}")}
    if mb != ma:
        tests[b] = _proportion(tb.count(mb), len(tb), f"fraction of seeds from the {b} start giving {mb}")
    else:
        k, n = tb.count(ma), len(tb)
        tests[b] = _test(f"fraction of seeds from the {b} start giving the {a} start's type {ma}", k / n, wilson(k, n),
                         0.5, n, holds_below=True)
    shown = min(tests.values(), key=lambda t: _SEVERITY[t["verdict"]])
    return {**shown, "verdict": combine([t["verdict"] for t in tests.values()]), "modal_types": {a: ma, b: mb},
            "comparisons": tests}


def _top_two(torques: dict) -> set[str]:
    load = {f: sum(abs(v) for j, v in torques.items() if j.startswith(f + "_")) for f in FINGERS}
    return set(sorted(load, key=lambda f: -load[f])[:2])


def restrict(obj, runs: set[int], trials: set[int]):
    """``obj`` (the cases' results) with only the planner runs of seeds ``runs`` and the robot trials of seeds ``trials``."""
    if isinstance(obj, dict):
        keep = {"runs": runs, "trials": trials}
        return {k: [r for r in v if r.get("seed") in keep[k]] if k in keep and isinstance(v, list)
                else restrict(v, runs, trials) for k, v in obj.items()}
    if isinstance(obj, list):
        return [restrict(v, runs, trials) for v in obj]
    return obj


def halves(results: dict, s: ExperimentSettings) -> dict[str, dict[str, str]]:
    """Each claim's verdict on the first and on the second half of the seeds (and of the robot
    trials): a verdict is stable when neither half says the opposite (holds against fails)."""
    seeds = s.run_seeds()
    trial_seeds = [s.seed + k for k in range(s.trials)]
    out: dict[str, dict[str, str]] = {}
    for label, first in (("first_half", True), ("second_half", False)):
        pick = lambda v: set(v[:len(v) // 2] if first else v[len(v) // 2:])  # noqa: E731
        for c in claims({"cases": restrict(results["cases"], pick(seeds), pick(trial_seeds))}, s):
            out.setdefault(c["id"], {})[label] = c["verdict"]
    return out


def claims(results: dict, s: ExperimentSettings) -> list[dict]:
    """Each claim with its numeric criterion, per-object statistic, 95 % interval and verdict
    (holds / fails / undecided / not testable)."""
    cases = results["cases"]
    out = []

    c1 = cases.get("case1_distance", {})
    if c1.get("runnable"):
        m = {n: _best_of(o["distances"], "0.05", "quality", "Q") for n, o in c1["objects"].items()}
    else:
        m = {"all": _untestable(c1.get("reason", "case not run"))}
    out.append(_claim("distance_5cm", "5 cm is the best hand–object distance (Case 1)",
                      "for every object, median Q(5 cm) − median Q(d) < 0 for d = 3 and 8 cm: the 95 % bootstrap "
                      "interval of each difference lies below 0", "plots/case1_distance.png", m))

    m = {n: _best_of(g, "eq5", "quality", "Q") for n, g in cases["case3_temperature"]["objects"].items()}
    out.append(_claim("eq5_best", "eq. 5 is the best start temperature (Case 3)",
                      "for every object, median Q(eq5) − median Q(t) < 0 for t = 100 and vector: the 95 % bootstrap "
                      "interval of each difference lies below 0", "plots/case3_temperature.png", m))

    m = {n: _start_decides(g) for n, g in cases["case4_start_orientation"]["objects"].items()}
    out.append(_claim("start_decides_type", "the start orientation decides the grasp type (Case 4)",
                      "for every object the most frequent grasp type differs between the two start orientations, "
                      "and each start gives its type in more than half of the seeds: each fraction's 95 % Wilson "
                      "interval lies above ½", "plots/case4_start_orientation.png", m))

    c5 = cases["case5_iterations"]["objects"]
    grid = cases["case5_iterations"]["grid"]
    m = {}
    for name, g in c5.items():
        rows = [g["iterations"][str(n)]["runs"] for n in grid]
        seeds = sorted(set.intersection(*({r["seed"] for r in runs if "error" not in r} for runs in rows)))
        if len(grid) < 3 or len(seeds) < 2:
            m[name] = _untestable("fewer than 3 iteration counts or 2 seeds")
            continue
        q = np.array([[next(r["quality"] for r in runs if r.get("seed") == sd) for runs in rows] for sd in seeds])
        rho = _rank_correlation(grid, q)
        idx = np.arange(len(seeds))
        ci = bootstrap((idx,), lambda i: _rank_correlation(grid, q[np.asarray(i, dtype=int)]))
        m[name] = _test("Spearman ρ(N, median Q over seeds)", rho, ci, -0.8, len(seeds), holds_below=True)
        m[name]["median_q"] = {str(n): _round(v) for n, v in zip(grid, np.median(q, axis=0))}
    out.append(_claim("more_iterations_lower_q", "more iterations give a lower Q (Case 5)",
                      f"for every object the Spearman rank correlation between N ({grid[0]}…{grid[-1]}) and the "
                      "median Q over seeds is below −0.8: its 95 % bootstrap interval (seeds resampled) lies below −0.8",
                      "plots/q_vs_iterations.png", m))

    longest = str(max(grid))
    m = {}
    for name, g in c5.items():
        near = [r["near_iteration"] / r["iterations"] for r in g["iterations"][longest]["runs"] if "error" not in r]
        k = sum(f <= s.early_fraction for f in near)
        m[name] = _proportion(k, len(near), f"fraction of seeds within {s.early_tolerance:.0%} of the final Q by "
                                            f"{s.early_fraction:.0%} of N = {longest}")
    out.append(_claim("minimum_early", "the minimum comes early (Case 5)",
                      f"for every object, in the {longest}-iteration runs, more than half of the seeds have their best Q "
                      f"within {s.early_tolerance:.0%} of its final value by {s.early_fraction:.0%} of the iterations "
                      "(the median seed does): the fraction's 95 % Wilson interval lies above ½",
                      "plots/q_vs_iterations.png", m))

    m = {name: _median_difference(_values(g["free"], "closing_distance_rad"), _values(g["fixed"], "closing_distance_rad"),
                                  "median closing(free) − median closing(fixed) (rad)")
         for name, g in cases["wrist_vs_fixed"]["objects"].items()}
    out.append(_claim("free_wrist_closes_less", "the free wrist beats the fixed wrist on closing distance",
                      "for every object median ‖closed − preshape‖ (rad) free − fixed < 0: its 95 % bootstrap interval "
                      "lies below 0", "plots/wrist_vs_fixed.png", m))

    # robot trials are few per object (each a MuJoCo run), so this claim pools the objects' trials
    done = [t for o in cases["robot_validation"]["objects"].values() for t in o["trials"] if "refused" not in t]
    k = sum(_top_two(t["torque_nm"]) == {"thumb", "index"} for t in done)
    m = {"all objects": _proportion(k, len(done), "fraction of executed trials whose two most loaded fingers "
                                                  "are the thumb and the index")}
    out.append(_claim("thumb_index_torques", "thumb and index carry the largest torques (Fig. 10)",
                      "over the executed trials of all objects, the two fingers with the largest Σ|mean joint torque| "
                      "over their joints are the thumb and the index in more than half of the trials: the fraction's "
                      "95 % Wilson interval lies above ½", "plots/fig10_torques.png", m))
    return out
