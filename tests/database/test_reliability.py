"""Reliability classes: session metadata, impossible requests, plan fields, leftovers of killed writers."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from synergrasp.atomic import atomic_path
from synergrasp.cli import main
from synergrasp.database.ingest import IngestSettings, ingest
from synergrasp.database.store import GraspDatabase

sys.path.insert(0, os.path.dirname(__file__))
from test_database_ingest import fake_processor, make_sessions  # noqa: E402


def test_metadata_from_options_sidecar_and_set_meta(tmp_path):
    paths = make_sessions(tmp_path, 3)
    for p in paths:  # recordings without metadata
        spec = json.loads(p.read_text())
        spec["metadata"] = {}
        p.write_text(json.dumps(spec))
    (tmp_path / "s01.meta.json").write_text(json.dumps({"subject": "7", "object": "mug", "trial": 2}))
    db = tmp_path / "g.sqlite"
    report = ingest(paths[:2], db, processor=fake_processor, settings=IngestSettings(metadata={"grasp_type": "power"}))
    bare = ingest(paths[2:], db, processor=fake_processor)
    assert bare.outcomes[0].status == "done" and "metadata" in bare.outcomes[0].message
    assert "metadata" not in report.outcomes[1].message
    with GraspDatabase(db, create=False) as store:
        sessions = store.sessions().set_index("id")
    assert sessions.loc[2, ["subject", "object", "grasp_type", "trial"]].tolist() == ["7", "mug", "power", "2"]
    assert sessions.loc[1, "grasp_type"] == "power" and not isinstance(sessions.loc[1, "subject"], str)
    assert main(["db", "set-meta", "3", "--db", str(db), "--subject", "9", "--object", "ball"]) == 0
    with GraspDatabase(db, create=False) as store:
        grasps = store.grasps().set_index("session_id")
    assert grasps.loc[3, "subject"] == "9" and grasps.loc[3, "object"] == "ball"


@pytest.mark.parametrize("extra, words", [
    (["--fixed-wrist", "3,0,0.1,0,0,0"], "beyond the arm's reach"),
    (["--fixed-wrist=-0.5,-0.075,0.12,0,0,0"], "outside the bounds' x interval"),
    (["--distance", "10"], "beyond Table I's x interval"),
    (["--at", "3,0,0.13"], "beyond its reach"),
    (["--iterations", "0"], "--iterations"),
])
def test_impossible_requests_are_one_line(tmp_path, capsys, extra, words):
    out = tmp_path / "plan.json"
    assert main(["synthesize", "--object", "ball", "-o", str(out), *extra]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and not out.exists()


def test_plan_fields_are_validated_before_motion(tmp_path, capsys):
    from synergrasp.synthesis.plan import FORMAT

    plan = {"format": FORMAT, "object": {"kind": "sphere", "radius": 0.03, "centre": [0.0, 0.0, 0.13]},
            "amplitudes": [0.1, 0.2], "wrist_world": {"xyz": [0, 0, 0], "rpy": [0, 0, 0]},
            "wrist_robot_base": {"xyz": [0, 0, 0], "rpy": [0, 0, 0]}, "preshape": {"thumb_abd": 0.0},
            "closed": {"thumb_abd": 0.0}, "quality": 1.0, "alpha": 0.05, "trace": [], "collision_free": True,
            "preshape_contacts": [], "closed_contacts": [], "epsilon": 0.0, "settings": {}, "seed": 0}
    for change, words in (({"amplitudes": "abc"}, "amplitudes"),
                          ({"object": {**plan["object"], "radius": 0.0}}, "object.radius must be positive"),
                          ({"object": {**plan["object"], "radius": -1}}, "object.radius must be positive"),
                          ({"collision_free": "yes"}, "collision_free")):
        path = tmp_path / "p.json"
        path.write_text(json.dumps({**plan, **change}))
        assert main(["execute", str(path), "--sim", "kinematic"]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err


def test_report_fields_are_validated_on_load(tmp_path):
    """A report loads back as written, and every field of fixed type is checked: one line each."""
    from synergrasp.errors import FormatError
    from synergrasp.robot import execute
    from synergrasp.robot.plans import handbuilt_plan
    from synergrasp.robot.report import ExecutionReport

    plan = handbuilt_plan("ball")
    data = json.loads(json.dumps(execute(plan, sim="kinematic").to_dict()))
    assert ExecutionReport.from_dict(data).to_dict() == data
    for change, words in (({"lifted": "yes"}, "lifted must be true or false"),
                          ({"wrist_position_error_m": "0.1"}, "wrist_position_error_m must be a number"),
                          ({"wrist_reached": {"xyz": [0, 0], "rpy": [0, 0, 0]}}, "wrist_reached must have xyz"),
                          ({"sim": "gazebo"}, "sim must be mujoco or kinematic"),
                          ({"mount": "eye"}, "mount must be a list")):
        with pytest.raises(FormatError, match=words) as err:
            ExecutionReport.from_dict({**data, **change})
        assert "\n" not in str(err.value)


def test_a_killed_writers_temporary_file_goes_on_the_next_write(tmp_path):
    target = tmp_path / "out.json"
    code = ("import os, sys; from synergrasp.atomic import atomic_path\n"
            "with atomic_path(sys.argv[1]) as tmp:\n    tmp.write_text('half'); os.kill(os.getpid(), 9)")
    subprocess.run([sys.executable, "-c", code, str(target)])
    stranded = list(tmp_path.glob(".out.json.*.tmp"))
    assert len(stranded) == 1 and not target.exists()
    with atomic_path(target) as tmp:
        tmp.write_text("whole")
    assert target.read_text() == "whole" and list(tmp_path.glob(".out.json.*.tmp")) == []


def test_db_list_shows_each_error_whole(tmp_path, capsys):
    junk = tmp_path / ("a_long_session_name_" * 3 + ".mcap")
    junk.write_bytes(b"\x89MCAP0\r\njunk")
    db = tmp_path / "g.sqlite"
    assert main(["ingest", str(junk), "--db", str(db)]) == 1
    capsys.readouterr()
    assert main(["db", "list", "--db", str(db), "--status", "failed"]) == 0
    with GraspDatabase(db, create=False) as store:
        error = store.sessions("failed").loc[0, "error"]
    assert len(error) > 80 and f"session 1 (failed): {error}" in capsys.readouterr().out.splitlines()


def test_yaml_sidecar_is_read_and_a_bad_one_is_one_line(tmp_path):
    paths = make_sessions(tmp_path, 2)
    for p in paths:
        spec = json.loads(p.read_text())
        spec["metadata"] = {}
        p.write_text(json.dumps(spec))
    (tmp_path / f"{paths[0].stem}.meta.yaml").write_text("subject: 5\nobject: cup\ngrasp_type: lateral\ntrial: 1\n")
    (tmp_path / f"{paths[1].stem}.meta.yml").write_text("subject: [unclosed\n")
    db = tmp_path / "g.sqlite"
    report = ingest(paths, db, processor=fake_processor)
    good, bad = report.outcomes
    assert good.status == "done" and "metadata" not in good.message
    assert bad.status == "failed" and "not YAML" in bad.message and "\n" not in bad.message
    with GraspDatabase(db, create=False) as store:
        sessions = store.sessions()
    row = sessions[sessions["source_path"].str.endswith(paths[0].name)].iloc[0]
    assert row[["subject", "object", "grasp_type", "trial"]].tolist() == ["5", "cup", "lateral", "1"]
