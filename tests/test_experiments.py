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

pytestmark = pytest.mark.slow   # the paper's experiments on the reduced setting: minutes of set-up

CLAIM_IDS = {"distance_5cm", "eq5_best", "start_decides_type", "more_iterations_lower_q", "minimum_early",
             "free_wrist_closes_less", "thumb_index_torques"}


@pytest.fixture(scope="module")
def quick_out(tmp_path_factory):
    """The quick command, run once."""
    out = tmp_path_factory.mktemp("paper")
    assert main(["experiments", "paper", "--out", str(out), "--quick", "--seed", "4"]) == 0
    return out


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
        assert c["reproduced"] in (True, False, None)
        assert c["criterion"] and c["criterion"] in report
        word = {True: "**reproduced**", False: "**not reproduced**", None: "**not testable**"}[c["reproduced"]]
        assert word in report
        if c["reproduced"] is not None:
            assert (out / c["figure"]).stat().st_size > 1000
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


def test_results_are_deterministic_for_a_seed(quick_out):
    # every case (robot included) on a setting smaller than --quick, twice; and once more written and read back
    s = ExperimentSettings(seed=4, seeds=2, objects=("cylinder",), iteration_grid=(100, 300, 1000), trials=1,
                           reach_duration_s=3.0, quick=True)
    a, b = run_paper(s), run_paper(s)
    assert deterministic_view(a) == deterministic_view(b)
    assert a["timings"] and "timings" not in deterministic_view(a)
    # the command's results (another run, written and read back) agree for the same seeds
    written = json.loads((quick_out / "results.json").read_text())
    ours = a["cases"]["case3_temperature"]["objects"]["cylinder"]["eq5"]["runs"]
    theirs = written["cases"]["case3_temperature"]["objects"]["cylinder"]["eq5"]["runs"][:2]
    assert deterministic_view(theirs) == json.loads(json.dumps(deterministic_view(ours)))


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


def _group(q, types=("power",)):
    return {"quality": {"median": q}, "modal_grasp_type": types[0], "modal_fraction": 1.0,
            "closing_distance_rad": {"median": q}}


def test_claim_verdicts_follow_their_criteria():
    s = ExperimentSettings(objects=("ball",), iteration_grid=(100, 1000, 10000))
    stats = lambda v: {"median": v, "mean": v}  # noqa: E731
    results = {"cases": {
        "case1_distance": {"runnable": False, "reason": "no field"},
        "case3_temperature": {"objects": {"ball": {"eq5": _group(1.0), "100": _group(2.0), "vector": _group(1.5)}}},
        "case4_start_orientation": {"objects": {"ball": {"Santello database": _group(1.0, ("power",)),
                                                         "motion analysis": _group(1.0, ("power",))}}},
        "case5_iterations": {"grid": [100, 1000, 10000], "objects": {"ball": {"iterations": {
            "100": {"quality": {"median": 3.0}, "near_fraction": stats(0.9)},
            "1000": {"quality": {"median": 2.0}, "near_fraction": stats(0.5)},
            "10000": {"quality": {"median": 1.0}, "near_fraction": stats(0.1)}}}}},
        "wrist_vs_fixed": {"objects": {"ball": {"free": _group(0.5), "fixed": _group(0.2)}}},
        "robot_validation": {"objects": {"ball": {"executed": 2, "finger_torque_nm": {
            f: stats(v) for f, v in zip(("thumb", "index", "middle", "ring", "little"), (2.0, 1.5, 0.1, 0.2, 0.3))}}}},
    }}
    verdicts = {c["id"]: c["reproduced"] for c in claims(results, s)}
    assert verdicts == {"distance_5cm": None, "eq5_best": True, "start_decides_type": False,
                        "more_iterations_lower_q": True, "minimum_early": True, "free_wrist_closes_less": False,
                        "thumb_index_torques": True}


def test_bad_synergies_file_is_one_clear_error(tmp_path, capsys):
    bad = tmp_path / "syn.json"
    bad.write_text("{}")
    assert main(["experiments", "paper", "--out", str(tmp_path / "o"), "--quick", "--synergies", str(bad)]) == 1
    assert "Traceback" not in capsys.readouterr().err
    assert not (tmp_path / "o" / "report.md").exists()


def test_settings_reduced_is_smaller_than_full():
    full, quick = ExperimentSettings.full(), ExperimentSettings.reduced()
    assert quick.quick and not full.quick
    assert quick.seeds < full.seeds and quick.trials < full.trials
    assert max(full.iteration_grid) == 10000 and min(full.iteration_grid) == 100
    assert np.isclose(full.distances_m, (0.03, 0.05, 0.08)).all()
