"""The grasp database: schema and bad input, mapping, imports and their round trips, PCA synergies."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from synergrasp.cli import main
from synergrasp.database.glove import WEST_HOGAN_SIGNS, read_west_hogan
from synergrasp.database.mapping import (
    HUMAN_TO_ROBOT,
    ROBOT_JOINT_NAMES,
    ROBOT_LIMITS,
    human_to_robot,
    layout_to_human,
)
from synergrasp.database.matfile import load_mat
from synergrasp.database.pca import fit_synergies, variance_accounted_for
from synergrasp.database.published import graspit_xml_text, read_graspit_xml, read_syngrasp, _to_robot
from synergrasp.database.schema import SCHEMA_VERSION
from synergrasp.database.store import GraspDatabase
from synergrasp.errors import DatabaseError, FormatError
from synergrasp.estimation.handmodel import JOINT_LIMITS, JOINT_NAMES
from synergrasp.synergies import Synergies

DATA = Path(__file__).resolve().parents[1] / "data"


def run(args, capsys) -> dict:
    code = main([*args, "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out)


def fail(args, capsys) -> str:
    assert main(args) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err and err.count("\n") == 1
    return err


# -- schema, opening, bad input -------------------------------------------------------------


def test_new_database_is_versioned_and_plain_sqlite(tmp_path):
    path = tmp_path / "g.sqlite"
    with GraspDatabase(path) as db:
        assert db.schema_version == SCHEMA_VERSION
    with sqlite3.connect(path) as conn:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        assert {"subjects", "objects", "grasp_types", "sessions", "trajectories", "grasps", "imports", "synergy_sets"} <= tables
        assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION


def test_newer_schema_is_refused_and_left_untouched(tmp_path, capsys):
    path = tmp_path / "g.sqlite"
    GraspDatabase(path).close()
    with sqlite3.connect(path) as conn:
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    before = path.read_bytes()
    with pytest.raises(DatabaseError, match="newer"):
        GraspDatabase(path)
    assert "newer" in fail(["db", "info", "--db", str(path)], capsys)
    assert path.read_bytes() == before


def test_foreign_and_missing_files_are_clear_errors(tmp_path, capsys):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not sqlite" * 100)
    assert "not a usable SQLite" in fail(["db", "info", "--db", str(junk)], capsys)
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE t(x)")
    assert "not a synergrasp" in fail(["db", "info", "--db", str(other)], capsys)
    assert "no such database" in fail(["db", "info", "--db", str(tmp_path / "none.sqlite")], capsys)
    assert not (tmp_path / "none.sqlite").exists()


@pytest.mark.slow
def test_empty_selection_is_an_error_that_writes_nothing(tmp_path, capsys):
    db = tmp_path / "g.sqlite"
    run(["db", "import-glove", str(DATA / "glove.csv"), "--format", "csv", "--db", str(db)], capsys)
    out = tmp_path / "syn.json"
    err = fail(["synergies", "--db", str(db), "-o", str(out), "--where", "object=teapot"], capsys)
    assert "no grasps match" in err
    assert not out.exists() and not (tmp_path / "syn.scree.png").exists()
    assert run(["db", "info", "--db", str(db)], capsys)["synergy_sets"] == 0
    assert "unknown grasp filter" in fail(["synergies", "--db", str(db), "-o", str(out), "--where", "colour=red"], capsys)


def test_corrupt_mat_is_a_clear_error_and_changes_nothing(tmp_path, capsys):
    db = tmp_path / "g.sqlite"
    GraspDatabase(db).close()
    bad = tmp_path / "S_matrix.mat"
    bad.write_bytes((DATA / "S_matrix.mat").read_bytes()[:200])
    with pytest.raises(FormatError):
        load_mat(bad)
    assert "not a readable .mat" in fail(["db", "import-synergies", str(bad), str(DATA / "qm.mat"),
                                          "--format", "syngrasp", "--db", str(db)], capsys)
    hdf = tmp_path / "v73.mat"
    hdf.write_bytes(b"MATLAB 7.3 MAT-file, Platform: GLNXA64" + b"\0" * 600)
    assert "v7.3" in fail(["db", "import-glove", str(hdf), "--format", "west-hogan", "--db", str(db),
                           "--times", str(hdf)], capsys)
    info = run(["db", "info", "--db", str(db)], capsys)
    assert info["grasps"] == 0 and info["synergy_sets"] == 0 and info["imports"] == 0


# -- mapping -----------------------------------------------------------------------------------


@given(arrays(float, 17, elements=st.floats(-3.0, 3.0)))
@settings(max_examples=200, deadline=None)
def test_mapping_respects_robot_limits(human):
    robot = human_to_robot(human)
    assert robot.shape == (15,)
    assert np.all(robot >= ROBOT_LIMITS[:, 0]) and np.all(robot <= ROBOT_LIMITS[:, 1])


def test_mapping_follows_the_documented_rule():
    h = {n: i for i, n in enumerate(JOINT_NAMES)}
    r = {n: i for i, n in enumerate(ROBOT_JOINT_NAMES)}
    posture = np.zeros(17)
    posture[[h["index_mcp_flex"], h["index_pip_flex"], h["index_mcp_abd"]]] = [0.8, 0.6, 0.1]
    posture[[h["thumb_cmc_flex"], h["thumb_mcp_flex"], h["thumb_ip_flex"]]] = [0.5, 0.4, 0.6]
    robot = human_to_robot(posture)
    # radial human abduction is a negative robot abduction for the long fingers
    np.testing.assert_allclose(robot[[r["index_mcp"], r["index_pip"], r["index_abd"]]], [0.8, 0.6, -0.1])
    np.testing.assert_allclose(robot[[r["thumb_mcp"], r["thumb_pip"]]], [0.5, 0.5])
    # every robot joint is driven by some human joint; flexions of a mid-range posture pass unchanged
    assert np.all(np.abs(HUMAN_TO_ROBOT).sum(axis=1) > 0)
    mid = JOINT_LIMITS.mean(axis=1)
    inside = (mid @ HUMAN_TO_ROBOT.T >= ROBOT_LIMITS[:, 0]) & (mid @ HUMAN_TO_ROBOT.T <= ROBOT_LIMITS[:, 1])
    np.testing.assert_allclose(human_to_robot(mid)[inside], (mid @ HUMAN_TO_ROBOT.T)[inside])


def test_external_layouts_map_to_human_joints():
    x = np.arange(23, dtype=float) / 10
    human = layout_to_human(x, "cyberglove_23")
    h = {n: i for i, n in enumerate(JOINT_NAMES)}
    assert human[h["index_mcp_flex"]] == 0.4 and human[h["little_pip_flex"]] == 1.7
    assert np.isnan(human[h["thumb_mcp_abd"]])
    graspit = layout_to_human(np.arange(20, dtype=float), "graspit_20")
    assert graspit[h["index_mcp_abd"]] == 0 and graspit[h["little_mcp_flex"]] == 13 and graspit[h["thumb_ip_flex"]] == 19
    syngrasp = layout_to_human(np.arange(20, dtype=float), "syngrasp_20")
    assert syngrasp[h["thumb_cmc_abd"]] == 0 and syngrasp[h["index_mcp_abd"]] == 4 and syngrasp[h["index_pip_flex"]] == 6


# -- glove import ----------------------------------------------------------------------------


def test_west_hogan_import_recovers_each_repetitions_grasp(tmp_path, capsys):
    truth = json.loads((DATA / "glove_truth.json").read_text())
    grasps = read_west_hogan(DATA / "X_R2G_SUBJECTbyOBJECT_raw.mat")
    assert len(grasps) == 8
    objects = ["scissors", "zip_tie"]
    for g in grasps:
        key = f"{g.subject.rsplit('-', 1)[1]}/{objects.index(g.object) + 1}/{g.trial}"
        expected = layout_to_human(np.array(truth[key]) * WEST_HOGAN_SIGNS, "cyberglove_23")
        np.testing.assert_allclose(g.human, expected, atol=0.005)
    db = tmp_path / "g.sqlite"
    first = run(["db", "import-glove", str(DATA / "X_R2G_SUBJECTbyOBJECT_raw.mat"), "--format", "west-hogan", "--db", str(db)], capsys)
    again = run(["db", "import-glove", str(DATA / "X_R2G_SUBJECTbyOBJECT_raw.mat"), "--format", "west-hogan", "--db", str(db)], capsys)
    assert first["grasps"] == 8 and again["skipped"] and again["grasps"] == 0
    with GraspDatabase(db, create=False) as store:
        table = store.grasps({"source": ["west-hogan"]})
    assert len(table) == 8 and table["thumb_mcp_abd"].isna().all()



def test_west_hogan_import_takes_the_data_sets_folder(tmp_path, capsys):
    """The data set as it is distributed: its folder names the raw reach-to-grasp file."""
    import shutil

    folder = tmp_path / "west_hogan"
    folder.mkdir()
    db = tmp_path / "g.sqlite"
    assert "no X_R2G_SUBJECTbyOBJECT_raw.mat" in fail(["db", "import-glove", str(folder), "--format", "west-hogan",
                                                        "--db", str(db)], capsys)
    for name in ("X_R2G_SUBJECTbyOBJECT_raw.mat", "t_R2G_SUBJECTbyOBJECT_raw.mat"):
        shutil.copy(DATA / name, folder / name)
    assert run(["db", "import-glove", str(folder), "--format", "west-hogan", "--db", str(db)], capsys)["grasps"] == 8
    # the same file given by name is the same import
    assert run(["db", "import-glove", str(folder / "X_R2G_SUBJECTbyOBJECT_raw.mat"), "--format", "west-hogan",
                "--db", str(db)], capsys)["skipped"]

def test_csv_import_with_and_without_time(tmp_path, capsys):
    db = tmp_path / "g.sqlite"
    result = run(["db", "import-glove", str(DATA / "glove.csv"), "--format", "csv", "--db", str(db)], capsys)
    assert result["grasps"] == 3
    rows = ["subject,object,trial," + ",".join(JOINT_NAMES)]
    rows += [f"s1,ball,{i}," + ",".join(["0.3"] * 17) for i in range(4)]
    plain = tmp_path / "postures.csv"
    plain.write_text("\n".join(rows) + "\n")
    assert run(["db", "import-glove", str(plain), "--format", "csv", "--db", str(db)], capsys)["grasps"] == 4
    with GraspDatabase(db, create=False) as store:
        mugs = store.grasps({"object": ["mug"]})
        balls = store.grasps({"object": ["ball"]})
    np.testing.assert_allclose(mugs[["wrist_task_roll", "wrist_task_pitch", "wrist_task_yaw"]].to_numpy(float),
                               [[-1.5, 0.1, 0.2]] * 3)
    np.testing.assert_allclose(balls[JOINT_NAMES].to_numpy(float), 0.3)
    bad = tmp_path / "bad.csv"
    bad.write_text("subject,object,trial,x\n1,2,3,4\n")
    assert "neither our 17" in fail(["db", "import-glove", str(bad), "--format", "csv", "--db", str(db)], capsys)


# -- published synergies ---------------------------------------------------------------------


def test_syngrasp_and_graspit_fixture_imports(tmp_path, capsys):
    native = read_syngrasp([DATA / "S_matrix.mat", DATA / "qm.mat"])
    s = load_mat(DATA / "S_matrix.mat")["S"]
    np.testing.assert_allclose(native.eigengrasps, (s / np.linalg.norm(s, axis=0)).T)
    for mapping in ("kinematic", "joint"):
        robot, found = _to_robot(native, mapping)
        assert robot.hand == "dlr_hit_hand_ii" and robot.eigengrasps.shape == (3, 15)
        assert np.all(robot.mean >= ROBOT_LIMITS[:, 0] - 1e-9) and np.all(robot.mean <= ROBOT_LIMITS[:, 1] + 1e-9)
        assert 0.0 <= robot.self_collision_fraction <= 1.0 and robot.source["mapping"] == mapping
    assert native.explained_variance_ratio is None and "no variances" in native.explained_variance_note
    graspit = read_graspit_xml(DATA / "graspit_eigen.xml")
    assert graspit.hand == "graspit_human_20" and graspit.n_components == 2
    np.testing.assert_allclose(np.linalg.norm(graspit.eigengrasps, axis=1), 1.0)
    np.testing.assert_allclose(graspit.amplitude_limits, [[-3, 3], [-3, 3]])
    db = tmp_path / "g.sqlite"
    records = run(["db", "import-synergies", str(DATA / "S_matrix.mat"), str(DATA / "qm.mat"),
                   "--format", "syngrasp", "--db", str(db)], capsys)["imports"]
    assert len(records[0]["synergy_sets"]) == 2
    run(["db", "import-synergies", str(DATA / "graspit_eigen.xml"), "--format", "graspit", "--db", str(db)], capsys)
    assert run(["db", "info", "--db", str(db)], capsys)["synergy_sets"] == 4
    again = run(["db", "import-synergies", str(DATA / "graspit_eigen.xml"), "--format", "graspit", "--db", str(db)], capsys)
    assert again["imports"][0]["skipped"]


def test_graspit_export_import_round_trip(tmp_path, rng):
    basis = np.linalg.qr(rng.normal(size=(15, 3)))[0].T
    ours = Synergies("dlr_hit_hand_ii", ROBOT_JOINT_NAMES, rng.uniform(0.1, 1.0, 15), basis,
                     [0.5, 0.3, 0.1], [[-1.1, 2.2], [-0.5, 0.7], [-2, 2]], [0.1, 0.2, 0.3])
    path = tmp_path / "eigen.xml"
    path.write_text(graspit_xml_text(ours))
    back = read_graspit_xml(path)
    assert back.hand == ours.hand and back.joint_names == ours.joint_names
    np.testing.assert_allclose(back.eigengrasps, ours.eigengrasps, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(back.mean, ours.mean)
    np.testing.assert_array_equal(back.amplitude_limits, ours.amplitude_limits)
    np.testing.assert_array_equal(back.explained_variance_ratio, ours.explained_variance_ratio)


def test_reference_published_sets_import(reference_dir, tmp_path, capsys):
    syn = reference_dir / "synergies"
    db = tmp_path / "g.sqlite"
    run(["db", "import-synergies", str(syn / "syngrasp_santello_S.mat"), str(syn / "syngrasp_santello_qm.mat"),
         "--format", "syngrasp", "--db", str(db)], capsys)
    run(["db", "import-synergies", str(syn / "graspit_human_eigen.xml"), str(syn / "graspit_human_eigen_cgdb.xml"),
         "--format", "graspit", "--db", str(db)], capsys)
    with GraspDatabase(db, create=False) as store:
        sets = store.synergy_sets()
        santello = Synergies.from_dict(store.synergy_set(int(sets.id[0])))
        human = Synergies.from_dict(store.synergy_set(int(sets.id[2])))
    assert len(sets) == 6 and santello.n_components == 15
    assert human.hand == "graspit_human_20" and human.n_components == 2
    np.testing.assert_allclose(human.mean[:4], [0.131492, 0.7429, 0.802884, 0.461073])
    e1 = np.array([-1, 1, 0.3, 0.15, 0, 1, 0, 0, 1, 1, 0.5, 0.15, 1, 1, 1, 0.3, -1, 1, 0.1, 0.1])
    np.testing.assert_allclose(human.eigengrasps[0], e1 / np.linalg.norm(e1))


# -- PCA synergies ---------------------------------------------------------------------------


def test_pca_recovers_known_components(rng):
    basis = np.linalg.qr(rng.normal(size=(15, 2)))[0].T  # two orthonormal directions
    basis *= np.where(basis.sum(axis=1) < 0, -1, 1)[:, None]
    mean = rng.uniform(0.2, 0.9, 15)
    amplitudes = rng.normal(size=(400, 2)) * [0.6, 0.25]
    postures = mean + amplitudes @ basis + rng.normal(0, 0.002, (400, 15))
    rpy = np.tile([-np.pi / 2, 0.0, 0.3], (400, 1)) + rng.normal(0, 0.01, (400, 3))
    fit = fit_synergies(postures, ROBOT_JOINT_NAMES, "dlr_hit_hand_ii", rpy)
    s = fit.synergies
    np.testing.assert_allclose(np.abs(np.sum(s.eigengrasps * basis, axis=1)), 1.0, atol=1e-3)
    np.testing.assert_allclose(s.eigengrasps, basis, atol=0.05)
    np.testing.assert_allclose(s.mean, mean, atol=0.1)
    np.testing.assert_allclose(s.explained_variance_ratio, [0.36, 0.0625] / np.float64(0.36 + 0.0625 + 15 * 4e-6), atol=0.03)
    np.testing.assert_allclose(s.wrist_rpy_start, [-np.pi / 2, 0.0, 0.3], atol=0.01)
    assert np.all(s.amplitude_limits[:, 0] < amplitudes.min(axis=0) + 0.05)
    assert np.all(s.amplitude_limits[:, 1] > amplitudes.max(axis=0) - 0.05)
    few = fit_synergies(postures[:4], ROBOT_JOINT_NAMES, "dlr_hit_hand_ii")
    np.testing.assert_array_equal(few.synergies.amplitude_limits, [[-2, 2], [-2, 2]])
    with pytest.raises(DatabaseError, match="identical"):
        fit_synergies(np.tile(mean, (5, 1)), ROBOT_JOINT_NAMES, "dlr_hit_hand_ii")


def test_synergies_command_writes_json_plot_xml_and_row(tmp_path, capsys):
    db = tmp_path / "g.sqlite"
    run(["db", "import-glove", str(DATA / "X_R2G_SUBJECTbyOBJECT_raw.mat"), "--format", "west-hogan", "--db", str(db)], capsys)
    run(["db", "import-glove", str(DATA / "glove.csv"), "--format", "csv", "--db", str(db)], capsys)
    out = tmp_path / "syn.json"
    xml = tmp_path / "syn.xml"
    summary = run(["synergies", "--db", str(db), "-o", str(out), "--graspit-xml", str(xml)], capsys)
    assert summary["grasps"] == 11 and summary["hand"] == "dlr_hit_hand_ii"
    s = Synergies.load(out)
    assert s.joint_names == ROBOT_JOINT_NAMES and s.n_components == 2
    assert s.source["synergy_set"] == summary["synergy_set"] and s.source["grasps"] == 11
    np.testing.assert_allclose(s.wrist_rpy_start, [-1.5, 0.1, 0.2], atol=1e-9)  # only the CSV grasps have one
    assert (tmp_path / "syn.scree.png").read_bytes()[:4] == b"\x89PNG"
    np.testing.assert_allclose(read_graspit_xml(xml).eigengrasps, s.eigengrasps, atol=1e-15)
    human = run(["synergies", "--db", str(db), "-o", str(tmp_path / "h.json"), "--space", "human", "-n", "3",
                 "--where", "source=west-hogan,subject=west-hogan-1"], capsys)
    assert human["hand"] == "human_17" and human["grasps"] == 4 and len(human["explained_variance_ratio"]) == 3
    listed = run(["db", "list", "synergies", "--db", str(db)], capsys)
    assert [r["hand"] for r in listed["rows"]] == ["dlr_hit_hand_ii", "human_17"]
    exported = run(["db", "export", "--db", str(db), "-o", str(tmp_path / "x"), "--synergy-set", "1"], capsys)
    assert Synergies.load(exported["files"]["synergies_1_json"]).eigengrasps.shape == (2, 15)


def test_west_hogan_vaf_is_reproduced(reference_dir):
    from synergrasp.database.matfile import only_variable

    folder = reference_dir / "handdata" / "west_hogan_cyberglove"
    x = only_variable(folder, load_mat(folder / "X_R2G_bySubject.mat"))
    vaf = only_variable(folder, load_mat(folder / "VAF_R2G_bySubject.mat"))
    ours = variance_accounted_for(x)
    pc12 = ours[:, :2].sum(axis=1)
    assert np.all((pc12 > 0.59) & (pc12 < 0.80))
    np.testing.assert_allclose(pc12, vaf[:2].sum(axis=0), atol=0.005)


def test_reference_west_hogan_raw_import(reference_dir, tmp_path):
    folder = reference_dir / "handdata" / "west_hogan_cyberglove"
    grasps = read_west_hogan(folder / "X_R2G_SUBJECTbyOBJECT_raw.mat")
    assert len(grasps) == 7 * 5 * 4
    flex = np.array([g.human[JOINT_NAMES.index("middle_mcp_flex")] for g in grasps])
    assert np.median(flex) > 0.5  # the hand is closed at the grasp (flexion positive after the sign flip)
    shutil.copy(folder / "X_R2G_SUBJECTbyOBJECT_raw.mat", tmp_path / "X_R2G_SUBJECTbyOBJECT_raw.mat")
    with pytest.raises(FormatError, match="time stamps"):
        read_west_hogan(tmp_path / "X_R2G_SUBJECTbyOBJECT_raw.mat")
