"""The hold predictor (synthesis/hold.py): known answers of the LP, the torque maps, real grasps."""

import numpy as np
import pytest

from synergrasp.errors import FormatError, SynthesisError
from synergrasp.hardware import PAD_FRICTION, load_hand
from synergrasp.robot.mjcf import SceneSettings
from synergrasp.robot.plans import handbuilt_plan
from synergrasp.robot_hand.model import JOINT_NAMES, hand_model
from synergrasp.rotations import rpy_to_matrix
from synergrasp.synthesis.closing import close_hand
from synergrasp.synthesis.hold import GRAVITY, HoldCase, HoldSettings, hold_case, hold_margins, _torque_limits, _torque_maps
from synergrasp.synthesis.objects import catalogue_scene
from synergrasp.synthesis.plan import GraspPlan

HAND = hand_model()


def _pinch(lever=0.05, half_width=0.03, mass=0.2):
    """Two opposed contacts on a box's ±x faces; each contact's normal force N costs one MCP
    (thumb's, index's) lever·N, so N ≤ 1.15 N·m / lever."""
    points = np.array([[half_width, 0, 0], [-half_width, 0, 0]], dtype=float)
    normals = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    maps = np.zeros((2, 20, 3))
    maps[0, 1] = -lever * normals[0]         # thumb mcp: τ = lever · (f · inward normal)
    maps[1, 5] = -lever * normals[1]         # index mcp
    return HoldCase(points, normals, maps, mass, np.zeros(3))


@pytest.mark.parametrize("mu", [1.0, 0.3])
def test_two_opposed_contacts_known_answer(mu):
    # N ≤ N_max per contact. Push ±x: one contact takes the push, the other's friction (≤ μN) half the
    # weight: k (1 + 1/(2μ)) m g ≤ N_max. Push down (+weight): μ N_max ≥ k m g. Sideways: √2 μ N_max ≥ k m g.
    case, m = _pinch(), 0.2
    n_max = load_hand().effort[JOINT_NAMES.index("thumb_mcp")] / 0.05
    expected = min(mu * n_max, 2 * mu * n_max / (2 * mu + 1), np.sqrt(2) * mu * n_max) / (m * GRAVITY)
    assert hold_margins([case], HoldSettings(friction=mu))[0] == pytest.approx(expected, rel=1e-6)
    # a heavier object: the margin scales as 1/m, and past the torques' reach it is below 1
    heavy = HoldCase(case.points, case.normals, case.torque_maps, m * expected * 2, case.mass_centre)
    assert hold_margins([heavy], HoldSettings(friction=mu))[0] == pytest.approx(0.5, rel=1e-6)


def test_contacts_that_all_push_one_way_are_rejected():
    # three fingertips on the object's −y face, pushing it towards +y: nothing resists a push along −y... nor holds it
    points = np.array([[0.01, -0.03, 0.0], [-0.01, -0.03, 0.01], [0.0, -0.03, -0.01]])
    normals = np.tile([0.0, -1.0, 0.0], (3, 1))
    maps = np.zeros((3, 20, 3))
    for i, row in enumerate((1, 5, 9)):
        maps[i, row] = [0.0, 0.05, 0.0]
    case = HoldCase(points, normals, maps, 0.1, np.zeros(3))
    assert hold_margins([case])[0] == 0.0
    # the same three with a palm contact opposite them: held (the palm's force is the arm's, unbounded)
    palm = HoldCase(np.vstack([points, [0.0, 0.03, 0.0]]), np.vstack([normals, [0.0, 1.0, 0.0]]),
                    np.concatenate([maps, np.zeros((1, 20, 3))]), 0.1, np.zeros(3))
    assert hold_margins([palm])[0] >= 1.0
    assert hold_margins([]).shape == (0,)
    empty = HoldCase(np.empty((0, 3)), np.empty((0, 3)), np.empty((0, 20, 3)), 0.1, np.zeros(3))
    np.testing.assert_array_equal(hold_margins([empty, case, palm]), [0.0, 0.0, hold_margins([palm])[0]])


def test_torque_maps_are_the_contact_jacobians():
    # τ = Jᵀ f: a map's row for joint j is ∂p/∂q_j of a point fixed on the link (the fingertip here, on
    # the distal link), the PIP's row moving the coupled DIP too
    rng = np.random.default_rng(3)
    q = HAND.clamp(rng.uniform(HAND.lower, HAND.upper))
    R, t = rpy_to_matrix(np.array([0.2, -0.1, 0.4])), np.array([0.1, -0.2, 0.15])
    tip = HAND.forward_placed(q, R, t).joints[0, :, 3]            # (5, 3)
    links = ["thumb_distal", "index_distal", "middle_distal", "ring_distal", "little_distal"]
    maps = _torque_maps(HAND, q, R, t, links, tip)
    for f in range(5):
        for kind, row in (("abd", 0), ("mcp", 1), ("pip", 2)):
            j = 3 * f + ("abd", "mcp", "pip").index(kind)
            dq = np.zeros(15)
            dq[j] = 1e-6
            jac = (HAND.forward_placed(q + dq, R, t).joints[0, f, 3] - HAND.forward_placed(q - dq, R, t).joints[0, f, 3]) / 2e-6
            np.testing.assert_allclose(maps[f, 4 * f + row], jac, atol=1e-6)
        assert np.all(maps[f, [r for r in range(20) if r // 4 != f]] == 0)   # no other finger pays
    assert np.all(_torque_maps(HAND, q, R, t, ["palm"], tip[:1]) == 0)
    np.testing.assert_allclose(_torque_limits()[:4], [15.0, 1.15, 0.6, 0.35])   # the datasheet's


def _handbuilt_case(name):
    p = handbuilt_plan(name)
    scene = catalogue_scene(name)
    R, t = rpy_to_matrix(np.array(p.wrist_world["rpy"])), np.array(p.wrist_world["xyz"])
    closed = close_hand(HAND, scene, np.array([p.preshape[n] for n in JOINT_NAMES]), R, t)
    return hold_case(HAND, closed.q, R, t, closed.contacts, scene.target.volume * 300.0, scene.target.mass_centre), closed


def test_the_handbuilt_ball_grasp_is_predicted_to_hold():
    # the grasp the simulation holds through all six pushes (test_robot_sim): thumb against the little finger
    case, closed = _handbuilt_case("ball")
    assert {c["link"].split("_")[0] for c in closed.contacts} >= {"thumb", "little"}
    margin = hold_margins([case])[0]
    assert margin >= 1.0
    # three contacts on a sphere hold it by friction: a nearly frictionless hand cannot; batched equals one by one
    assert hold_margins([case], HoldSettings(friction=1e-3))[0] < 1.0
    np.testing.assert_allclose(hold_margins([case, case]), [margin, margin])


def test_the_simulation_and_the_predictor_share_the_friction():
    assert SceneSettings().friction == PAD_FRICTION == HoldSettings().friction


def test_hold_settings_and_the_plan_field_are_checked():
    for bad in (dict(friction=0.0), dict(cone_edges=2), dict(required=0.0), dict(max_load=0.5)):
        with pytest.raises(SynthesisError):
            HoldSettings(**bad)
    p = handbuilt_plan("ball")
    data = p.to_dict()
    assert "hold_margin" not in data                       # optional: a file without it reads
    with_margin = GraspPlan.from_dict(data | {"hold_margin": 2.5})
    assert with_margin.hold_margin == 2.5 and GraspPlan.from_dict(with_margin.to_dict()).hold_margin == 2.5
    for bad in (-1.0, "a", float("nan")):
        with pytest.raises(FormatError, match="hold_margin"):
            GraspPlan.from_dict(data | {"hold_margin": bad})


def test_the_hold_rank_orders_the_closed_states_by_margin():
    from synergrasp.synthesis.planner import PlannerSettings, candidates, load_synergies, plan
    from synergrasp.synthesis.selection import SelectionSettings

    syn = load_synergies()
    every = list(candidates(catalogue_scene("ball"), syn, PlannerSettings.flat(seed=2, iterations=200, rank="hold"),
                            every=True))
    first = plan(catalogue_scene("ball"), syn, PlannerSettings.flat(seed=2, iterations=200, rank="hold"))
    sels = [p.selection for p in every]
    assert len(every) == SelectionSettings().max_closings and len({s["rank"] for s in sels}) == len(sels)
    assert all(p.hold_margin == s["margin"] and s["holds"] == (s["margin"] >= 1.0) for p, s in zip(every, sels))
    order = [(not s["holds"], -s["margin"], s["rank"]) for s in sels]
    assert order == sorted(order)                       # holding first, then by margin, ties in Q order
    assert every[0].closed == first.closed and first.timings["hold_cpu_ms"] > 0
    t = first.timings
    assert t["total_ms"] == pytest.approx(sum(t[f"{k}_ms"] for k in ("field", "anneal", "closing", "epsilon", "hold", "setup")))
    with pytest.raises(SynthesisError, match="rank"):
        PlannerSettings.flat(rank="best")


def test_bench_studies_are_named_per_stage():
    from synergrasp.cli import main

    assert main(["bench", "synth", "--study", "hold"]) == 1      # robot's study, not synth's
    assert main(["bench", "robot", "--study", "broad"]) == 1     # track's


def test_the_envelop_adds_the_palm_where_the_executor_brings_it():
    from synergrasp.synthesis.hold import enveloped

    ball = catalogue_scene("ball").target                    # r = 3 cm at (0, 0, 0.13)
    R = np.eye(3)                                            # palm towards +Y
    face_y = HAND.palm_centre[1] + HAND.palm_half[1]
    t = np.array([-0.05, -0.03 - face_y - 0.02, 0.13])       # the palm's face 2 cm short of the ball
    fingers = [{"link": "index_distal", "point": [0.0, 0.03, 0.13], "normal": [0.0, 1.0, 0.0]}]
    out = enveloped(HAND, ball, R, t, fingers)
    assert out[:1] == fingers and out[1]["link"] == "palm"
    np.testing.assert_allclose(out[1]["point"], [0.0, -0.03, 0.13], atol=5e-3)    # near side (samples 1 cm apart)
    assert out[1]["normal"][1] < -0.99                                            # facing the palm
    assert enveloped(HAND, ball, R, t, fingers, envelop_m=0.0) == fingers          # no envelop
    assert enveloped(HAND, ball, R, t - [0, 0.1, 0], fingers) == fingers            # 12 cm short: beyond it
    with_palm = fingers + [{"link": "palm", "point": [0.0, -0.03, 0.13], "normal": [0.0, -1.0, 0.0]}]
    assert enveloped(HAND, ball, R, t, with_palm) == with_palm                       # the palm already touches


def test_closing_divergence_compares_the_planned_closing_with_the_simulated_one():
    from types import SimpleNamespace

    from synergrasp.bench.held import closing_divergence, divergence_summary, sim_link

    assert [sim_link(n) for n in ("thumb_proximal", "index_medial", "ring_distal", "palm")] == [
        "thumb_mcp_link", "index_pip_link", "ring_dip_link", "palm_box"]
    closed = {n: 0.3 for n in JOINT_NAMES}
    sim = dict(closed, index_mcp=0.8, index_abd=1.0)          # abductions are left out
    plan = SimpleNamespace(closed=closed, closed_contacts=[{"link": "thumb_distal"}, {"link": "index_distal"}])
    report = SimpleNamespace(closed_posture=sim, closed_links=["index_dip_link", "palm_box", "ring_mcp_link"],
                             contact_loads_closed={"table": {"normal_n": 3.0}, "palm_box": {"normal_n": 1.0}},
                             object_moved_before_lift_m=0.012, envelop_travel_m=0.03,
                             support_load_n={"approach": 2.0, "closed": 9.0, "enveloped": 12.5})
    d = closing_divergence(plan, report)
    assert d["joint_error_max_rad"] == pytest.approx(0.5) and d["joint_error_mean_rad"] == pytest.approx(0.05)
    assert d["links_shared"] == ["index_dip_link"] and d["links_planned_only"] == ["thumb_dip_link"]
    assert d["links_sim_only"] == ["palm_box", "ring_mcp_link"] and d["links_jaccard"] == pytest.approx(0.25)
    assert d["object_moved_mm"] == pytest.approx(12.0) and d["envelop_mm"] == pytest.approx(30.0)
    assert d["support_load_share"] == pytest.approx(0.75)
    assert d["support_added_closing_n"] == pytest.approx(7.0) and d["support_added_envelop_n"] == pytest.approx(3.5)
    rows = [{"held": True, "divergence": d}, {"held": False, "refused": "unreachable"}]
    s = divergence_summary(rows)
    assert s["plans"] == 1 and s["median_links_jaccard_held"] == pytest.approx(0.25)
    assert np.isnan(s["median_links_jaccard_not_held"]) and s["plans_missing_a_planned_link"] == 1
    assert s["median_support_added_closing_n"] == pytest.approx(7.0)
    # a report without the field (an older file): NaN, not an error
    older = closing_divergence(plan, SimpleNamespace(**{**report.__dict__, "support_load_n": None}))
    assert np.isnan(older["support_added_closing_n"]) and np.isnan(older["support_added_envelop_n"])
    assert divergence_summary([{"held": False, "refused": "x"}]) == {"plans": 0}
