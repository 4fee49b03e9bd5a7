"""Analytic objects: signed distance, closest point and normal against geometry."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from synergrasp.errors import SynthesisError
from synergrasp.synthesis.objects import CATALOGUE, Box, Cylinder, Scene, Sphere, catalogue_scene

SOLIDS = [Sphere(0.03, [0.1, 0.2, 0.13]), Cylinder(0.04, 0.22, [0, 0, 0.11]), Box([0.06, 0.09, 0.16], [0.0, 0.0, 0.08])]
coord = st.floats(-0.3, 0.3)


@pytest.mark.parametrize("solid", SOLIDS, ids=lambda s: s.kind)
@given(coord, coord, coord)
@settings(max_examples=60, deadline=None)
def test_closest_point_is_on_the_surface_at_the_distance(solid, x, y, z):
    p = np.array([x, y, z + 0.1])
    d = solid.signed_distance(p)
    c = solid.closest_point(p)
    assert abs(solid.signed_distance(c)) < 1e-9
    assert abs(np.linalg.norm(p - c) - abs(d)) < 1e-9
    assert abs(np.linalg.norm(solid.normal(p)) - 1) < 1e-9


def test_known_distances():
    cyl = CATALOGUE["cylinder"].target
    np.testing.assert_allclose(cyl.signed_distance([[0.1, 0, 0.11], [0, 0, 0.3], [0, 0, 0.11]]), [0.06, 0.08, -0.04])
    ball = CATALOGUE["ball"].target
    assert ball.centre[2] == pytest.approx(0.13) and ball.radius == 0.03
    np.testing.assert_allclose(ball.normal([0.0, -0.1, 0.13]), [0, -1, 0])
    stand = CATALOGUE["ball"].obstacles[0]
    assert stand.bottom == pytest.approx(0.0) and stand.top == pytest.approx(0.10)


def test_bad_objects_are_clear_errors():
    with pytest.raises(SynthesisError, match="positive"):
        Sphere(-0.01)
    with pytest.raises(SynthesisError, match="below the table"):
        Scene("x", Cylinder(0.04, 0.22, [0, 0, 0.05]))
    with pytest.raises(SynthesisError, match="unknown object"):
        catalogue_scene("teapot")
    moved = catalogue_scene("ball", at=[0.1, 0.0, 0.2])
    assert moved.obstacles[0].top == pytest.approx(0.17)
