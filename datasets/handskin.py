"""The skin of the hand model: capsules along the bones, a palm slab, the forearm, and where the
paper markers sit.

The model (:mod:`synergrasp.estimation.handmodel`) gives the 21 marker positions; markers are glued
on the dorsal side, so the skin lies on the palmar side of them. Each bone is a capsule whose axis
runs one radius (plus the paper's lift) palmar of the marker line; the palm is a slab between the
marker plane (Y = 0) and Y = palm thickness, with rounded edges; the forearm continues behind the
wrist. Everything here is in the hand frame (m); the renderer moves it into the camera frame.

A bone's dorsal normal is ``d × a``: its direction ``d`` crossed with its flexion axis
``a = Ry(−ψ) Z = (−sin ψ, 0, cos ψ)``, ψ being the finger's splay plus abduction (the model's
construction, see its docstring). For a straight finger it is −Y.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from synergrasp.estimation.handmodel import (
    FINGER_MARKERS, FINGERS, JOINT_NAMES, N_MARKERS, SKELETON_EDGES, HandGeometry, markers_in_hand,
)

#: Part codes of the skin primitives (the renderer reports them per pixel).
PART_PALM, PART_FOREARM = 5, 6
#: Palm outline (a convex polygon in the hand plane): wrist, thumb CMC, the four MCPs.
PALM_OUTLINE = [0, 1, 5, 9, 13, 17]
#: The 15 finger bones of SKELETON_EDGES (the first 15 entries), finger-major, base to tip.
FINGER_BONES: list[tuple[int, int]] = SKELETON_EDGES[:15]
_J = {name: i for i, name in enumerate(JOINT_NAMES)}


@dataclass(frozen=True)
class HandSkin:
    """Skin dimensions of the reference hand (m); ``scaled`` follows the hand size.

    finger_radius: thumb, index, middle, ring, little (a finger is ~17 mm thick).
    palm_thickness: dorsal marker plane to the palmar surface.
    marker_radius: the paper disc (12 mm diameter; not scaled: markers are the same for everyone).
    lift: the paper's height above the skin, so the disc is the front surface where it lies.
    marker_height: how far (m) each marker sits above its joint's rotation centre, along its dorsal
        normal (a real marker is raised off the bone axis, so a knuckle's marker slides over the
        joint as it flexes); None: the markers are the rotation centres (the tracker's own model).
        Not scaled: it is what the lab's markers and the subject's skin make it.
    """

    finger_radius: tuple[float, float, float, float, float] = (0.0095, 0.0085, 0.0088, 0.0082, 0.0073)
    palm_thickness: float = 0.024
    forearm_radius: float = 0.024
    forearm_length: float = 0.24
    marker_radius: float = 0.006
    lift: float = 0.001
    marker_height: float | None = None

    def scaled(self, factor: float) -> "HandSkin":
        return replace(
            self,
            finger_radius=tuple(r * factor for r in self.finger_radius),
            palm_thickness=self.palm_thickness * factor,
            forearm_radius=self.forearm_radius * factor,
            forearm_length=self.forearm_length * factor,
        )


@dataclass(frozen=True)
class SkinPrimitives:
    """The skin of one or many postures in some frame (m); leading batch dims (...) as the joints.

    capsules: (..., K, 2, 3) axis end points; radii: (K,); parts: (K,) finger index 0–4, PART_PALM
    or PART_FOREARM. triangles: (..., T, 3, 3) the palm's flat faces. markers: (..., 21, 3) disc
    centres (the model's marker positions); normals: (..., 21, 3) unit dorsal normals of the discs.
    """

    capsules: np.ndarray
    radii: np.ndarray
    parts: np.ndarray
    triangles: np.ndarray
    markers: np.ndarray
    normals: np.ndarray

    def transformed(self, transforms: np.ndarray) -> "SkinPrimitives":
        """The same skin after ``p → R p + t`` for transforms (..., 4, 4) matching the batch dims."""
        rot, tr = transforms[..., :3, :3], transforms[..., :3, 3]

        def move(p, depth):
            r = rot.reshape(rot.shape[:-2] + (1,) * depth + (3, 3))
            t = tr.reshape(tr.shape[:-1] + (1,) * depth + (3,))
            return np.einsum("...ij,...j->...i", r, p) + t

        r_n = rot.reshape(rot.shape[:-2] + (1, 3, 3))
        return replace(
            self,
            capsules=move(self.capsules, 2),
            triangles=move(self.triangles, 2),
            markers=move(self.markers, 1),
            normals=np.einsum("...ij,...j->...i", r_n, self.normals),
        )

    def __getitem__(self, index) -> "SkinPrimitives":
        """One posture of a batch."""
        return replace(self, capsules=self.capsules[index], triangles=self.triangles[index],
                       markers=self.markers[index], normals=self.normals[index])


def _finger_psi(joints: np.ndarray, geometry: HandGeometry) -> np.ndarray:
    """ψ (splay + abduction) of each finger bone, (..., 15) rad, in FINGER_BONES order."""
    q = np.asarray(joints, dtype=float)
    thumb_base = geometry.thumb_splay + q[..., _J["thumb_cmc_abd"]]
    thumb_distal = thumb_base + q[..., _J["thumb_mcp_abd"]]
    cols = [thumb_base, thumb_distal, thumb_distal]
    for k, finger in enumerate(FINGERS[1:]):
        psi = geometry.splay[k] + q[..., _J[f"{finger}_mcp_abd"]]
        cols += [psi, psi, psi]
    return np.stack(cols, axis=-1)


def _bone_normals(joints: np.ndarray, markers: np.ndarray, geometry: HandGeometry) -> np.ndarray:
    """Dorsal unit normals of the 15 finger bones, (..., 15, 3), hand frame.

    joints: (..., 17) rad; markers: (..., 21, 3) the model's markers for those joints.
    """
    psi = _finger_psi(joints, geometry)
    axis = np.stack([-np.sin(psi), np.zeros_like(psi), np.cos(psi)], axis=-1)
    a, b = np.array(FINGER_BONES).T
    d = markers[..., b, :] - markers[..., a, :]
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.cross(d, axis)


def _marker_normals(bone_n: np.ndarray) -> np.ndarray:
    """Dorsal unit normals of the 21 markers from the bone normals (..., 15, 3) → (..., 21, 3).

    Palm markers face −Y; a joint marker faces between its two bones; a tip faces like its bone.
    """
    out = np.zeros(bone_n.shape[:-2] + (N_MARKERS, 3))
    out[..., :, 1] = -1.0
    for f, finger in enumerate(FINGERS):
        chain = FINGER_MARKERS[finger]
        for k in range(1, 4):
            before = bone_n[..., 3 * f + k - 1, :]
            after = bone_n[..., 3 * f + k, :] if k < 3 else before
            out[..., chain[k], :] = before + after
    # A long finger's MCP marker sits on the knuckle: between the palm and the proximal bone.
    for f, finger in enumerate(FINGERS[1:], start=1):
        out[..., FINGER_MARKERS[finger][0], :] = np.array([0.0, -1.0, 0.0]) + bone_n[..., 3 * f, :]
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def _bones(q: np.ndarray, geometry: HandGeometry, skin_dims: HandSkin
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For joints (..., 17): the model's markers (..., 21, 3), the bone capsules' axis end points
    (..., 15, 3) twice (FINGER_BONES order), the markers as drawn (..., 21, 3) and their normals.

    Without ``marker_height`` the joint centres are the model's markers and the capsules lie one
    radius (plus the paper's lift) palmar of them. With it the rotation centres lie that far palmar
    of the flat hand's markers, each marker is raised off its centre along its own dorsal normal,
    and the capsules lie under the markers as before.
    """
    m = markers_in_hand(q, geometry)
    bn = _bone_normals(q, m, geometry)
    normals = _marker_normals(bn)
    h = skin_dims.marker_height
    centres, drawn, raise_by = m, m, 0.0
    if h is not None:
        centres = m + np.array([0.0, h, 0.0])
        drawn = centres + h * normals
        raise_by = h
    a, b = np.array(FINGER_BONES).T
    off = (raise_by - bone_radii(skin_dims)[:, None] - skin_dims.lift) * bn
    return m, centres[..., a, :] + off, centres[..., b, :] + off, drawn, normals


def skin(joints: np.ndarray, geometry: HandGeometry, skin_dims: HandSkin) -> SkinPrimitives:
    """The skin of postures, in the hand frame.

    joints: (..., 17) rad. Returns capsules for the 15 finger bones, the palm's 6 rounded edges and
    the forearm (K = 22), the palm's two faces as 8 triangles, and the 21 marker discs.
    """
    q = np.asarray(joints, dtype=float)
    batch = q.shape[:-1]
    m, pa, pb, drawn, normals = _bones(q, geometry, skin_dims)
    eps, t = skin_dims.lift, skin_dims.palm_thickness
    r_f = bone_radii(skin_dims)
    fingers = np.stack([pa, pb], axis=-2)
    outline = np.array(PALM_OUTLINE)
    mid = np.array([0.0, t / 2, 0.0])
    palm = np.stack([m[..., outline, :] + mid, m[..., np.roll(outline, -1), :] + mid], axis=-2)
    rf = skin_dims.forearm_radius
    fa_axis = np.array([0.0, t - rf, 0.0])
    forearm = np.array([fa_axis - [rf + 0.004, 0, 0], fa_axis - [skin_dims.forearm_length, 0, 0]])
    forearm = np.broadcast_to(forearm, batch + (1, 2, 3))
    caps = np.concatenate([fingers, palm, forearm], axis=-3)
    radii = np.concatenate([r_f, np.full(len(outline), t / 2 - eps), [rf]])
    parts = np.concatenate([np.repeat(np.arange(5), 3), np.full(len(outline), PART_PALM), [PART_FOREARM]]).astype(np.int32)
    poly = m[..., outline, :]
    fan = np.array([[0, k, k + 1] for k in range(1, len(outline) - 1)])
    tris = []
    for level in (eps, t - eps):
        p = poly.copy()
        p[..., 1] = level
        tris.append(p[..., fan, :])
    return SkinPrimitives(
        capsules=caps,
        radii=radii,
        parts=parts,
        triangles=np.concatenate(tris, axis=-3),
        markers=drawn,
        normals=normals,
    )


def finger_axes(joints: np.ndarray, geometry: HandGeometry, skin_dims: HandSkin, samples: int = 5) -> np.ndarray:
    """Points along each finger bone's capsule axis, for contact tests.

    joints: (..., 17) rad. Returns (..., 15, samples, 3) m in the hand frame (FINGER_BONES order).
    """
    _, pa, pb, _, _ = _bones(np.asarray(joints, dtype=float), geometry, skin_dims)
    s = np.linspace(0.0, 1.0, samples)[:, None]
    return pa[..., None, :] * (1 - s) + pb[..., None, :] * s


def bone_radii(skin_dims: HandSkin) -> np.ndarray:
    """(15,) capsule radius of each finger bone (m), FINGER_BONES order."""
    return np.repeat(np.asarray(skin_dims.finger_radius), 3)
