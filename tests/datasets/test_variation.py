"""Hands, markers and cameras the tracker was not tuned on: the rig draws, the held-out split and
what a rig changes in a generated session."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from synergrasp.datasets.generator import GeneratorSettings, SessionSpec, generate_session
from synergrasp.datasets.handskin import HandSkin, skin
from synergrasp.datasets.truth import read_truth
from synergrasp.datasets.variation import (
    CAMERA_CONDITIONS, HELD_OUT_SEEDS, TUNING_SEEDS, Rig, broad_rigs, _draw_camera, draw_hand, _draw_rig,
)
from synergrasp.estimation.handmodel import FINGER_MARKERS, JOINT_NAMES, HandGeometry, markers_in_camera

SMALL = GeneratorSettings(width=320, height=240, calibration_s=1.0, reach_s=0.3, close_s=0.1, hold_s=0.1)


def test_tuning_and_held_out_seeds_are_disjoint_and_the_broad_study_draws_only_held_out_ones():
    assert not set(TUNING_SEEDS) & set(HELD_OUT_SEEDS)
    plan = broad_rigs(["power", "tridigital", "lateral"], ["ball", "cylinder", "box"])
    assert len(plan) == 9 and {p[4] for p in plan} <= set(HELD_OUT_SEEDS)
    assert {(p[2], p[3]) for p in plan} == {(f"hand_{h}", c) for h in (1, 2, 3) for c in CAMERA_CONDITIONS}
    assert len({p[2] for p in plan[:3]}) == len({p[3] for p in plan[:3]}) == 3
    assert broad_rigs(["power"], ["ball"]) == broad_rigs(["power"], ["ball"])


def test_hand_shapes_vary_per_finger_and_stay_in_their_ranges():
    shapes = [draw_hand(s) for s in TUNING_SEEDS[:20]]
    for h in shapes:
        assert 0.008 <= h.marker_diameter_m <= 0.012 and 0.005 <= h.marker_height_m <= 0.012
        ratio = h.geometry().lengths.sum(axis=1) / HandGeometry.reference().scaled(h.scale).lengths.sum(axis=1)
        assert np.ptp(ratio) > 0.01  # proportions, not one overall scale
    cams = [_draw_camera(s) for s in TUNING_SEEDS[:20]]
    assert all(0.0 <= c.tilt_deg <= 60.0 and 0.5 <= c.distance_m <= 1.2 for c in cams)


def test_rig_round_trips_through_its_dict():
    rig = _draw_rig(TUNING_SEEDS[0], draw_hand(TUNING_SEEDS[1]), _draw_camera(TUNING_SEEDS[2]))
    assert Rig.from_dict(rig.to_dict()) == rig
    assert np.abs(rig.calibration_joints).max() > 0  # not perfectly flat


def test_raised_markers_slide_over_flexed_joints_and_stay_put_when_flat():
    g = HandGeometry.reference()
    flat, bent = np.zeros(17), np.zeros(17)
    bent[JOINT_NAMES.index("index_pip_flex")] = 1.2
    plain, raised = HandSkin(), HandSkin(marker_height=0.008)
    np.testing.assert_allclose(skin(flat, g, raised).markers, skin(flat, g, plain).markers, atol=1e-12)
    np.testing.assert_allclose(skin(flat, g, raised).capsules, skin(flat, g, plain).capsules, atol=1e-12)
    dip = FINGER_MARKERS["index"][2]
    gap = np.linalg.norm(skin(bent, g, raised).markers[dip] - skin(bent, g, plain).markers[dip])
    assert 0.004 < gap < 0.02  # the joint turns about a centre 8 mm under its marker


def test_a_rig_session_has_its_hand_camera_and_calibration_posture(tmp_path):
    seed = TUNING_SEEDS[3]
    rig = _draw_rig(seed, draw_hand(seed), _draw_camera(seed, tilt_deg=(40.0, 60.0)))
    spec = SessionSpec(subject=1, object="cylinder", grasp_type="power", trial=1, seed=seed, rig=rig)
    truth = read_truth(generate_session(spec, tmp_path, SMALL).truth)
    assert Rig.from_dict(truth.meta["rig"]) == rig and truth.meta["hand_scale"] == rig.hand.scale
    # the camera's tilt from straight down is the rig's
    down = np.array(truth.meta["task_from_camera"])[:3, 2] @ np.array([0.0, 0.0, -1.0])
    assert np.degrees(np.arccos(down)) == pytest.approx(rig.camera.tilt_deg, abs=0.5)
    states = truth.states()
    np.testing.assert_allclose(states[0, 6:], rig.calibration_joints, atol=1e-12)
    xyz, _ = truth.markers()
    # raised markers: the model's markers of the truth state miss them by about the height when bent
    miss = np.linalg.norm(markers_in_camera(states, rig.hand.geometry()) - xyz, axis=2)
    assert miss[-1].max() > 0.5 * rig.hand.marker_height_m
    plain = generate_session(replace(spec, rig=None), tmp_path / "plain", SMALL)
    assert "rig" not in read_truth(plain.truth).meta


def test_the_broad_study_draws_tuning_or_held_out_seeds_only_when_asked(capsys):
    from synergrasp.bench import track_broad
    from synergrasp.cli import main

    assert main(["bench", "track", "--seeds", "tuning"]) == 1                     # the plain study has no seed sets
    assert main(["bench", "detect", "--study", "broad", "--seeds", "tuning"]) == 1
    assert main(["bench", "track", "--study", "broad", "--seeds", "all"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("error:") for line in err)
    assert track_broad.SEED_SETS == ("held-out", "tuning")
