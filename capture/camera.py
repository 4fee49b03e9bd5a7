"""The pinhole camera model of a session: intrinsics, projection and back-projection.

Pixel coordinates follow OpenCV / ROS: u to the right, v down, the centre of the top-left pixel at
(0, 0). Points are in the camera's optical frame (x right, y down, z forward), metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _zero_distortion() -> np.ndarray:
    return np.zeros(5)


@dataclass(frozen=True)
class Intrinsics:
    """Image size (px), focal lengths and principal point (px), and lens distortion.

    ``distortion`` holds the coefficients of ``model``: for ``plumb_bob`` (k1, k2, t1, t2, k3), for
    ``rational_polynomial`` (k1, k2, t1, t2, k3, k4, k5, k6), both OpenCV's model.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: np.ndarray = field(default_factory=_zero_distortion)
    model: str = "plumb_bob"

    def __post_init__(self) -> None:
        object.__setattr__(self, "distortion", np.asarray(self.distortion, dtype=float).reshape(-1))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Intrinsics):
            return NotImplemented
        return (
            (self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.model)
            == (other.width, other.height, other.fx, other.fy, other.cx, other.cy, other.model)
            and np.array_equal(self.distortion, other.distortion)
        )

    __hash__ = None  # mutable array field: equality by value, no hashing

    def matrix(self) -> np.ndarray:
        """The 3×3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distorted(self) -> bool:
        return bool(np.any(self.distortion != 0.0))

    def project(self, points) -> np.ndarray:
        """Pixels of camera-frame points.

        points: (..., 3) m, z > 0. Returns (..., 2) px. Applies the lens model when any distortion
        coefficient is non-zero (OpenCV's ``projectPoints``), the plain pinhole otherwise.
        """
        p = np.asarray(points, dtype=float)
        if not self.distorted:
            z = p[..., 2]
            return np.stack([self.fx * p[..., 0] / z + self.cx, self.fy * p[..., 1] / z + self.cy], axis=-1)
        import cv2

        flat = p.reshape(-1, 3)
        uv, _ = cv2.projectPoints(flat, np.zeros(3), np.zeros(3), self.matrix(), self.distortion)
        return uv.reshape(p.shape[:-1] + (2,))

    def backproject(self, uv, z) -> np.ndarray:
        """Camera-frame points of pixels at given depths (the inverse of :meth:`project`).

        uv: (..., 2) px; z: (...) m along the optical axis (NaN passes through). Returns (..., 3) m.
        Undistorts first (OpenCV's ``undistortPoints``) when the lens model has distortion.
        """
        uv = np.asarray(uv, dtype=float)
        z = np.asarray(z, dtype=float)
        if self.distorted:
            import cv2

            flat = uv.reshape(-1, 1, 2)
            norm = cv2.undistortPoints(flat, self.matrix(), self.distortion).reshape(uv.shape)
            xn, yn = norm[..., 0], norm[..., 1]
        else:
            xn = (uv[..., 0] - self.cx) / self.fx
            yn = (uv[..., 1] - self.cy) / self.fy
        return np.stack([xn * z, yn * z, np.broadcast_to(z, xn.shape)], axis=-1)

    @classmethod
    def from_string(cls, text: str, width: int = 0, height: int = 0) -> "Intrinsics":
        """Intrinsics from ``"fx,fy,cx,cy"`` (the CLI's ``--intrinsics``).

        A size of 0 × 0 means "not known yet": the session reader fills in its image size.
        """
        from synergrasp.errors import SessionError

        try:
            fx, fy, cx, cy = (float(v) for v in text.split(","))
        except ValueError:
            raise SessionError(f"--intrinsics must be fx,fy,cx,cy (four numbers), got {text!r}") from None
        if fx <= 0 or fy <= 0:
            raise SessionError(f"--intrinsics focal lengths must be positive, got fx={fx}, fy={fy}")
        return cls(width=width, height=height, fx=fx, fy=fy, cx=cx, cy=cy)
