"""The DLR/HIT Hand II's URDF (robot/hand_urdf.py) against the project's own hand model, and the dex-retargeting peer."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from synergrasp.hardware import HAND_FINGERS, HAND_JOINT_NAMES
from synergrasp.robot.hand_urdf import ROOT_LINK, hand_urdf, tip_link, write_hand_urdf
from synergrasp.robot_hand.model import forward_hand_frame, hand_model

LINKS = ("proximal", "medial", "distal", "tip")   # the links starting at the MCP, PIP, DIP joints and the fingertip


@pytest.fixture(scope="module")
def urdf(tmp_path_factory):
    yourdfpy = pytest.importorskip("yourdfpy")
    path = write_hand_urdf(tmp_path_factory.mktemp("urdf") / "dlr_hit_hand_ii.urdf")
    return yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True)


def test_urdf_forward_kinematics_equals_the_hand_model(urdf, rng):
    hand = hand_model()
    for q in rng.uniform(hand.lower, hand.upper, size=(20, 15)):
        urdf.update_cfg(dict(zip(HAND_JOINT_NAMES, q)))
        joints = forward_hand_frame(hand, q).joints   # (5, 4, 3): MCP, PIP, DIP, tip
        for f, finger in enumerate(HAND_FINGERS):
            for k, link in enumerate(LINKS):
                got = urdf.get_transform(f"{finger}_{link}", ROOT_LINK)[:3, 3]
                # the datasheet's base rotations are rounded to 6 digits (not quite orthonormal): ~3e-8 m
                np.testing.assert_allclose(got, joints[f, k], atol=1e-6)


def test_urdf_joints_limits_and_coupled_distal_joint(urdf):
    hand = hand_model()
    assert list(urdf.actuated_joint_names) == list(HAND_JOINT_NAMES)   # the distal joints mimic, not actuated
    for name, lo, hi in zip(HAND_JOINT_NAMES, hand.lower, hand.upper):
        limit = urdf.joint_map[name].limit
        assert (limit.lower, limit.upper) == pytest.approx((lo, hi))
    for finger in HAND_FINGERS:
        mimic = urdf.joint_map[f"{finger}_dip"].mimic
        assert (mimic.joint, mimic.multiplier, mimic.offset) == (f"{finger}_pip", 1.0, 0.0)
    assert {tip_link(f) for f in HAND_FINGERS} <= set(urdf.link_map)


def test_urdf_is_written_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        text = hand_urdf()
    assert text.startswith("<?xml") and text.count("<joint ") == 5 * 5


def test_dex_retargeting_peer_reaches_reachable_targets():
    """The peer (optional: skipped without dex-retargeting) on targets our own model can reach exactly."""
    from synergrasp.bench import dex_peer

    if not dex_peer.installed():
        pytest.skip("dex-retargeting not installed")
    from synergrasp.database.retarget import robot_tips

    hand = hand_model()
    rng = np.random.default_rng(3)
    q_true = rng.uniform(hand.lower + 0.2, hand.upper - 0.2, size=(3, 15))
    peer = dex_peer.DexPilotPeer()
    tips = robot_tips(q_true)
    q, wall, cpu = peer.retarget(tips, np.broadcast_to((hand.lower + hand.upper) / 2, (3, 15)))
    assert q.shape == (3, 15) and len(wall) == len(cpu) == 3
    assert np.all((q >= hand.lower - 2e-3) & (q <= hand.upper + 2e-3))   # its bounds: the URDF's limits ± 1e-3
    # the DexPilot cost (Huber on 15 vectors, a pull to the start) leaves millimetres, not centimetres
    assert np.median(np.linalg.norm(robot_tips(q) - tips, axis=-1)) < 0.005


def test_bench_says_when_the_peer_is_not_installed(monkeypatch):
    from synergrasp.bench import dex_peer
    from synergrasp.bench.retarget import _peer_figures

    monkeypatch.setattr(dex_peer, "installed", lambda: False)
    figures = _peer_figures({})
    assert figures["run"] is False and figures["note"].startswith("dex-retargeting not installed")
    assert "fingertip_error_m" not in figures and "per_source" not in figures
