"""The camera model: projection, back-projection, the OpenCV lens model, parsing --intrinsics."""

import numpy as np
import pytest

from synergrasp.capture.camera import Intrinsics
from synergrasp.errors import SessionError

K = Intrinsics(640, 480, 615.0, 612.0, 319.5, 241.0)


def test_matrix_and_known_projection():
    assert np.array_equal(K.matrix(), [[615.0, 0, 319.5], [0, 612.0, 241.0], [0, 0, 1]])
    # A point on the optical axis lands on the principal point; 0.1 m right at 1 m lands fx/10 right.
    uv = K.project([[0.0, 0.0, 1.0], [0.1, -0.05, 1.0], [0.2, 0.1, 2.0]])
    assert np.allclose(uv, [[319.5, 241.0], [381.0, 210.4], [381.0, 271.6]])


def test_backproject_inverts_project(rng):
    pts = np.column_stack([rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.2, 0.2, 50), rng.uniform(0.4, 2.0, 50)])
    back = K.backproject(K.project(pts), pts[:, 2])
    assert np.allclose(back, pts, atol=1e-12)
    assert K.project(pts.reshape(5, 10, 3)).shape == (5, 10, 2)
    assert np.isnan(K.backproject([320.0, 240.0], np.nan)).all()


def test_distortion_uses_opencv_model_and_inverts(rng):
    import cv2

    d = Intrinsics(640, 480, 600.0, 600.0, 320.0, 240.0, distortion=[0.08, -0.15, 0.001, -0.0005, 0.02])
    pts = np.column_stack([rng.uniform(-0.3, 0.3, 30), rng.uniform(-0.2, 0.2, 30), rng.uniform(0.5, 1.5, 30)])
    expected, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), d.matrix(), d.distortion)
    uv = d.project(pts)
    assert np.allclose(uv, expected.reshape(-1, 2))
    assert not np.allclose(uv, K.project(pts))
    assert np.allclose(d.backproject(uv, pts[:, 2]), pts, atol=1e-5)


def test_equality_by_value():
    assert Intrinsics(64, 48, 1, 1, 2, 2) == Intrinsics(64, 48, 1.0, 1.0, 2.0, 2.0, distortion=np.zeros(5))
    assert Intrinsics(64, 48, 1, 1, 2, 2) != Intrinsics(64, 48, 1, 1, 2, 2, distortion=[0.1, 0, 0, 0, 0])


def test_from_string():
    k = Intrinsics.from_string("600,601.5,320,240")
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (600.0, 601.5, 320.0, 240.0, 0, 0)
    with pytest.raises(SessionError, match="fx,fy,cx,cy"):
        Intrinsics.from_string("600,601")
    with pytest.raises(SessionError, match="positive"):
        Intrinsics.from_string("-600,600,320,240")
