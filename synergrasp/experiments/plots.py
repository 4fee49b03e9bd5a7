"""The experiments' plots (matplotlib, Agg), one PNG per figure of the paper reproduced."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np

from synergrasp.atomic import atomic_path


def _savefig(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def _bars(ax, labels: list[str], groups: list[dict], key: str, scale: float = 1.0) -> None:
    """Median bars with quartile whiskers, one per group."""
    med = np.array([(g[key]["median"] or np.nan) * scale for g in groups])
    lo = np.array([(g[key]["q1"] or np.nan) * scale for g in groups])
    hi = np.array([(g[key]["q3"] or np.nan) * scale for g in groups])
    x = np.arange(len(groups))
    ax.bar(x, med, yerr=[med - lo, hi - med], capsize=4, color="tab:blue", alpha=0.8)
    ax.set_xticks(x, labels, rotation=20)


def write_plots(results: dict, out: Path) -> list[Path]:
    """The report's PNG plots in ``out`` (matplotlib, Agg); returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = results["cases"]
    objects = results["settings"]["objects"]
    written = []

    def save(fig, name):
        fig.tight_layout()
        _savefig(fig, out / name)
        written.append(out / name)

    def per_object_bars(case, name, sub: Callable[[dict], dict], key="quality", ylabel="Q (eq. 2)", scale=1.0):
        fig, axes = plt.subplots(1, len(objects), figsize=(4.5 * len(objects), 3.6), squeeze=False)
        for ax, obj in zip(axes[0], objects):
            groups = sub(cases[case]["objects"][obj])
            _bars(ax, list(groups), list(groups.values()), key, scale)
            ax.set_title(obj)
            ax.set_ylabel(ylabel)
        fig.suptitle(f"{name}: median, quartiles over seeds")
        save(fig, f"{case}.png")

    if cases["case1_distance"].get("runnable"):
        per_object_bars("case1_distance", "Case 1: hand–object distance (m)", lambda o: o["distances"])
    per_object_bars("case2_bounds", "Case 2: bounds", lambda o: o)
    per_object_bars("case3_temperature", "Case 3: start temperature", lambda o: o)

    fig, axes = plt.subplots(1, len(objects), figsize=(4.5 * len(objects), 3.6), squeeze=False)
    c4 = cases["case4_start_orientation"]["objects"]
    kinds = sorted({t for o in c4.values() for g in o.values() for t in g["grasp_types"]})
    for ax, obj in zip(axes[0], objects):
        labels = list(c4[obj])
        bottom = np.zeros(len(labels))
        for kind in kinds:
            n = np.array([c4[obj][lab]["grasp_types"].get(kind, 0) for lab in labels], float)
            ax.bar(labels, n, bottom=bottom, label=kind)
            bottom += n
        ax.set_title(obj)
        ax.set_ylabel("seeds")
        ax.legend(fontsize=8)
    fig.suptitle("Case 4: grasp type by start wrist orientation")
    save(fig, "case4_start_orientation.png")

    c5 = cases["case5_iterations"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for obj in objects:
        g = c5["objects"][obj]["iterations"]
        grid = np.array(c5["grid"])
        med = np.array([g[str(n)]["quality"]["median"] for n in grid])
        lo = np.array([g[str(n)]["quality"]["q1"] for n in grid])
        hi = np.array([g[str(n)]["quality"]["q3"] for n in grid])
        a1.plot(grid, med, "o-", label=obj)
        a1.fill_between(grid, lo, hi, alpha=0.2)
        tr = c5["objects"][obj]["longest_trace"]
        a2.plot(tr["iteration"], tr["median_q"], label=obj)
    a1.set(xscale="log", xlabel="iterations N", ylabel="best Q", title="Case 5: best Q against N (median, IQR)")
    n_max = max(c5["grid"])
    a2.axvline(results["settings"]["early_fraction"] * n_max, color="grey", ls="--", lw=1,
               label=f"{results['settings']['early_fraction']:.0%} of N")
    a2.set(xscale="log", xlabel="iteration", ylabel="best Q so far", title=f"Q trace, N = {n_max} (median over seeds)")
    a1.legend()
    a2.legend()
    save(fig, "q_vs_iterations.png")

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    wf = cases["wrist_vs_fixed"]["objects"]
    labels = [f"{o}\n{m}" for o in objects for m in ("free", "fixed")]
    groups = [wf[o][m] for o in objects for m in ("free", "fixed")]
    _bars(axes[0], labels, groups, "plan_cpu_ms")
    axes[0].set(ylabel="planning CPU time (ms)", title="planning time")
    _bars(axes[1], labels, groups, "closing_distance_rad")
    axes[1].set(ylabel="‖closed − preshape‖ (rad)", title="closing distance")
    fig.suptitle("Free wrist against fixed wrist: median, quartiles over seeds")
    save(fig, "wrist_vs_fixed.png")

    rv = cases["robot_validation"]["objects"]
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.4))
    for ax, key, scale, unit in ((axes[0], "wrist_position_error_m", 1e3, "mm"),
                                 (axes[1], "wrist_orientation_error_rad", math.degrees(1), "°")):
        mean = [(rv[o][key]["mean"] or np.nan) * scale for o in objects]
        sd = [(rv[o][key]["sd"] or 0.0) * scale for o in objects]
        ax.bar(objects, mean, yerr=sd, capsize=5)
        ax.set(ylabel=f"wrist {'position' if unit == 'mm' else 'orientation'} error ({unit})")
    fig.suptitle("Fig. 7 counterpart: wrist pose error at the end of the reach (mean ± SD over trials)")
    save(fig, "fig7_wrist_error.png")

    for fname, key, scale, ylabel, title in (
        ("fig9_preshape_error.png", "preshape_error_rad", math.degrees(1), "reached − planned (°)",
         "Fig. 9 counterpart: preshape joint errors (mean ± SD over trials)"),
        ("fig10_torques.png", "torque_nm", 1.0, "torque (N·m)",
         "Fig. 10 counterpart: joint torques at closing (mean ± SD over trials)"),
    ):
        fig, ax = plt.subplots(figsize=(11, 3.8))
        width = 0.8 / len(objects)
        joints = next((list(rv[o][key]) for o in objects if rv[o][key]), [])
        x = np.arange(len(joints))
        for i, obj in enumerate(objects):
            st = rv[obj][key]
            if not st:
                continue
            mean = [st[j]["mean"] * scale for j in joints]
            sd = [st[j]["sd"] * scale for j in joints]
            ax.bar(x + (i - (len(objects) - 1) / 2) * width, mean, width, yerr=sd, capsize=2, label=obj)
        ax.set_xticks(x, joints, rotation=60, fontsize=8)
        ax.axhline(0, color="k", lw=0.5)
        ax.set(ylabel=ylabel, title=title)
        ax.legend()
        save(fig, fname)
    return written
