"""Kinematic retargeting human → DLR/HIT Hand II, the checks where data enters, and planning on any valid set."""

from __future__ import annotations

import json

import numpy as np
import pytest

from synergrasp.database.anatomy import _out_of_limits
from synergrasp.database.pca import fit_synergies
from synergrasp.database.retarget import (
    default_geometry,
    human_targets,
    retarget,
    robot_tips,
    thumb_finger_distances,
)
from synergrasp.errors import DatabaseError, FormatError, SynthesisError
from synergrasp.estimation.handmodel import JOINT_LIMITS, JOINT_NAMES
from synergrasp.robot_hand.model import JOINT_NAMES as ROBOT_NAMES
from synergrasp.robot_hand.model import forward_hand_frame, hand_model
from synergrasp.robot_hand.self_collision import segment_distance
from synergrasp.synergies import ROBOT_HAND, Synergies


def _distal_gap(q: np.ndarray, finger: int = 1) -> np.ndarray:
    """Surface gap (N,) m between the thumb's and a finger's distal capsules."""
    hand = hand_model()
    seg = forward_hand_frame(hand, np.atleast_2d(q)).segments
    k = 3 * finger + 2
    return segment_distance(seg[:, 2, 0], seg[:, 2, 1], seg[:, k, 0], seg[:, k, 1]) - 2 * hand.radius


def _pinches(rng, n=12) -> np.ndarray:
    """Human postures whose thumb and index tips are within 2 cm (drawn inside the anatomical limits)."""
    x = rng.uniform(JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1], (6000, 17))
    d = thumb_finger_distances(x, default_geometry())
    return x[d[:, 0] <= 0.02][:n]


def test_flat_human_hand_gives_flat_robot_hand():
    q = retarget(np.zeros(17))[0].reshape(5, 3)
    hand = hand_model()
    lower = hand.lower.reshape(5, 3)
    np.testing.assert_allclose(q[:, 1:], lower[:, 1:], atol=np.radians(1.0))  # flexions at the software limit
    assert np.all(np.abs(q[:, 0]) < np.radians(1.0))


def test_human_pinch_gives_robot_pinch(rng):
    pinch = _pinches(rng)
    assert len(pinch) >= 5
    gap = _distal_gap(retarget(pinch))
    assert np.all(gap <= 0.01), gap
    assert np.all(gap > -0.004)  # touching, not passing through


def test_joint_limits_held_and_targets_approached(rng):
    x = rng.uniform(JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1], (60, 17))
    q = retarget(x)
    hand = hand_model()
    assert np.all(q >= hand.lower - 1e-12) and np.all(q <= hand.upper + 1e-12)
    err = np.linalg.norm(robot_tips(q) - human_targets(x, default_geometry()), axis=-1)
    start = np.linalg.norm(robot_tips(hand.clamp(np.zeros((60, 15)))) - human_targets(x, default_geometry()), axis=-1)
    assert np.median(err) < 0.5 * np.median(start)


def test_retargeting_is_continuous_along_a_smooth_trajectory():
    closed = np.zeros(17)
    names = {n: i for i, n in enumerate(JOINT_NAMES)}
    for f in ("index", "middle", "ring", "little"):
        closed[names[f"{f}_mcp_flex"]], closed[names[f"{f}_pip_flex"]] = 1.2, 1.3
    closed[names["thumb_cmc_flex"]], closed[names["thumb_ip_flex"]] = 0.6, 0.4
    s = np.linspace(0, 1, 60)[:, None]
    q = retarget(s * closed, chain=True)
    steps = np.abs(np.diff(q, axis=0)).max(axis=1)
    # the input moves ≤ 0.022 rad a frame; solved one by one, the fingers flip by up to ~1 rad between frames
    assert steps.max() < 0.15, steps.max()
    assert q[-1, 4] > q[0, 4] + 0.5  # and the hand closes


def test_compiled_fingertips_and_clearances_equal_numpy(rng):
    from synergrasp.database._kernels import N_CLEAR, _clearances_nb
    from synergrasp.robot_hand.self_collision import self_clearances

    hand = hand_model()
    q = rng.uniform(hand.lower, hand.upper, (20, 15))
    np.testing.assert_allclose(robot_tips(q), forward_hand_frame(hand, q).joints[..., 3, :], atol=1e-12)
    out = np.empty(N_CLEAR)
    for row in q:
        _clearances_nb(row, hand.base_R, hand.base_p, hand.lengths, hand.radius, hand.palm_contact, hand.palm_centre,
                       hand.palm_half, np.inf, out)
        np.testing.assert_allclose(out, self_clearances(hand, row)[0], atol=1e-6)


def test_out_of_limit_angles_are_counted():
    x = np.zeros((5, 17))
    k = JOINT_NAMES.index("thumb_cmc_flex")
    x[:3, k] = 2.48
    x[0, JOINT_NAMES.index("ring_mcp_flex")] = -1.0
    x[1, 3] = np.nan  # unmeasured: not counted
    counts = _out_of_limits(x)
    assert counts["thumb_cmc_flex"]["count"] == 3 and counts["thumb_cmc_flex"]["worst"] == pytest.approx(2.48)
    assert counts["ring_mcp_flex"]["count"] == 1
    assert set(counts) == {"thumb_cmc_flex", "ring_mcp_flex"}


def test_two_grasp_set_is_refused(rng):
    with pytest.raises(DatabaseError, match="2 grasps span at most 1"):
        fit_synergies(rng.normal(size=(2, 15)), ROBOT_NAMES, ROBOT_HAND)
    rank_one = np.outer(np.linspace(0, 1, 6), rng.normal(size=15))
    with pytest.raises(DatabaseError, match="rank-deficient"):
        fit_synergies(rank_one, ROBOT_NAMES, ROBOT_HAND)


def _self_colliding_set() -> Synergies:
    """The thumb curled across the palm into the index: every amplitude pair collides."""
    hand = hand_model()
    mean = hand.lower.copy()
    mean[0:3] = [hand.lower[0], hand.upper[1], hand.upper[2]]
    mean[3:6] = [hand.upper[3], hand.upper[4], hand.upper[5]]
    eig = np.zeros((2, 15))
    eig[0, 14], eig[1, 11] = 1.0, 1.0  # little and ring pip: they do not free the thumb
    return Synergies(ROBOT_HAND, ROBOT_NAMES, mean, eig, None, [[-0.05, 0.05]] * 2, np.zeros(3))


def test_self_colliding_set_gives_the_one_line_reason():
    from synergrasp.robot_hand.free_region import map_free_region
    from synergrasp.synthesis.objects import catalogue_scene
    from synergrasp.synthesis.planner import PlannerSettings, plan

    syn = _self_colliding_set()
    region = map_free_region(syn)
    assert region.fraction == 1.0 and "thumb" in region.describe()
    with pytest.raises(SynthesisError) as err:
        plan(catalogue_scene("ball"), syn, PlannerSettings.flat(iterations=20, restarts=0))
    message = str(err.value)
    assert "\n" not in message and "collides with itself at every amplitude pair" in message and "thumb–" in message


def test_synergies_file_round_trip_with_null_variance(tmp_path):
    syn = _self_colliding_set()
    syn.explained_variance_note = "none given"
    syn.self_collision_fraction = 1.0
    syn.save(tmp_path / "s.json")
    data = json.loads((tmp_path / "s.json").read_text())
    assert data["format"] == "synergrasp.synergies/1" and data["explained_variance_ratio"] is None
    back = Synergies.load(tmp_path / "s.json")
    assert back.explained_variance_ratio is None and back.self_collision_fraction == 1.0
    del data["explained_variance_note"], data["self_collision_fraction"]
    data["explained_variance_ratio"] = [0.5, 0.2]
    (tmp_path / "old.json").write_text(json.dumps(data))
    assert Synergies.load(tmp_path / "old.json").self_collision_fraction is None


def _fails(args, capsys) -> str:
    from synergrasp.cli import main

    assert main(args) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err and err.count("\n") == 1
    return err


def test_bad_inputs_give_one_line_and_write_nothing(tmp_path, capsys):
    from scipy.io import savemat

    from synergrasp.database.store import GraspDatabase

    db = tmp_path / "db.sqlite"
    savemat(tmp_path / "S.mat", {"S": np.ones((12, 3))})
    savemat(tmp_path / "qm.mat", {"qm": np.ones((1, 12))})
    out = tmp_path / "robot.json"
    err = _fails(["db", "import-synergies", str(tmp_path / "S.mat"), str(tmp_path / "qm.mat"), "--format", "syngrasp",
                  "--db", str(db), "-o", str(out)], capsys)
    assert "20 × k" in err and not out.exists()
    savemat(tmp_path / "S.mat", {"S": np.full((20, 2), np.nan)})
    savemat(tmp_path / "qm.mat", {"qm": np.zeros((1, 20))})
    assert "non-finite" in _fails(["db", "import-synergies", str(tmp_path / "S.mat"), str(tmp_path / "qm.mat"),
                                   "--format", "syngrasp", "--db", str(db), "-o", str(out)], capsys)
    assert not out.exists()
    # a synergies file for another hand
    human = Synergies("human_17", JOINT_NAMES, np.zeros(17), np.eye(17)[:2], [0.5, 0.2], [[-1, 1]] * 2, np.zeros(3))
    human.save(tmp_path / "human.json")
    err = _fails(["synthesize", "--object", "ball", "--synergies", str(tmp_path / "human.json"), "-o",
                  str(tmp_path / "plan.json")], capsys)
    assert "human_17" in err and not (tmp_path / "plan.json").exists()
    # NaN angles in a glove CSV
    header = ["subject", "object", "trial"] + JOINT_NAMES
    rows = [["s1", "ball", "1"] + ["0.1"] * 17, ["s1", "ball", "2"] + ["nan"] + ["0.1"] * 16]
    (tmp_path / "g.csv").write_text("\n".join(",".join(r) for r in [header] + rows) + "\n")
    assert "non-finite" in _fails(["db", "import-glove", str(tmp_path / "g.csv"), "--format", "csv", "--db", str(db)], capsys)
    with GraspDatabase(db) as store:
        assert store.counts()["grasps"] == 0 and store.counts()["synergy_sets"] == 0


def test_glove_import_counts_and_clips(tmp_path, reference_dir):
    from synergrasp.database.glove import import_glove
    from synergrasp.database.store import GraspDatabase

    wh = reference_dir / "handdata" / "west_hogan_cyberglove" / "X_R2G_SUBJECTbyOBJECT_raw.mat"
    with GraspDatabase(tmp_path / "a.sqlite") as store:
        kept = import_glove(store, wh, "west-hogan")
        assert kept["grasps"] == 140 and kept["out_of_limits"]["thumb_cmc_flex"]["count"] == 91
        assert "thumb_cmc_flex in 91 of 140" in kept["warning"]
        record = json.loads(store.conn.execute("SELECT details FROM imports").fetchone()[0])
        assert record["mapping"] == "kinematic" and record["out_of_limits"]["thumb_cmc_flex"]["count"] == 91
    with GraspDatabase(tmp_path / "b.sqlite") as store:
        import_glove(store, wh, "west-hogan", clip=True)
        h = store.grasps()[JOINT_NAMES].to_numpy(dtype=float)
        assert np.nanmax(h[:, 0]) <= JOINT_LIMITS[0, 1] + 1e-12


@pytest.mark.slow
def test_a_set_from_each_source_gives_plans_for_ball_and_cylinder(tmp_path, reference_dir):
    from synergrasp.database.glove import import_glove
    from synergrasp.database.pca import SynergySettings, extract_synergies
    from synergrasp.database.published import read_graspit_xml, read_syngrasp, _to_robot
    from synergrasp.database.store import GraspDatabase
    from synergrasp.synthesis.objects import catalogue_scene
    from synergrasp.synthesis.planner import PlannerSettings, plan

    ref = reference_dir / "synergies"
    sets = {
        "santello": _to_robot(read_syngrasp([ref / "syngrasp_santello_S.mat", ref / "syngrasp_santello_qm.mat"]))[0],
        "graspit": _to_robot(read_graspit_xml(ref / "graspit_human_eigen.xml"))[0],
        "cgdb": _to_robot(read_graspit_xml(ref / "graspit_human_eigen_cgdb.xml"))[0],
    }
    with GraspDatabase(tmp_path / "wh.sqlite") as store:
        import_glove(store, reference_dir / "handdata" / "west_hogan_cyberglove" / "X_R2G_SUBJECTbyOBJECT_raw.mat",
                     "west-hogan")
        sets["west-hogan"] = extract_synergies(store, None, SynergySettings())[0].synergies
    for name, syn in sets.items():
        assert syn.self_collision_fraction is not None
        for obj in ("ball", "cylinder"):
            p = plan(catalogue_scene(obj), syn, PlannerSettings.flat(iterations=300, restarts=1, seed=1))
            assert p.collision_free, (name, obj)
