"""The renderer on scenes whose answers are known: depths, occlusion, shadows, sensor noise."""

from __future__ import annotations

import numpy as np
import pytest

from synergrasp.datasets.render import FrameRenderer
from synergrasp.datasets.scene import Surface, render_static
from synergrasp.datasets.sensor import SensorFields, SensorModel, apply_sensor

W, H, F = 160, 120, 140.0
CX, CY = (W - 1) / 2, (H - 1) / 2
#: A camera 1 m above the table looking straight down (camera x = task x, camera y = −task y).
DOWN = np.array([[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, -1.0, 1.0], [0, 0, 0, 1.0]])
LIGHT = np.array([0.0, 0.0, 1.0])
SLANT = np.array([0.0, 0.2, 1.0]) / np.linalg.norm([0.0, 0.2, 1.0])


class Prim:
    """A minimal skin: capsules, no triangles, markers as given."""

    def __init__(self, caps, radii, markers, normals):
        self.capsules = np.asarray(caps, float)
        self.radii = np.asarray(radii, float)
        self.triangles = np.zeros((0, 3, 3))
        self.markers = np.asarray(markers, float)
        self.normals = np.asarray(normals, float)


def table(light):
    surfaces = [Surface("box", ((0.0, 0.0, -0.015), (2.0, 2.0, 0.03)), (0.5, 0.5, 0.5))]
    return render_static(surfaces, DOWN, W, H, F, F, CX, CY, light, 0.4, np.random.default_rng(0))


@pytest.mark.slow
def test_static_depth_is_the_table_and_a_sphere_casts_a_shadow_under_itself():
    surfaces = [Surface("box", ((0.0, 0.0, -0.015), (2.0, 2.0, 0.03)), (0.5, 0.5, 0.5)),
                Surface("sphere", ((0.2, 0.0, 0.3), 0.05), (0.8, 0.2, 0.1))]
    color, depth, table_xy = render_static(surfaces, DOWN, W, H, F, F, CX, CY, LIGHT, 0.4, np.random.default_rng(0))
    np.testing.assert_allclose(depth[5, 5], 1.0, atol=1e-6)
    u_s = int(round(CX + F * 0.2 / 0.7))
    assert depth[int(CY), u_s] == pytest.approx(0.652, abs=5e-3)   # |centre| − r along that ray
    assert np.isnan(table_xy[int(CY), u_s]).all()
    # the table right under the sphere (seen beside it, since the camera is not above it) is shadowed
    v, u = int(CY), int(round(CX + F * 0.2))
    assert np.isfinite(table_xy[v, u]).all() and table_xy[v, u, 0] == pytest.approx(0.2, abs=0.01)
    lit, shadow = color[v, u - 20].astype(int), color[v, u].astype(int)
    assert depth[v, u] == pytest.approx(1.0, abs=1e-6) and shadow.sum() < 0.6 * lit.sum()


@pytest.mark.slow
def test_hand_capsules_occlude_markers_and_cast_shadows():
    color, depth, table_xy = table(SLANT)
    renderer = FrameRenderer(color, depth, (F, F, CX, CY), DOWN[:3, :3].T @ SLANT, 0.4, [[200, 150, 120]] * 2,
                             np.zeros((0, 3)), [30, 70, 220], 0.006, table_xy, DOWN)
    # camera frame: a bar 0.3 m below the camera; marker 0 on top of it, marker 1 under it (hidden)
    caps = [[[-0.1, 0.0, 0.3], [0.1, 0.0, 0.3]], [[0.3, 0.3, 0.5], [0.3, 0.3, 0.5]]]
    # marker 3 lies over marker 0's centre, 2 mm nearer: a marker over a marker does not hide it
    markers = [[0.0, 0.0, 0.3 - 0.011], [0.0, 0.0, 0.3 + 0.011], [0.0, 0.0, 0.3], [0.004, 0.0, 0.3 - 0.013]]
    normals = [[0, 0, -1.0], [0, 0, -1.0], [0, 0, 1.0], [0, 0, -1.0]]
    prim = Prim(caps, [0.01, 0.001], markers, normals)
    out, d, visible = renderer.render(prim, np.ones(4, bool))
    assert visible.tolist() == [True, False, False, True]  # behind the bar; facing away
    assert d[int(CY), int(CX)] == pytest.approx(0.287, abs=1e-3)  # marker 3 in front
    out, d, visible = renderer.render(Prim(caps, [0.01, 0.001], markers[:3], normals[:3]), np.ones(3, bool))
    assert d[int(CY), int(CX)] == pytest.approx(0.289, abs=1e-3)
    assert out[int(CY), int(CX), 2] > out[int(CY), int(CX), 0] + 50  # the blue marker
    assert d[int(CY), int(CX + F * 0.05 / 0.3)] < 0.31  # the bar itself
    # the bar, 0.7 m above the table, shades a 0.2 m × 0.02 m strip 0.14 m towards −y (the light's
    # slant), seen 1 m away; the rest of the table is untouched
    shadowed = out.astype(int).sum(-1) < 0.8 * color.astype(int).sum(-1)
    vs, us = np.nonzero(shadowed & (d > 0.9))
    assert len(vs) > 20
    assert abs(vs.mean() - (CY + F * 0.14)) < 2 and np.all(np.abs(us - CX) <= F * 0.11 + 2)
    untouched = (d > 0.9) & ~shadowed
    np.testing.assert_array_equal(out[untouched], color[untouched])


def test_sensor_noise_follows_the_xtion_model_and_edges_are_invalid():
    model = SensorModel(dropout=0.0, color_noise=2.0)
    rng = np.random.default_rng(1)
    depth = np.full((120, 160), 1.2, np.float32)
    depth[:, 80:] = 0.8  # a 0.4 m step: a silhouette
    fields = SensorFields.draw(model, 160, 120, rng)
    color = np.full((120, 160, 3), 100, np.uint8)
    samples = []
    for _ in range(20):
        c, d = apply_sensor(color, depth, model, fields, np.ones(3), 570.0, rng)
        assert np.isnan(d[:, 79:81]).all() and np.isfinite(d[:, :78]).all()
        samples.append(d[:, :70])
        assert abs(c.astype(float).mean() - 100) < 0.5 and 1.5 < c.astype(float).std() < 2.5
    z = np.concatenate(samples)
    assert abs(np.std(z) - model.sigma(1.2)) < 0.3 * model.sigma(1.2)
    # disparity quantisation: every value sits on a 1/8-px disparity step
    disparity = 570.0 * model.baseline_m / z.astype(float)
    np.testing.assert_allclose(disparity * 8, np.rint(disparity * 8), atol=0.01)
    assert apply_sensor(color, depth, model, fields, np.full(3, 1.1), 570.0, rng)[0].mean() > 105
