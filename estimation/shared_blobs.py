"""One blob, two markers: a detection shared by two markers that overlap in the image.

The detector cuts a merged blob in two by its shape (:mod:`synergrasp.capture.markers`); discs
overlapping by more than about half a diameter leave no shape to cut, and come out as one
detection at the centroid of their union. The assignment then gives it to one of the two markers,
half their separation off, and leaves the other without a measurement.

The blob's size and the prediction tell such a blob apart: a marker left unassigned whose
predicted pixel lies within a marker diameter of an assigned one's whose blob is larger than one
marker (``area_ratio``), at the same depth (within ``depth_band`` diameters: a
marker further back would be hidden by the front one, not merged with it), shares its detection.
It enters the update as one 2-D measurement of the projection of the two markers' midpoint (the
centroid of two equal discs), its variance widened by (separation / 4)²: where one disc covers part
of the other, the union's centroid moves towards the front one's centre, by up to a quarter of the
separation when half the back disc is covered.

Chosen on the tuning seeds' broad study: in 3-D (the blob's depth for the midpoint's) one session
got 2° worse; asking in addition that the detection lie nearer the pair's midpoint than the
assigned marker's prediction failed where it matters (once the assigned marker has been pulled
onto the merged detection, its prediction sits there) and left the figures as without sharing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import TrackingError


@dataclass(frozen=True)
class ShareSettings:
    """When two markers share a detection.

    enabled: whether shared detections are looked for (they need the markers' diameter, which the
        pipeline takes from the detector).
    overlap: predicted pixel separation, in marker diameters at their depth, below which two
        markers merge into one blob.
    depth_band: predicted depth difference, in marker diameters, within which they lie in one layer.
    area_ratio: a detection is a merged pair only when its blob's area is at least this many
        whole markers' at its depth (two discs overlapping by half their diameter: 1.61; by 80 %:
        1.13); without this a marker hidden beside a seen one shared its detection and the plain
        bench track got worse (joints 2.47° → 2.74°, grasps 2.64° → 3.14°).
    """

    enabled: bool = True
    overlap: float = 1.0
    depth_band: float = 1.0
    area_ratio: float = 1.25

    def __post_init__(self):
        check_fields(self, TrackingError, positive=("overlap", "depth_band", "area_ratio"))


def shared_pairs(pred_uv: np.ndarray, pred_z: np.ndarray, assigned: np.ndarray, diameter_m: float,
                 focal_px: float, s: ShareSettings) -> np.ndarray:
    """Which markers share an assigned marker's detection.

    pred_uv: (M, 2) predicted pixels; pred_z: (M,) predicted depths (m); assigned: (M,) bool, the
    markers assigned a detection that may be two (its blob larger than one marker); diameter_m: the markers' diameter; focal_px: the
    camera's focal length. Returns (K, 2) int pairs (assigned marker, marker sharing its
    detection), each marker in one pair at most, the closest pairs first.
    """
    a, b = np.flatnonzero(assigned), np.flatnonzero(~assigned)
    if not len(a) or not len(b):
        return np.zeros((0, 2), dtype=int)
    sep = np.linalg.norm(pred_uv[a][:, None] - pred_uv[b][None], axis=2)  # (A, B)
    diameter_px = focal_px * diameter_m / pred_z[b]
    same_layer = np.abs(pred_z[a][:, None] - pred_z[b][None]) < s.depth_band * diameter_m
    ok = (sep < s.overlap * diameter_px[None]) & same_layer
    pairs, used = [], set()
    for i, j in zip(*np.unravel_index(np.argsort(np.where(ok, sep, np.inf), axis=None), sep.shape)):
        if not ok[i, j]:
            break
        if a[i] in used or b[j] in used:
            continue
        used.update((a[i], b[j]))
        pairs.append((a[i], b[j]))
    return np.array(pairs, dtype=int).reshape(-1, 2)
