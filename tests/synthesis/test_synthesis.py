"""Grasp synthesis: bounds, annealing, closing, ε, the planner, the CLI and bad input."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from synergrasp.cli import main
from synergrasp.errors import FormatError, SynthesisError
from synergrasp.synergies import Synergies
from synergrasp.synthesis._kernels import _propose_batch_nb, _open_cell_nb
from synergrasp.synthesis.annealing import (
    AnnealSettings, _neighbours, anneal, anneal_batched, _cooling_constant, _start_temperature,
)
from synergrasp.hardware import datasheet
from synergrasp.robot_hand.model import JOINT_NAMES, hand_model
from synergrasp.rotations import rpy_to_matrix
from synergrasp.synthesis.bounds import table_one
from synergrasp.synthesis.closing import close_hand, _opposition_abduction
from synergrasp.synthesis.collisions import check
from synergrasp.synthesis.collisions import segment_clearance
from synergrasp.synthesis.epsilon import epsilon_quality
from synergrasp.synthesis.objects import Cylinder, Scene, Sphere, catalogue_scene, load_mesh
from synergrasp.synthesis.plan import GraspPlan, load_plan
from synergrasp.synthesis.planner import PlannerSettings, build_problem, candidates, load_synergies, plan
from synergrasp.synthesis.selection import _palm_grasp, _thumb_opposes
from synergrasp.synthesis.variables import N_VARIABLES, WRIST_XYZ

HAND = hand_model()
#: The tests of mechanics plan with a fixed synergy set of hand-made DLR postures (the package's
#: provisional default before the generated study), independent of the shipped default.
TEMPLATES = Path(__file__).parents[1] / "data" / "synergies_templates.json"
SYN = load_synergies(TEMPLATES)


def _plan(name, **kw):
    return plan(catalogue_scene(name), SYN, PlannerSettings.flat(**kw))


def test_table_one_as_reconstructed():
    ball = catalogue_scene("ball").target
    b = table_one(ball, 0.2244, 0.10, [[-2, 2], [-1, 1]], "reconstructed")
    np.testing.assert_allclose(b.lower, [-2, -1, -0.2244, -0.13, 0.05, -math.pi / 4, -math.pi / 4, -math.pi / 4])
    np.testing.assert_allclose(b.upper, [2, 1, 0.0, -0.03, 0.16, math.pi / 4, math.pi / 4, math.pi / 4])
    # Case 2 (issue #8): the positions as in reconstructed, roll −70°…65°, pitch −15°…30°, yaw −90°…90°
    wide = table_one(ball, 0.2244, 0.10, [[-2, 2], [-1, 1]], "wide")
    np.testing.assert_allclose(wide.lower[:5], b.lower[:5])
    np.testing.assert_allclose(wide.upper[:5], b.upper[:5])
    np.testing.assert_allclose(np.degrees(wide.lower[5:]), [-70, -15, -90])
    np.testing.assert_allclose(np.degrees(wide.upper[5:]), [65, 30, 90])
    # "not above the object": the object's top, z_c + r for the ball, the lid for the standing cylinder
    cylinder = catalogue_scene("cylinder").target
    assert table_one(cylinder, 0.2244, 0.10, [[-2, 2], [-1, 1]], "reconstructed").upper[4] == pytest.approx(0.22)
    # the 5 cm cube's top (0.0500 m) lies below h_hand/2 (0.0501 m): z is the point h_hand/2, the rest stays free
    for mode in ("reconstructed", "paper"):
        cube = table_one(catalogue_scene("cube").target, 0.2244, 0.1002, [[-2, 2], [-2, 2]], mode)
        assert cube.lower[4] == cube.upper[4] == pytest.approx(0.0501)
        assert np.all(cube.upper[[0, 1, 2, 3, 5, 6, 7]] > cube.lower[[0, 1, 2, 3, 5, 6, 7]])
    cube_plan = _plan("cube", seed=0, iterations=200)
    assert cube_plan.wrist_world["xyz"][2] == pytest.approx(HAND.h_hand / 2) and cube_plan.collision_free
    with pytest.raises(SynthesisError, match="unknown bounds"):
        table_one(ball, 0.2244, 0.1, [[-2, 2], [-2, 2]], "narrow")


def test_table_one_literally():
    ball = catalogue_scene("ball").target  # r = 0.03 m, centre (0, 0, 0.13)
    b = table_one(ball, 0.2244, 0.10, [[-2, 2], [-1, 1]], "paper")
    np.testing.assert_allclose(b.lower[2:5], [-0.03 - 0.2244, -0.045, 0.05])
    np.testing.assert_allclose(b.upper[2:5], [0.03, -0.015, 0.16])
    np.testing.assert_allclose(np.degrees(b.lower[5:]), [-15, -15, -90])
    np.testing.assert_allclose(np.degrees(b.upper[5:]), [30, 30, 0])


def test_case_one_distance_sets_the_wrist_x_band():
    ball = catalogue_scene("ball").target
    paper = table_one(ball, 0.2244, 0.10, [[-2, 2], [-1, 1]], "reconstructed")
    assert table_one(ball, 0.2244, 0.10, [[-2, 2], [-1, 1]], "reconstructed", distance=None).to_dict() == paper.to_dict()
    bands = []
    for d in (0.03, 0.05, 0.08):
        b = table_one(ball, 0.2244, 0.10, [[-2, 2], [-1, 1]], "reconstructed", distance=d, l_palm=HAND.l_palm)
        mid = 0.5 * (b.lower[2] + b.upper[2])
        # at the band's middle and zero orientation the palm's front face is d short of the ball's near surface
        assert (ball.centre[0] - 0.03) - (mid + HAND.l_palm) == pytest.approx(d)
        np.testing.assert_allclose(b.lower[3:], paper.lower[3:])  # only x changes
        bands.append((b.lower[2], b.upper[2]))
    assert bands[0][0] >= bands[1][1] - 1e-12 and bands[1][0] > bands[2][1]  # farther is further back, no overlap
    with pytest.raises(SynthesisError, match="distance"):
        table_one(ball, 0.2244, 0.10, [[-2, 2], [-1, 1]], "reconstructed", distance=-0.01)
    p = _plan("ball", distance_m=0.05, iterations=200)
    lo, hi = p.settings["bounds_used"]["x"]
    assert lo <= p.wrist_world["xyz"][0] <= hi and hi - lo == pytest.approx(0.02)
    assert p.settings["distance_m"] == 0.05


def test_schedule_constants():
    assert _start_temperature(10.0) == pytest.approx(-5.0 / math.log(1 / 9))
    c = _cooling_constant(1000, 8)
    assert c == pytest.approx(math.log(1000) / 1000 ** 0.125)
    assert math.exp(-c * 1000 ** 0.125) == pytest.approx(1e-3)
    assert math.exp(-7.0) < 1e-3  # GraspIt!'s c = 7 is below the final ratio at k = 1


def test_every_sample_respects_the_bounds(rng):
    problem, _ = build_problem(catalogue_scene("ball"), SYN, PlannerSettings())
    lo, hi = problem.bounds.lower, problem.bounds.upper
    cur = rng.uniform(lo, hi, (300, 8))
    for decay in (1.0, 0.05, 1e-3):
        cand = _neighbours(cur, lo, hi, problem.free, np.ones(8) * decay, rng, problem.region)
        assert problem.bounds.contains(cand).all()
        cand, q, _ = _propose_batch_nb(cur, lo, hi, problem.free, np.ones(8), decay, 3, problem.kernel())
        assert problem.bounds.contains(cand).all()
        assert np.all(np.isfinite(q) | np.isinf(q))
    result = anneal(problem, AnnealSettings(iterations=300), seed=3)
    assert problem.bounds.contains(result.x)
    assert np.all(np.diff(result.trace) <= 0) and result.trace[-1] == result.q


def test_neighbours_are_drawn_in_the_free_region(rng):
    # the shipped set self-collides in ~45 % of its amplitude box: uniform draws land in cells that
    # collide at all four corners, neighbours (numpy and compiled, hot and cold) never do
    problem, _ = build_problem(catalogue_scene("cylinder"), SYN, PlannerSettings())
    region, lo, hi = problem.region, problem.bounds.lower, problem.bounds.upper
    uniform = rng.uniform(lo, hi, (2000, 8))
    assert (~region.open(uniform[:, :2])).mean() > 0.2
    cur = uniform[region.open(uniform[:, :2])][:400]
    kernel = problem.kernel()
    for decay in (1.0, 0.05, 1e-3):
        cand = _neighbours(cur, lo, hi, problem.free, np.ones(8) * decay, rng, region)
        assert region.open(cand[:, :2]).all() and problem.bounds.contains(cand).all()
        cand, _, _ = _propose_batch_nb(cur, lo, hi, problem.free, np.ones(8), decay, 0, kernel)
        assert region.open(cand[:, :2]).all() and problem.bounds.contains(cand).all()
    # the compiled cell test is the numpy one
    a = rng.uniform(lo[:2] - 0.3, hi[:2] + 0.3, (500, 2))
    assert [_open_cell_nb(x, y, *region.kernel_arrays()) for x, y in a] == region.open(a).tolist()
    result = anneal(problem, AnnealSettings(iterations=300), seed=5)
    assert np.isfinite(problem.costs(result.x)[0]) and problem.bounds.contains(result.x)


def test_determinism():
    problem, _ = build_problem(catalogue_scene("cylinder"), SYN, PlannerSettings())
    a = anneal(problem, AnnealSettings(iterations=300), seed=7)
    b = anneal(problem, AnnealSettings(iterations=300), seed=7)
    c = anneal(problem, AnnealSettings(iterations=300), seed=8)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.trace, b.trace)
    assert not np.array_equal(a.x, c.x)
    ba = anneal_batched(problem, AnnealSettings(iterations=100), chains=4, seed=1)
    bb = anneal_batched(problem, AnnealSettings(iterations=100), chains=4, seed=1)
    np.testing.assert_array_equal(ba.x, bb.x)
    assert ba.chain_q.shape == (4,) and ba.q == ba.chain_q.min()


def test_annealing_improves_q_and_never_collides():
    problem, _ = build_problem(catalogue_scene("ball"), SYN, PlannerSettings())
    for temperature in ("eq5", "100", "vector"):
        r = anneal(problem, AnnealSettings(iterations=400, temperature=temperature), seed=0)
        assert r.q < r.q_start
        Q, hit = problem.evaluate(r.x[None])
        assert not hit[0] and Q[0] == pytest.approx(r.q)


@pytest.mark.parametrize("name", ["ball", "cylinder"])
def test_default_bounds_admit_a_collision_free_grasp_with_three_contacts(name):
    found = []
    for seed in range(4):
        p = _plan(name, seed=seed)
        found.append(p.collision_free and p.contacts >= 3)
        if found[-1]:
            break
    assert any(found)


@pytest.mark.parametrize("name", ["ball", "cylinder"])
def test_case_one_distance_lets_the_thumb_oppose(name):
    """With the palm's leading edge 3–5 cm short of the object the thumb closes against the fingers."""
    ok = 0
    for seed in range(3):
        p = _plan(name, seed=seed, distance_m=0.04)
        thumb = any(c["link"].startswith("thumb") for c in p.closed_contacts)
        ok += bool(p.collision_free and p.contacts >= 3 and p.epsilon > 0 and thumb)
    assert ok >= 2


def test_closing_stops_at_the_surface():
    scene = catalogue_scene("cylinder")
    p = _plan("cylinder", seed=1)
    q = np.array([p.preshape[n] for n in JOINT_NAMES])
    R = rpy_to_matrix(p.wrist_world["rpy"])
    t = np.array(p.wrist_world["xyz"])
    closed = close_hand(HAND, scene, q, R, t)
    seg = HAND.forward_placed(closed.q, R, t).segments[0]
    exact = segment_clearance(scene.target, seg[:, 0], seg[:, 1]) - HAND.radius
    assert exact.min() >= -0.001                  # nothing interpenetrates beyond 1 mm
    flex = np.array([not n.endswith("_abd") for n in JOINT_NAMES])
    assert np.all(closed.q[flex] >= q[flex] - 1e-12)  # fingers only flex (the thumb's abduction turns to oppose)
    touching = [c for c in closed.contacts if c["link"] != "palm"]
    assert len(touching) >= 3
    for c in touching:
        assert abs(scene.target.signed_distance(c["point"])) < 1e-9
    assert np.all(closed.q <= HAND.upper + 1e-12)


@pytest.mark.parametrize("name,seed", [("ball", 0), ("cylinder", 2), ("ball", 5)])
def test_every_finger_closes_until_it_is_stopped(name, seed):
    """Simultaneous closing: each finger ends touching (the object within 1 mm) or blocked by another part,
    or at its limits; a finger whose proximal link alone stopped has wrapped its distal links on."""
    scene = catalogue_scene(name)
    p = _plan(name, seed=seed, iterations=300)
    R, t = rpy_to_matrix(p.wrist_world["rpy"]), np.array(p.wrist_world["xyz"])
    q = np.array([p.closed[n] for n in JOINT_NAMES])
    rep = check(HAND, HAND.forward_placed(q, R, t), scene)
    stopped = (rep.link_solid[0] <= 0.0011) | (rep.link_other[0] <= -0.001 + 0.0011)
    for f in range(5):
        mcp, pip = 3 * f + 1, 3 * f + 2
        at_limit = q[pip] >= HAND.upper[pip] - 1e-9
        assert stopped[3 * f:3 * f + 3].any() or (at_limit and q[mcp] >= HAND.upper[mcp] - 1e-9), JOINT_NAMES[mcp]
        if stopped[3 * f] and not stopped[3 * f + 1:3 * f + 3].any():
            assert at_limit, f"{JOINT_NAMES[pip]} stopped although only the proximal link touched"


def test_thumb_abduction_turns_to_face_the_object():
    for a0 in (-0.2, 0.0, 0.15):
        xb, yb, zb = HAND.base_R[0].T
        core = HAND.base_p[0] + 0.06 * (np.cos(a0) * xb + np.sin(a0) * yb) + 0.04 * zb  # in the abducted flexion plane
        ball = Sphere(0.02, core + np.array([0.0, 0.0, 0.5]))
        R = np.eye(3)
        t = np.array([0.0, 0.0, 0.5])
        assert _opposition_abduction(HAND, ball, R, t) == pytest.approx(a0, abs=1e-5)  # 6-digit datasheet rotations
    far = Sphere(0.02, HAND.base_p[0] + 0.06 * (np.cos(1.0) * xb + np.sin(1.0) * yb))
    assert _opposition_abduction(HAND, far, np.eye(3), np.zeros(3)) == pytest.approx(HAND.upper[0])


def test_epsilon():
    ball = Sphere(0.03, [0, 0, 0])
    dirs = np.array([[1, 1, 1], [-1, -1, 1], [-1, 1, -1], [1, -1, -1]], float) / math.sqrt(3)
    assert epsilon_quality(0.03 * dirs, dirs, ball.centre) > 0.01
    assert epsilon_quality(0.03 * dirs[:1], dirs[:1], ball.centre) == 0.0
    one_side = np.array([[0, -1, 0], [0.2, -0.98, 0], [-0.2, -0.98, 0]])
    assert epsilon_quality(0.03 * one_side, one_side, ball.centre) == 0.0


def test_fixed_and_free_wrist_modes():
    wrist = (-0.12, -0.075, 0.12, 0.0, 0.0, 0.0)
    fixed = _plan("ball", fixed_wrist=wrist, iterations=300)
    np.testing.assert_allclose(fixed.wrist_world["xyz"] + fixed.wrist_world["rpy"], wrist)
    assert fixed.settings["dimension"] == 2
    assert fixed.collision_free and fixed.quality < fixed.trace[0] + 1e-12
    free = _plan("ball", iterations=300)
    b = free.settings["bounds_used"]
    for i, v in enumerate(free.wrist_world["xyz"]):
        lo, hi = b[("x", "y", "z")[i]]
        assert lo <= v <= hi
    assert free.settings["dimension"] == 8
    assert GraspPlan.from_dict(free.to_dict()) == free


def test_plan_contents():
    p = _plan("cylinder", iterations=300)
    assert len(p.preshape_contacts) == 11 and len(p.trace) == 300
    assert set(p.preshape) == set(JOINT_NAMES)
    assert p.grasp_type in ("power", "tridigital", "lateral", "other", "none")
    # the robot base frame is the world shifted by the default base position
    xyz = np.array(p.wrist_world["xyz"]) - np.array(p.settings["robot_base_world"]["xyz"])
    np.testing.assert_allclose(p.wrist_robot_base["xyz"], xyz, atol=1e-12)
    assert np.array(p.settings["mount"]).shape == (4, 4)


def test_start_orientation_outside_the_bounds_is_clipped_with_a_warning():
    problem, notes = build_problem(catalogue_scene("ball"), SYN, PlannerSettings(wrist_rpy_start=(2.0, 0.0, 0.0)))
    assert notes and "clipped" in notes[0]
    assert problem.x0[5] == pytest.approx(math.pi / 4)


def test_bad_input_is_clear(tmp_path):
    with pytest.raises(SynthesisError, match="positive"):
        Sphere(-0.03)
    with pytest.raises(SynthesisError, match="positive"):
        Cylinder(0.04, -0.2)
    with pytest.raises(SynthesisError, match="below the table"):
        catalogue_scene("cylinder", at=[0, 0, 0.05])
    other = Synergies(hand="human_17", joint_names=[f"j{i}" for i in range(15)], mean=np.zeros(15),
                      eigengrasps=np.eye(15)[:2], explained_variance_ratio=[0.5, 0.3], amplitude_limits=[[-2, 2]] * 2,
                      wrist_rpy_start=[0, 0, 0])
    path = tmp_path / "human.json"
    other.save(path)
    with pytest.raises(SynthesisError, match="not 'dlr_hit_hand_ii'"):
        load_synergies(path)
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    with pytest.raises(SynthesisError, match="mesh"):
        load_mesh(empty)
    garbage = tmp_path / "garbage.stl"
    garbage.write_text("solid nonsense\n facet normal what\nendsolid\n")
    with pytest.raises(SynthesisError, match="mesh"):
        load_mesh(garbage)
    import trimesh

    open_mesh = trimesh.creation.box([0.05, 0.05, 0.05])
    open_mesh.update_faces(np.arange(len(open_mesh.faces)) > 1)
    hole = tmp_path / "hole.stl"
    open_mesh.export(hole)
    holed = load_mesh(hole)                                  # not watertight: its inside by winding numbers
    assert holed.signed_distance(holed.centre[None])[0] < 0
    big = tmp_path / "big.stl"
    trimesh.creation.box([100.0, 100.0, 100.0]).export(big)
    for args in (["--object", str(big)], ["--object", str(hole), "--at", "0,0,-0.01"],
                 ["--object", "ball", "--density", "0"], ["--object", "ball", "--density", "-5"]):
        assert main(["synthesize", *args, "-o", str(tmp_path / "p.json")]) == 1
    assert main(["synthesize", "--object", "ball", "--at", "0,0,-0.1", "-o", str(tmp_path / "p.json")]) == 1
    assert main(["synthesize", "--object", str(empty), "-o", str(tmp_path / "p.json")]) == 1
    assert main(["synthesize", "--object", "ball", "--synergies", str(path), "-o", str(tmp_path / "p.json")]) == 1
    assert main(["synthesize", "--object", "ball", "--distance", "1", "-o", str(tmp_path / "p.json")]) == 1   # beyond Table I
    assert not (tmp_path / "p.json").exists()


def test_mesh_object_sdf_and_planning(tmp_path):
    import trimesh

    ico = trimesh.creation.icosphere(subdivisions=2, radius=0.035)
    path = tmp_path / "ball.stl"
    ico.export(path)
    mesh = load_mesh(path)
    assert mesh.bottom == pytest.approx(0.0, abs=1e-9)
    pts = np.array([[0.1, 0, mesh.centre[2]], mesh.centre, [0, 0.0, mesh.centre[2] + 0.05]])
    d = mesh.signed_distance(pts)
    ref = Sphere(0.035, mesh.centre).signed_distance(pts)
    np.testing.assert_allclose(d, ref, atol=0.002)
    assert d[1] < 0
    np.testing.assert_allclose(mesh.normal(pts[:1]), [[1, 0, 0]], atol=0.05)
    out = tmp_path / "mesh_plan.json"
    assert main(["synthesize", "--object", str(path), "--at", "0,0,0.12", "--iterations", "15", "-o", str(out),
                 "--synergies", str(TEMPLATES)]) == 0
    p = load_plan(out)
    assert p.object["kind"] == "mesh" and len(p.trace) == 15


def test_cli_writes_a_valid_plan_and_a_recording(tmp_path, capsys):
    out = tmp_path / "plan.json"
    rrd = tmp_path / "grasp.rrd"
    syn = ["--synergies", str(TEMPLATES)]
    assert main(["synthesize", "--object", "cylinder", "-o", str(out), "--iterations", "200", "--seed", "2",
                 "--rrd", str(rrd), "--json", *syn]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    p = load_plan(out)
    assert summary["quality"] == pytest.approx(p.quality) and p.seed == 2
    from synergrasp.viz import entity_paths

    paths = entity_paths(rrd)
    expected = {"/synthesis/world/object", "/synthesis/quality/best_q", "/synthesis/contacts/preshape",
                "/synthesis/contacts/preshape_normals", "/synthesis/contacts/closed", "/synthesis/hand/preshape/links",
                "/synthesis/hand/closed/links", "/synthesis/hand/closed/fingers", "/synthesis/hand/preshape/palm"}
    assert expected <= paths, expected - paths
    ball_rrd = tmp_path / "ball.rrd"
    assert main(["synthesize", "--object", "ball", "-o", str(out), "--iterations", "50", "--distance", "0.05",
                 "--rrd", str(ball_rrd), *syn]) == 0
    assert "/synthesis/world/obstacles/0" in entity_paths(ball_rrd)  # the stand
    assert load_plan(out).settings["distance_m"] == 0.05
    assert main(["synthesize", "--object", "ball", "-o", str(out), "--iterations", "100", "--bounds", "wide",
                 "--temperature", "vector", "--fixed-wrist=-0.12,-0.075,0.12,0,0,0", *syn]) == 0
    assert load_plan(out).settings["fixed_wrist"] == [-0.12, -0.075, 0.12, 0, 0, 0]
    assert main(["synthesize", "--object", "ball", "-o", str(out), "--iterations", "50", "--start-rpy", "0.1,0,0.2",
                 "--chains", "3", *syn]) == 0
    assert load_plan(out).settings["wrist_rpy_start"] == [0.1, 0.0, 0.2]
    assert main(["synthesize", "--object", "ball", "-o", str(out), "--start-rpy", "0.1,0"]) == 1
    with pytest.raises(FormatError):
        GraspPlan.from_dict({"format": "synergrasp.plan/1"})


def test_shipped_default_synergies_plan_a_collision_free_grasp():
    syn = load_synergies()
    assert syn.source.get("kind") == "pca" and not syn.source.get("provisional", False)
    for name in ("ball", "cylinder"):
        p = plan(catalogue_scene(name), syn, PlannerSettings(seed=0))
        assert p.collision_free and len(p.closed_contacts) >= 1, name
        assert p.settings["synergies_source"]["kind"] == "pca"


def test_postures_stay_within_the_software_limits():
    """The robot clips mcp/pip to their 5° software lower limits: the planner never goes below them."""
    data = json.loads(datasheet().read_text())
    soft = data["software_lower_limits"]
    for k, name in enumerate(JOINT_NAMES):
        joint = name.split("_")[1]
        assert HAND.lower[k] == pytest.approx(max(data["joint_limits"][joint][0], soft.get(joint, -np.inf)))
    assert HAND.lower[1] == pytest.approx(math.radians(5.0))
    very_open = HAND.posture(SYN, [-2.0, 0.0])
    assert np.all(very_open >= HAND.lower - 1e-12) and np.any(np.isclose(very_open, math.radians(5.0)))
    p = _plan("ball", seed=1, iterations=300)
    for key in ("preshape", "closed"):
        q = np.array([getattr(p, key)[n] for n in JOINT_NAMES])
        assert np.all(q >= HAND.lower - 1e-12) and np.all(q <= HAND.upper + 1e-12), key


def test_the_chain_keeps_its_best_distinct_collision_free_states():
    problem, _ = build_problem(catalogue_scene("cylinder"), SYN, PlannerSettings())
    settings = AnnealSettings(iterations=400, keep=8, min_separation=0.05)
    r = anneal(problem, settings, seed=4)
    assert 2 <= len(r.kept_q) <= 8 and r.kept_x.shape == (len(r.kept_q), 8)
    assert r.kept_q[0] == r.q and np.array_equal(r.kept_x[0], r.x)
    assert np.all(np.diff(r.kept_q) >= 0)
    Q, hit = problem.evaluate(r.kept_x)
    assert not hit.any()
    np.testing.assert_allclose(Q, r.kept_q, rtol=1e-9, atol=1e-9)
    span = problem.bounds.upper - problem.bounds.lower
    apart = np.abs(r.kept_x[:, None] - r.kept_x[None]) / span
    np.fill_diagonal(apart[..., 0], np.inf)
    assert np.all(apart.max(-1)[~np.eye(len(r.kept_q), dtype=bool)] > 0.05)  # pairwise distinct
    b = anneal_batched(problem, AnnealSettings(iterations=50), chains=3, seed=0)
    assert b.kept_q[0] == b.q and np.all(np.diff(b.kept_q) >= 0) and len(b.kept_q) == 3


def test_the_final_choice_prefers_a_grasp_that_holds():
    held = 0
    for seed in range(3):
        p = _plan("ball", seed=seed, iterations=400)
        sel = p.selection
        assert sel["closings"] <= sel["chains"] * PlannerSettings().selection.max_closings and sel["rank"] < PlannerSettings().selection.max_closings
        assert p.quality >= sel["best_q"] - 1e-12  # the choice may trade Q for a grasp that holds
        if sel["holds"]:
            held += 1
            R, t = rpy_to_matrix(p.wrist_world["rpy"]), np.array(p.wrist_world["xyz"])
            centre = R.T @ (np.array(p.object["centre"]) - t)
            if sel["kind"] == "palm":
                assert _palm_grasp(p.closed_contacts, centre, HAND)
            else:
                assert sel["kind"] == "force closure" and p.epsilon > 0 and _thumb_opposes(p.closed_contacts)
            assert not any("hold" in w for w in p.warnings)
    assert held >= 2


def test_no_grasp_that_holds_anneals_further_chains_then_keeps_the_best_q():
    # the object at the fingertips (Case 1, 5 cm) is no palm grasp, and nothing opposes by more than 180°
    settings = dict(seed=0, iterations=200, distance_m=0.05, opposition_angle=math.pi, restarts=2)
    p = plan(catalogue_scene("ball"), SYN, PlannerSettings.flat(**settings))
    sel = p.selection
    assert sel["chains"] == 3 and not sel["holds"] and sel["kind"] == "none" and sel["rank"] == 0
    assert sel["chain_seed"] in (0, 7919, 2 * 7919)
    assert p.quality == pytest.approx(sel["best_q"]) and any("holds" in w for w in p.warnings)
    firsts = [plan(catalogue_scene("ball"), SYN, PlannerSettings.flat(**{**settings, "seed": s, "restarts": 0})).quality
              for s in (0, 7919, 2 * 7919)]
    assert p.quality == pytest.approx(min(firsts))   # the best Q over the three chains


def test_candidates_start_with_the_plan_then_every_holding_state_then_the_best_q():
    settings = PlannerSettings.flat(seed=1, iterations=300, restarts=1)
    first = plan(catalogue_scene("ball"), SYN, settings)
    every = list(candidates(catalogue_scene("ball"), SYN, settings))
    assert every[0].wrist_world == first.wrist_world and every[0].closed == first.closed
    sels = [p.selection for p in every]
    assert all(s["holds"] for s in sels[:-1]) and not sels[-1]["holds"] and sels[-1]["kind"] == "none"
    assert any("holds" in w for w in every[-1].warnings) and not any("holds" in w for w in every[0].warnings)
    chains = [s["chain_seed"] for s in sels[:-1]]
    assert chains == sorted(chains, key=[1, 1 + 7919].index)          # chain after chain
    for seed in (1, 1 + 7919):                                        # palm grasps first, each in Q order
        ranks = [(s["kind"] != "palm", s["rank"]) for s in sels[:-1] if s["chain_seed"] == seed]
        assert ranks == sorted(ranks) and len(set(ranks)) == len(ranks)
    assert [s["closings"] for s in sels] == sorted(s["closings"] for s in sels)   # the work so far, growing


def test_palm_grasp_rule():
    """Fingers that wrap the object over the palm hold it; a proximal link pushing, or an object out
    beyond the finger bases, do not (the robot's lifts, selection.py)."""
    def c(link):
        return {"link": link, "point": [0, 0, 0], "normal": [1, 0, 0]}

    over_palm = np.array([0.10, 0.045, 0.0])
    wrap = [c("middle_distal"), c("ring_distal"), c("thumb_distal")]
    assert _palm_grasp(wrap, over_palm, HAND)
    assert _palm_grasp(wrap + [c("palm"), c("little_medial")], over_palm, HAND)
    assert not _palm_grasp(wrap + [c("ring_proximal")], over_palm, HAND)       # a proximal link pushes it out
    assert not _palm_grasp(wrap, np.array([0.13, 0.045, 0.0]), HAND)            # beyond the finger bases
    assert not _palm_grasp([c("middle_distal"), c("thumb_distal")], over_palm, HAND)  # one long finger
    assert not _palm_grasp([], over_palm, HAND)


def test_thumb_opposition_filter():
    def c(link, n):
        return {"link": link, "point": [0, 0, 0], "normal": list(n)}

    opposed = [c("thumb_distal", [0, 1, 0]), c("index_distal", [0, -1, 0]), c("middle_distal", [0.3, -0.95, 0])]
    assert _thumb_opposes(opposed)
    assert not _thumb_opposes(opposed[:2])                                   # fewer than 3 contacts
    assert not _thumb_opposes([c("index_distal", [0, -1, 0])] * 3)            # no thumb
    one_side = [c("thumb_distal", [0, 0, 1]), c("index_distal", [0, -1, 0]), c("ring_distal", [0.1, -1, 0])]
    assert not _thumb_opposes(one_side)                                       # 90°: not opposing


@pytest.mark.parametrize("mesh_target", [False, True])
def test_closing_stops_at_the_stand(mesh_target, tmp_path):
    """A finger closing towards an obstacle (the stand) stops at it, for compiled and mesh scenes alike."""
    R, t = np.eye(3), np.array([0.0, 0.0, 0.3])
    q_open = HAND.lower.copy()
    q_mid = q_open.copy()
    q_mid[4:6] = (0.6, 0.4)  # the index half closed
    mid = HAND.forward_placed(q_mid, R, t).segments[0, 5]
    stand = Sphere(0.008, 0.5 * (mid[0] + mid[1]))
    far = [0.6, 0.6, 0.3]
    if mesh_target:
        import trimesh

        trimesh.creation.icosphere(subdivisions=1, radius=0.03).export(tmp_path / "s.stl")
        target = load_mesh(tmp_path / "s.stl").at(far)
    else:
        target = Sphere(0.03, far)
    closed = close_hand(HAND, Scene("probe", target, (stand,)), q_open, R, t)
    seg = HAND.forward_placed(closed.q, R, t).segments[0]
    clearance = segment_clearance(stand, seg[:, 0], seg[:, 1]) - HAND.radius
    assert clearance.min() >= -1e-3
    assert clearance[3:6].min() < 2e-3                 # the index stopped at the stand ...
    assert closed.q[4] < HAND.upper[4] - 0.1            # ... well before its limit
    assert closed.contacts == []                        # the stand is no contact with the object


def test_a_start_that_meets_the_object_every_time_is_one_line_naming_it():
    from synergrasp.synthesis.annealing import _describe_failure

    scene = catalogue_scene("ball")
    problem, _ = build_problem(scene, load_synergies(), PlannerSettings())
    X = np.random.default_rng(0).uniform(problem.bounds.lower, problem.bounds.upper, (50, N_VARIABLES))
    X[:, WRIST_XYZ] = scene.target.centre   # the wrist inside the ball: every draw meets it
    message = _describe_failure(problem, problem.region, X, 50)
    assert "\n" not in message and message.startswith("no collision-free start in 50 draws")
    assert "every draw meets the ball or its stand (100 %" in message
