"""Quality of the closed grasp: number of contacts, Ferrari–Canny ε, and the grasp type.

ε (Ferrari & Canny 1992, the L1 metric GraspIt! reports): each contact pushes along the object's
inward normal with unit normal force inside a Coulomb friction cone (coefficient μ, approximated by
``cone_edges`` edges); the wrenches [f, (p − c) × f / ρ] of every cone edge span the grasp wrench
space, c the object's centre and ρ the largest contact distance from it (so torques are forces at
the object's scale). ε is the radius of the largest ball about the origin inside their convex hull
(scipy's ConvexHull, Qhull); 0 when the origin is not strictly inside (no force closure) or the
wrenches do not span six dimensions.

Grasp type from which parts touch: ``power`` (the palm and at least three fingers), ``lateral`` (the
thumb against the side of the index: the object's normal at the index contact closer to the index's
flexion axis than to its palmar normal, without the palm), ``tridigital`` (thumb, index and middle
without the palm), otherwise ``other`` (``none`` without contacts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from synergrasp.checks import check_fields
from synergrasp.errors import SynthesisError
from synergrasp.robot_hand.model import FINGERS, HandPose


@dataclass(frozen=True)
class EpsilonSettings:
    friction: float = 0.5
    cone_edges: int = 8

    def __post_init__(self):
        check_fields(self, SynthesisError, positive=("friction",), at_least={"cone_edges": 3})


def cone_edges(normals, friction: float, edges: int) -> np.ndarray:
    """Edges (C, E, 3) of the linearised Coulomb cones of contacts with outward object normals (C, 3):
    the inward unit normal plus ``friction`` times E unit tangents evenly spread (unit normal force each)."""
    normals = np.atleast_2d(normals).astype(float)
    inward = -normals / np.linalg.norm(normals, axis=-1, keepdims=True)
    helper = np.where(np.abs(inward[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = np.cross(inward, helper)
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(inward, t1)
    ang = 2 * np.pi * np.arange(edges) / edges
    return inward[:, None, :] + friction * (np.cos(ang)[None, :, None] * t1[:, None, :] + np.sin(ang)[None, :, None] * t2[:, None, :])


def _contact_wrenches(points, normals, centre, settings: EpsilonSettings = EpsilonSettings()) -> np.ndarray:
    """Cone-edge wrenches (C·m, 6) of contacts at points (C, 3) with outward object normals (C, 3)."""
    points = np.atleast_2d(points).astype(float)
    f = cone_edges(normals, settings.friction, settings.cone_edges)
    arm = points - np.asarray(centre, dtype=float)
    rho = max(float(np.linalg.norm(arm, axis=-1).max()), 1e-6)
    torque = np.cross(arm[:, None, :], f) / rho
    return np.concatenate([f, torque], axis=-1).reshape(-1, 6)


def epsilon_quality(points, normals, centre, settings: EpsilonSettings = EpsilonSettings()) -> float:
    """Ferrari–Canny ε (≥ 0) of contacts at points (C, 3) with outward object normals (C, 3)."""
    if len(points) < 2:
        return 0.0
    w = _contact_wrenches(points, normals, centre, settings)
    try:
        hull = ConvexHull(w)
    except (QhullError, ValueError):
        return 0.0
    # facets: normal·x + offset ≤ 0 inside; the origin's distance to facet i is −offset_i
    return float(max(0.0, np.min(-hull.equations[:, -1])))


def grasp_type(contacts: list[dict], closed_pose: HandPose) -> str:
    """power / lateral / tridigital / other / none from the closed contacts ({link, normal})."""
    if not contacts:
        return "none"
    touching = {c["link"].split("_")[0] for c in contacts}
    palm = "palm" in touching
    fingers = touching & set(FINGERS)
    if palm and len(fingers) >= 3:
        return "power"
    if not palm and {"thumb", "index"} <= fingers:
        index = [c for c in contacts if c["link"].startswith("index_")]
        k = ("proximal", "medial", "distal")
        side = False
        for c in index:
            link = k.index(c["link"].split("_")[1])
            axis = closed_pose.flex_axes[0, 1]
            d = closed_pose.link_dirs[0, 1, link]
            palmar = np.cross(axis, d)
            n = np.asarray(c["normal"])
            side |= abs(n @ axis) > abs(n @ palmar)
        if side:
            return "lateral"
        if "middle" in fingers:
            return "tridigital"
    return "other"
