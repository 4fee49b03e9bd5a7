"""A subject's calibration: what it could not see (with the joints it makes uncertain), the
calibration file and its reuse on another run, bad files in one line."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from synergrasp.errors import FormatError, TrackingError
from synergrasp.estimation.calibration import calibrate
from synergrasp.estimation.handmodel import HandGeometry
from synergrasp.estimation.subject import FORMAT, Fallback, SubjectCalibration
from test_estimation import DISTRACTOR, detections, motion, true_markers


def test_a_marker_unseen_at_calibration_is_listed_with_the_joints_it_makes_uncertain(rng):
    g = HandGeometry.reference()
    pos, rot, q = motion(n_cal=30, n_reach=1, n_hold=0)
    truth = true_markers(pos, rot, q, g)[:30]
    clouds = [xyz[labels != 8] for _, xyz, labels in detections(truth, rng, distractor=DISTRACTOR)]
    cal = calibrate(clouds, frame_end=30)
    tip = [f for f in cal.fallbacks if "marker 8" in f.what]
    assert len(tip) == 1 and tip[0].joints == ("index_pip_flex",)
    # 5 mm of template error over the 20 mm DIP→tip segment
    assert tip[0].uncertainty_deg == pytest.approx(np.degrees(np.arctan2(0.005, cal.geometry.lengths[0, 2])))
    assert any("marker 8 (index tip)" in p and "index_pip_flex" in p for p in cal.problems)
    # a PIP marker turns with the MCP and the PIP
    clouds = [xyz[labels != 10] for _, xyz, labels in detections(truth, rng, distractor=DISTRACTOR)]
    pip = calibrate(clouds, frame_end=30).fallbacks
    assert [f.joints for f in pip if "marker 10" in f.what] == [("middle_mcp_flex", "middle_mcp_abd", "middle_pip_flex")]


def test_subject_calibration_round_trips_through_json(tmp_path):
    g = HandGeometry.reference().scaled(1.07)
    sub = SubjectCalibration(g, (Fallback("marker 4 (thumb tip) unseen", ("thumb_ip_flex",), 8.1),), "s01.mcap")
    sub.save(tmp_path / "c.json")
    record = json.loads((tmp_path / "c.json").read_text())
    assert record["format"] == FORMAT and record["markers"] == 21
    back = SubjectCalibration.load(tmp_path / "c.json")
    assert back.fallbacks == sub.fallbacks and back.source == "s01.mcap"
    for name in ("mcp", "splay", "lengths", "thumb_cmc", "thumb_lengths", "dip_ratio"):
        np.testing.assert_array_equal(getattr(back.geometry, name), getattr(g, name))
    assert back.geometry.thumb_splay == g.thumb_splay


def test_bad_calibration_files_are_one_clear_error(tmp_path):
    good = SubjectCalibration(HandGeometry.reference()).to_dict()
    other_count = dict(good, markers=25)
    with pytest.raises(TrackingError, match="25 markers"):
        SubjectCalibration.from_dict(other_count)
    with pytest.raises(FormatError, match="not a synergrasp.calibration/1"):
        SubjectCalibration.from_dict(dict(good, format="synergrasp.plan/1"))
    broken = dict(good, geometry=dict(good["geometry"], lengths=[[0.1, 0.2]]))
    with pytest.raises(FormatError, match="lengths"):
        SubjectCalibration.from_dict(broken)
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(FormatError, match="junk.json"):
        SubjectCalibration.load(tmp_path / "junk.json")


@pytest.mark.slow
def test_a_saved_calibration_gives_the_same_trajectory_and_bad_files_give_one_line(tmp_path, capsys):
    from synergrasp.cli import main
    from synergrasp.datasets.generator import GeneratorSettings, SessionSpec, generate_session

    settings = GeneratorSettings(width=320, height=240, calibration_s=1.0, reach_s=0.6, close_s=0.3, hold_s=0.4)
    gen = generate_session(SessionSpec(3, "cylinder", "power", 1, seed=9, hand_scale=1.05), tmp_path, settings)
    first, again, cal = tmp_path / "a.parquet", tmp_path / "b.parquet", tmp_path / "subject.json"
    assert main(["track", str(gen.mcap), "-o", str(first), "--save-calibration", str(cal)]) == 0
    assert json.loads(cal.read_text())["format"] == FORMAT
    assert main(["track", str(gen.mcap), "-o", str(again), "--calibration", str(cal)]) == 0
    a, b = pd.read_parquet(first), pd.read_parquet(again)
    pd.testing.assert_frame_equal(a, b)
    assert a.attrs["synergrasp.calibration"]["format"] == FORMAT  # the trajectory says what it used
    capsys.readouterr()
    record = json.loads(cal.read_text())
    (tmp_path / "other.json").write_text(json.dumps(dict(record, markers=19)))
    (tmp_path / "plan.json").write_text(json.dumps(dict(record, format="synergrasp.plan/1")))
    for bad in ("other.json", "plan.json"):
        assert main(["track", str(gen.mcap), "-o", str(tmp_path / "c.parquet"), "--calibration", str(tmp_path / bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error:") for line in err)
    assert "19 markers" in err[0] and "synergrasp.calibration/1" in err[1]
    assert not (tmp_path / "c.parquet").exists()


def test_ingest_with_a_bad_calibration_file_is_one_line_and_touches_nothing(tmp_path, capsys):
    import pickle

    from synergrasp.cli import main
    from synergrasp.estimation.pipeline import CalibratedProcessor

    (tmp_path / "old.json").write_text(json.dumps({"format": "synergrasp.calibration/0"}))
    db = tmp_path / "grasps.db"
    assert main(["ingest", str(tmp_path / "s.mcap"), "--db", str(db), "--calibration", str(tmp_path / "old.json")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "synergrasp.calibration/1" in err[0] and not db.exists()
    processor = CalibratedProcessor(SubjectCalibration(HandGeometry.reference()))
    assert pickle.loads(pickle.dumps(processor)).calibration.markers == 21  # goes to ingest's workers
