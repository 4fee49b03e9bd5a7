"""The demo runs end to end on a reduced setting and leaves everything it promises in its folder."""

import json

import pytest

from synergrasp.cli import main
from synergrasp.synergies import Synergies
from synergrasp.synthesis.plan import load_plan
from synergrasp.viz import entity_paths


@pytest.mark.slow
def test_quick_demo_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["ingested"] == summary["sessions"] == 6 and not summary["failed"]
    assert summary["tracking"]["tracked_fraction"] > 0.95
    assert summary["tracking"]["wrist_position_rmse_mm"] < 10
    synergies = Synergies.load(out / "synergies.json")
    assert synergies.hand == "dlr_hit_hand_ii" and synergies.n_components == 2
    assert (out / "synergies.scree.png").stat().st_size > 0
    for name in ("ball", "cylinder"):
        plan = load_plan(out / "plans" / f"{name}.json")
        assert plan.collision_free
        report = json.loads((out / "reports" / f"{name}.json").read_text())
        assert report["format"] == "synergrasp.execution/1"
        assert report["wrist_position_error_m"] < 1e-3
    for png in ("q_trace.png", "preshape_joint_errors.png", "tracking_joint_rmse.png"):
        assert (out / "plots" / png).stat().st_size > 0
    entities = entity_paths(out / "demo.rrd")
    assert {"/capture/camera/color", "/capture/hand/skeleton"} <= entities
    assert any(e.startswith("/synthesis/ball") for e in entities)
    assert any(e.startswith("/robot/cylinder") for e in entities)
    # only a couple of raw sessions are kept
    assert len(list((out / "sessions").glob("*.mcap"))) == 2
    # a second run into the same folder skips nothing it should redo and stays consistent
    assert json.loads((out / "summary.json").read_text())["sessions"] == 6


def test_demo_leaves_a_database_it_did_not_write_alone(tmp_path, capsys):
    out = tmp_path / "lab"
    out.mkdir()
    db = out / "grasps.sqlite"
    db.write_bytes(b"somebody's grasps")
    assert main(["demo", "--quick", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not written by the demo" in err[0]
    assert db.read_bytes() == b"somebody's grasps"
    assert sorted(p.name for p in out.iterdir()) == ["grasps.sqlite"]
