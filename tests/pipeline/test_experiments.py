"""``synergrasp experiments paper`` on the reduced setting: every case in the report, deterministic for a seed."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from synergrasp.cli import main
from synergrasp.experiments import (
    CASES,
    ExperimentSettings,
    claims,
    closing_distance,
    deterministic_view,
    run_paper,
    trace_iterations,
    typical_pose,
)
from synergrasp.errors import SynergraspError
from synergrasp.experiments.claims import halves, restrict
from synergrasp.experiments.intervals import bootstrap, combine, verdict, wilson

# the tests that run the paper's experiments (reduced setting: minutes of set-up) are marked slow

CLAIM_IDS = {"distance_5cm", "eq5_best", "start_decides_type", "more_iterations_lower_q", "minimum_early",
             "free_wrist_closes_less", "thumb_index_torques"}


@pytest.fixture(scope="module")
def quick_out(tmp_path_factory):
    """The quick command, run once."""
    out = tmp_path_factory.mktemp("paper")
    assert main(["experiments", "paper", "--out", str(out), "--quick", "--seed", "4"]) == 0
    return out


@pytest.mark.slow
def test_report_has_every_case_claim_and_plot(quick_out):
    out = quick_out
    report = (out / "report.md").read_text()
    for heading in ("## Case 1", "## Case 2", "## Case 3", "## Case 4", "## Case 5", "## Wrist against fixed wrist",
                    "Figs. 7, 9, 10"):
        assert heading in report
    results = json.loads((out / "results.json").read_text())
    assert set(results["cases"]) == {key for key, _, _ in CASES}
    assert {c["id"] for c in results["claims"]} == CLAIM_IDS
    for c in results["claims"]:
        assert c["verdict"] in ("holds", "fails", "undecided", "not testable")
        assert c["criterion"] and c["criterion"] in report
        assert f"**{c['verdict']}**" in report
        for m in c["measured"].values():   # each object's statistic with its 95 % interval
            assert m["verdict"] == "not testable" or (len(m["interval"]) == 2 and m["n"] >= 1)
        if c["verdict"] != "not testable":
            assert (out / c["figure"]).stat().st_size > 1000
        assert set(c["halves"]) == {"first_half", "second_half"} and isinstance(c["stable"], bool)
    for name in ("q_vs_iterations", "case3_temperature", "case4_start_orientation", "wrist_vs_fixed",
                 "fig7_wrist_error", "fig9_preshape_error", "fig10_torques"):
        assert (out / "plots" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the reduced setting's shape: 3 seeds per configuration, 2 robot trials per object
    case3 = results["cases"]["case3_temperature"]["objects"]
    assert set(case3) == {"ball", "cylinder"}
    assert all(len(g["runs"]) == 3 for o in case3.values() for g in o.values())
    assert [r["seed"] for r in case3["ball"]["eq5"]["runs"]] == [4, 5, 6]
    robot = results["cases"]["robot_validation"]["objects"]
    assert all(len(o["trials"]) == 2 for o in robot.values())
    grid = results["cases"]["case5_iterations"]["grid"]
    assert grid[0] == 100 and grid[-1] == 10000
    for o in results["cases"]["case5_iterations"]["objects"].values():
        for n, g in o["iterations"].items():
            assert all(r["iterations"] == int(n) and 1 <= r["min_iteration"] <= int(n) for r in g["runs"])


@pytest.mark.slow
def test_results_are_deterministic_for_a_seed(quick_out):
    # every case (robot included) on a setting smaller than --quick, twice; and once more written and read back
    s = ExperimentSettings(seed=4, seeds=2, objects=("cylinder",), iteration_grid=(100, 300, 1000), trials=1,
                           reach_duration_s=3.0, quick=True)
    a, b = run_paper(s), run_paper(s)
    assert deterministic_view(a) == deterministic_view(b)
    # Table I literally: Case 2 compares it with wide, at Table I's angles (φ, θ −15…30°, ψ −90…0°)
    p = run_paper(ExperimentSettings(**{**s.__dict__, "bounds": "paper"}), cases=("case2_bounds",))
    case2 = p["cases"]["case2_bounds"]["objects"]["cylinder"]
    assert set(case2) == {"paper", "wide"} and p["settings"]["bounds"] == "paper"
    assert np.allclose(case2["paper"]["angle_bounds_deg"], [[-15, 30], [-15, 30], [-90, 0]])
    assert set(a["cases"]["case2_bounds"]["objects"]["cylinder"]) == {"reconstructed", "wide"}
    assert a["timings"] and "timings" not in deterministic_view(a)
    # the command's results (another run, written and read back) agree for the same seeds
    written = json.loads((quick_out / "results.json").read_text())
    ours = a["cases"]["case3_temperature"]["objects"]["cylinder"]["eq5"]["runs"]
    theirs = written["cases"]["case3_temperature"]["objects"]["cylinder"]["eq5"]["runs"][:2]
    assert deterministic_view(theirs) == json.loads(json.dumps(deterministic_view(ours)))


@pytest.mark.slow
def test_different_seeds_give_different_runs():
    s = ExperimentSettings(seeds=1, objects=("ball",), iterations=150, temperatures=("eq5",))
    r0 = run_paper(s, cases=("case3_temperature",))
    r1 = run_paper(ExperimentSettings(**{**s.__dict__, "seed": 1}), cases=("case3_temperature",))
    q0 = r0["cases"]["case3_temperature"]["objects"]["ball"]["eq5"]["runs"][0]
    q1 = r1["cases"]["case3_temperature"]["objects"]["ball"]["eq5"]["runs"][0]
    assert (q0["seed"], q1["seed"]) == (0, 1)
    assert q0["wrist_xyz"] != q1["wrist_xyz"]
    assert "claims" not in r0   # a partial run checks no claim


def test_trace_iterations_known_answer():
    trace = [10.0, 8.0, 5.05, 5.04, 5.0, 5.0]
    assert trace_iterations(trace, 0.01) == (5, 3)
    assert trace_iterations([3.0], 0.01) == (1, 1)


def test_closing_distance_and_typical_pose():
    assert closing_distance({"a": 0.0, "b": 1.0}, {"b": 1.0, "a": 0.3}) == pytest.approx(0.3)
    runs = [{"wrist_xyz": [0.0, 0.0, 0.0], "wrist_rpy_deg": [0.0, 0.0, 0.0]},
            {"wrist_xyz": [0.1, 0.0, 0.0], "wrist_rpy_deg": [0.0, 0.0, 10.0]},
            {"wrist_xyz": [0.05, 0.0, 0.0], "wrist_rpy_deg": [0.0, 0.0, 5.0]}]
    pose = typical_pose(runs)
    assert pose[:3] == (0.05, 0.0, 0.0)
    assert pose[5] == pytest.approx(math.radians(5.0))


def _runs(values, key="quality", **extra):
    """A case group of runs over seeds 0, 1, ... with ``key`` set to each value."""
    runs = [{"seed": i, key: v, **extra} for i, v in enumerate(values)]
    types = [r.get("grasp_type") for r in runs]
    return {"runs": runs, "modal_grasp_type": max(sorted(set(types), key=str), key=types.count)}


def _results(rng, n, eq5_shift, torques_top):
    """Synthetic results over ``n`` seeds with known answers; ``eq5_shift`` moves eq. 5's Q."""
    q = lambda centre: list(centre + rng.normal(0, 0.1, n))  # noqa: E731
    grid = [100, 1000, 10000]
    fingers = ("thumb", "index", "middle", "ring", "little")
    load = dict(zip(fingers, torques_top))
    trial = {"torque_nm": {f"{f}_{j}": load[f] / 3 for f in fingers for j in ("a", "b", "c")}}
    return {"cases": {
        "case1_distance": {"runnable": False, "reason": "no field"},
        "case3_temperature": {"objects": {"ball": {"eq5": _runs(q(1.0 + eq5_shift)), "100": _runs(q(2.0)),
                                                   "vector": _runs(q(1.5))}}},
        "case4_start_orientation": {"objects": {"ball": {
            "Santello database": _runs(["power"] * n, key="grasp_type"),
            "motion analysis": _runs(["power"] * (n - 1) + ["precision"], key="grasp_type")}}},
        "case5_iterations": {"grid": grid, "objects": {"ball": {"iterations": {
            str(g): _runs(q(4.0 - i), iterations=g, near_iteration=g // 10) for i, g in enumerate(grid)}}}},
        "wrist_vs_fixed": {"objects": {"ball": {"free": _runs(q(0.5), key="closing_distance_rad"),
                                                "fixed": _runs(q(0.5), key="closing_distance_rad")}}},
        "robot_validation": {"objects": {"ball": {"trials": [{"seed": k, **trial} for k in range(6)]},
                                         "cylinder": {"trials": [{"seed": 0, "refused": "x"}]}}},
    }}


def test_claim_verdicts_follow_their_intervals():
    s = ExperimentSettings(objects=("ball",), iteration_grid=(100, 1000, 10000))
    rng = np.random.default_rng(0)
    out = {c["id"]: c for c in claims(_results(rng, 12, 0.0, (2.0, 1.5, 0.1, 0.2, 0.3)), s)}
    verdicts = {k: c["verdict"] for k, c in out.items()}
    # eq5 clearly lowest; one grasp type from both starts, clearly (fails); Q falls with N; near at 10 % of N
    # (early); free and fixed the same (undecided); thumb and index top in all 6 pooled trials (Wilson lo 0.61)
    assert verdicts == {"distance_5cm": "not testable", "eq5_best": "holds", "start_decides_type": "fails",
                        "more_iterations_lower_q": "holds", "minimum_early": "holds", "free_wrist_closes_less": "undecided",
                        "thumb_index_torques": "holds"}
    eq5 = out["eq5_best"]["measured"]["ball"]
    assert set(eq5["comparisons"]) == {"100", "vector"} and eq5["interval"][1] < 0 and eq5["n"] == 12
    wilson_lo = out["thumb_index_torques"]["measured"]["all objects"]["interval"][0]
    assert wilson_lo == pytest.approx(0.6097, abs=1e-3) and out["thumb_index_torques"]["measured"]["all objects"]["n"] == 6
    # eq5 clearly worst: fails; index not among the top two: fails
    worse = {c["id"]: c["verdict"] for c in claims(_results(rng, 12, 2.0, (2.0, 0.1, 1.5, 0.2, 0.3)), s)}
    assert worse["eq5_best"] == "fails" and worse["thumb_index_torques"] == "fails"
    # too few seeds for a bootstrap: undecided, not a verdict from 3 numbers
    few = {c["id"]: c["verdict"] for c in claims(_results(rng, 3, 0.0, (2.0, 1.5, 0.1, 0.2, 0.3)), s)}
    assert few["eq5_best"] == "undecided" and few["more_iterations_lower_q"] == "undecided"
    # each half of 16 seeds (8 each, enough for a bootstrap) and of the 6 trials (3 each: Wilson lo 0.44)
    results = _results(rng, 16, 0.0, (2.0, 1.5, 0.1, 0.2, 0.3))
    half = halves(results, ExperimentSettings(objects=("ball",), iteration_grid=(100, 1000, 10000), seeds=16, trials=6))
    assert half["eq5_best"] == {"first_half": "holds", "second_half": "holds"}
    assert half["thumb_index_torques"] == {"first_half": "undecided", "second_half": "undecided"}
    kept = restrict(results["cases"], {0, 1}, {5})
    assert [r["seed"] for r in kept["case3_temperature"]["objects"]["ball"]["eq5"]["runs"]] == [0, 1]
    assert [r["seed"] for r in kept["robot_validation"]["objects"]["ball"]["trials"]] == [5]


def test_intervals_known_answers():
    # Wilson's interval for 5 of 5 (textbook: 0.566 ... 1) and 0 of 10
    assert wilson(5, 5) == pytest.approx((0.5655, 1.0), abs=1e-3)
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-3)
    assert verdict((0.1, 0.4), 0.5, holds_below=True) == "holds"
    assert verdict((0.6, 0.9), 0.5, holds_below=True) == "fails"
    assert verdict((0.4, 0.6), 0.5, holds_below=False) == "undecided"
    assert verdict((float("nan"), float("nan")), 0.5, holds_below=False) == "undecided"
    assert combine(["holds", "undecided"]) == "undecided" and combine(["holds", "fails"]) == "fails"
    assert combine(["holds", "holds"]) == "holds" and combine(["not testable"]) == "not testable"
    # the bootstrap interval of a median difference covers the true shift and is fixed by its generator
    rng = np.random.default_rng(1)
    a, b = rng.normal(0.0, 1.0, 40), rng.normal(2.0, 1.0, 40)
    diff = lambda x, y: float(np.median(x) - np.median(y))  # noqa: E731
    lo, hi = bootstrap((a, b), diff)
    assert lo < -2.0 + 0.6 and hi > -2.0 - 0.6 and hi < 0
    assert bootstrap((a, b), diff) == (lo, hi)
    assert all(np.isnan(bootstrap((a[:3], b[:3]), diff)))


def test_bad_synergies_file_is_one_clear_error(tmp_path, capsys):
    bad = tmp_path / "syn.json"
    bad.write_text("{}")
    assert main(["experiments", "paper", "--out", str(tmp_path / "o"), "--quick", "--synergies", str(bad)]) == 1
    assert "Traceback" not in capsys.readouterr().err
    assert not (tmp_path / "o" / "report.md").exists()


def test_bad_bounds_or_seeds_are_refused(tmp_path, capsys):
    with pytest.raises(SynergraspError, match="bounds"):
        ExperimentSettings(bounds="wide")
    with pytest.raises(SynergraspError, match="1 seed"):
        ExperimentSettings(seeds=0)
    assert main(["experiments", "paper", "--out", str(tmp_path / "o"), "--quick", "--bounds", "table"]) == 1
    err = capsys.readouterr().err
    assert "paper, reconstructed" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_settings_reduced_is_smaller_than_full():
    full, quick = ExperimentSettings.full(), ExperimentSettings.reduced()
    assert quick.quick and not full.quick
    assert quick.seeds < full.seeds and quick.trials < full.trials
    assert max(full.iteration_grid) == 10000 and min(full.iteration_grid) == 100
    assert np.isclose(full.distances_m, (0.03, 0.05, 0.08)).all()
