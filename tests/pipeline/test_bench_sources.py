"""``synergrasp bench sources``: the per-source × object table of plans found, held and time per plan."""

from __future__ import annotations

import json

import pytest

from synergrasp.bench.sources import OBJECTS, SOURCES, _reason, source_sets


def test_sources_without_their_files_are_skipped_with_a_note(tmp_path):
    absent = tmp_path / "no-reference"
    sets, skipped = source_sets(tmp_path, absent, sources=tuple(s for s in SOURCES if s != "generated_study"))
    assert list(sets) == ["shipped"]
    assert sorted(skipped) == ["graspit_cgdb", "graspit_human_eigen", "syngrasp_santello", "west_hogan"]
    assert all(str(absent) in note for note in skipped.values())


def test_each_miss_is_named_by_its_first_cause():
    base = {"found": True, "held": False, "lifted": True, "sim_problem": None, "failed_axes": ["+x", "-y"]}
    assert _reason({**base, "held": True}) is None
    assert _reason(base) == "disturbance failed at +x"
    assert _reason({**base, "lifted": False}) == "not lifted"
    assert _reason({**base, "lifted": False, "sim_problem": "the object is below the table top (z = -0.01 m): gone"}) == \
        "unphysical: the object is below the table top"
    assert _reason({**base, "sim_problem": "penetration of 14.3 mm between object and table (limit 10.0 mm) at t = 11 s"}) == \
        "unphysical: penetration between object and table"
    assert _reason({"found": True, "held": False, "lifted": False, "refused": "unreachable: joint 3 at its limit"}) == \
        "refused: unreachable"
    assert _reason({"found": False, "held": False, "lifted": False,
                    "error": "no collision-free start found in 2000 draws inside the bounds: thumb–index"}) == \
        "no plan: no collision-free start found in 2000 draws inside the bounds"


@pytest.mark.slow
def test_quick_table_names_every_source_and_keeps_its_invariants(reference_dir, capsys):
    from synergrasp.cli import main

    assert main(["bench", "sources", "--quick", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["sources"] == list(SOURCES) and figures["skipped"] == {}
    assert figures["objects"] == ["ball"] and figures["seeds"] == [0]
    for name in SOURCES:
        t = figures["table"][name]
        assert list(t["per_object"]) == ["ball"]
        assert t["plans"] == 1 and t["held"] <= t["lifted"] <= t["found"] <= t["plans"]
        assert sum(t["misses"].values()) == t["plans"] - t["held"]
        assert t["held_target_met"] == (t["held_rate"] >= figures["held_target"])
        assert t["found"] == 0 or t["median_plan_s"] > 0
        assert 0.0 <= t["self_collision_fraction"] <= 1.0
        assert len(figures["rows"][name]) == t["plans"]
    assert set(OBJECTS) >= set(figures["objects"])
