"""The grasp-type catalogue: postures in range, fingers on the object and not in it, sizes matter."""

from __future__ import annotations

import numpy as np
import pytest

from synergrasp.datasets.grasptypes import GRASP_TYPES, grasp_target
from synergrasp.datasets.handskin import HandSkin, bone_radii, finger_axes, skin
from synergrasp.errors import SynergraspError
from synergrasp.estimation.handmodel import JOINT_LIMITS, JOINT_NAMES, HandGeometry, markers_in_hand
from synergrasp.synthesis.objects import CATALOGUE, catalogue_scene

J = {n: i for i, n in enumerate(JOINT_NAMES)}


def _world_bones(target, geometry, skin_dims, posture):
    wrist = target.wrist_object.copy()
    wrist[:3, 3] += catalogue_scene(target.object).target.centre
    axes = finger_axes(posture, geometry, skin_dims)
    return axes @ wrist[:3, :3].T + wrist[:3, 3], wrist


def _clearance(target, geometry, skin_dims, posture):
    """(15,) m: each finger bone's skin distance to the object, its stand and the table."""
    pts, _ = _world_bones(target, geometry, skin_dims, posture)
    scene = catalogue_scene(target.object)
    d = pts[..., 2]
    for solid in scene.solids():
        d = np.minimum(d, solid.signed_distance(pts))
    return d.min(axis=-1) - bone_radii(skin_dims)


@pytest.mark.parametrize("scale", [0.85, 1.15])
@pytest.mark.parametrize("object_name", sorted(CATALOGUE))
@pytest.mark.parametrize("grasp_type", GRASP_TYPES)
def test_every_grasp_is_in_range_touches_and_does_not_penetrate(grasp_type, object_name, scale):
    geometry = HandGeometry.reference().scaled(scale)
    skin_dims = HandSkin().scaled(scale)
    target = grasp_target(grasp_type, object_name, geometry, skin_dims)
    for q in (target.posture, target.preshape):
        assert np.all(q >= JOINT_LIMITS[:, 0] - 1e-12) and np.all(q <= JOINT_LIMITS[:, 1] + 1e-12)
        assert _clearance(target, geometry, skin_dims, q).min() > -0.001
    assert sum(target.contacts.values()) >= 2
    # the palm and fingers stay above the table
    wrist = target.wrist_object.copy()
    wrist[:3, 3] += catalogue_scene(object_name).target.centre
    prim = skin(target.posture, geometry, skin_dims).transformed(wrist)
    assert (prim.capsules[:-1, :, 2] - prim.radii[:-1, None]).min() > 0.0


def test_power_grasps_of_the_cylinder_wrap_with_the_fingers_and_the_preshape_is_more_open():
    geometry = HandGeometry.reference()
    target = grasp_target("power", "cylinder", geometry)
    assert sum(target.contacts[f] for f in ("index", "middle", "ring", "little")) >= 3
    flex = [J[f"{f}_{j}_flex"] for f in ("index", "middle", "ring", "little") for j in ("mcp", "pip")]
    assert np.all(target.preshape[flex] < target.posture[flex])
    # the palm faces the object: the hand's +Y points at the cylinder's axis
    to_axis = -target.wrist_object[:2, 3] / np.linalg.norm(target.wrist_object[:2, 3])
    assert target.wrist_object[:2, 1] @ to_axis > 0.5


def test_posture_follows_the_object_size():
    """A thinner cylinder needs more flexion to wrap; the same object in a smaller hand too."""
    g = HandGeometry.reference()
    idx = [J["index_mcp_flex"], J["index_pip_flex"], J["middle_mcp_flex"], J["middle_pip_flex"]]
    thick = grasp_target("power", "cylinder", g).posture[idx].sum()   # r = 0.040
    thin = grasp_target("power", "can", g).posture[idx].sum()         # r = 0.033
    assert thin > thick + 0.05
    small = grasp_target("power", "cylinder", g.scaled(0.85)).posture[idx].sum()
    large = grasp_target("power", "cylinder", g.scaled(1.15)).posture[idx].sum()
    assert small != pytest.approx(large, abs=0.02)


def test_grasp_types_differ_and_lateral_is_palm_down_with_the_index_curled():
    g = HandGeometry.reference()
    postures = {t: grasp_target(t, "ball", g).posture for t in GRASP_TYPES}
    for a in GRASP_TYPES:
        for b in GRASP_TYPES:
            if a < b:
                assert np.abs(postures[a] - postures[b]).max() > 0.2
    lateral = grasp_target("lateral", "ball", g)
    assert lateral.wrist_object[2, 1] < -0.9  # palm (+Y) down
    assert lateral.posture[J["index_mcp_flex"]] > 0.5 and lateral.contacts["thumb"]
    m = markers_in_hand(lateral.posture, g)
    assert m[8, 1] > 0.03  # the index tip curls towards the palm


def test_jitter_is_deterministic_and_small():
    g = HandGeometry.reference()
    a = grasp_target("power", "ball", g, rng=np.random.default_rng(1))
    b = grasp_target("power", "ball", g, rng=np.random.default_rng(1))
    c = grasp_target("power", "ball", g)
    np.testing.assert_array_equal(a.posture, b.posture)
    np.testing.assert_array_equal(a.wrist_object, b.wrist_object)
    assert 0 < np.linalg.norm(a.wrist_object[:3, 3] - c.wrist_object[:3, 3]) < 0.02


def test_unknown_names_are_clear_errors():
    g = HandGeometry.reference()
    with pytest.raises(SynergraspError, match="grasp type"):
        grasp_target("hook", "ball", g)
    with pytest.raises(SynergraspError, match="unknown object"):
        grasp_target("power", "teapot", g)
