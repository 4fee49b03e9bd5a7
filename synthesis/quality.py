"""The paper's eq. 2: how well the 11 contact points lie on the object, summed over the contacts.

Q = Σ_i |o_i|/α + (1 − n̂_i·o_i/|o_i|), with o_i the vector from contact i to the nearest point of
the object's surface and n̂_i the contact's palmar normal; the cosine term is 0 where |o_i| = 0.
A contact on the surface contributes 0; one whose normal faces the object contributes |o_i|/α.
GraspIt! uses the same weighting (α = 50 mm) but averages over the contacts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import SynthesisError
from synergrasp.synthesis.objects import Solid


@dataclass(frozen=True)
class QualitySettings:
    alpha: float = 0.05  # m, the distance that weighs as much as a normal at right angles

    def __post_init__(self):
        check_fields(self, SynthesisError, positive=("alpha",))


def _contact_terms(solid: Solid, contacts: np.ndarray, normals: np.ndarray, alpha: float) -> np.ndarray:
    """Per-contact terms (..., C) of eq. 2 for contacts and unit normals (..., C, 3) against ``solid``."""
    o = solid.closest_point(contacts) - contacts
    dist = np.linalg.norm(o, axis=-1)
    cos = np.einsum("...i,...i->...", normals, o) / np.maximum(dist, 1e-15)
    return dist / alpha + np.where(dist > 0, 1.0 - cos, 0.0)


def quality(solid: Solid, contacts: np.ndarray, normals: np.ndarray, alpha: float = QualitySettings.alpha) -> np.ndarray:
    """Q (...,) of eq. 2 summed over the contacts (..., C, 3)."""
    return _contact_terms(solid, contacts, normals, alpha).sum(axis=-1)
