"""A synergy prior for the joints the camera cannot see: the grasps' postures as a Gaussian.

Human grasps span a low-dimensional subspace of the 17 joints (the postural synergies). From
postures X (N, 17) the prior keeps their mean and the covariance of a principal-component model:
the top ``components`` directions with their variances plus, on every joint, the mean variance
left outside them (probabilistic PCA), so the covariance is full rank and a finger's joints are
predicted from the others'. Given the joints the camera sees, the hidden ones are a conditional
Gaussian (:meth:`SynergyPrior.conditional`); the tracker uses it as a pseudo-measurement only while
those joints stay unseen.

The shipped generic prior (``data/synergy_prior.json``) comes from the project's own generated grasps
(every grasp type on every catalogue object, hands drawn from the tuning seeds, postures along each
closing path), not from any recorded or published set. The generator builds it
(:mod:`synergrasp.datasets.synergy_prior`; ``python -m synergrasp.datasets.synergy_prior`` rebuilds the
file): estimation only reads it.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from importlib import resources

import numpy as np

from synergrasp.errors import FormatError
from synergrasp.estimation.handmodel import JOINT_NAMES, N_JOINTS

FORMAT = "synergrasp.synergy_prior/1"


@dataclass(frozen=True)
class SynergyPrior:
    """mean (17,) rad and covariance (17, 17) rad² of grasp postures; ``source`` says whence."""

    mean: np.ndarray
    cov: np.ndarray
    source: str = ""

    @classmethod
    def from_postures(cls, postures: np.ndarray, components: int = 4, source: str = "") -> "SynergyPrior":
        """Probabilistic PCA of postures (N, 17) rad with ``components`` synergies."""
        x = np.asarray(postures, float)
        mean = x.mean(axis=0)
        _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
        var = s**2 / max(len(x) - 1, 1)
        k = min(components, len(var) - 1)
        rest = float(var[k:].sum() / (N_JOINTS - k))
        cov = (vt[:k].T * (var[:k] - rest)) @ vt[:k] + rest * np.eye(N_JOINTS)
        return cls(mean, cov, source)

    def conditional(self, hidden: np.ndarray, seen_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean (h,) and covariance (h, h) of the joints ``hidden`` (indices into the 17) given the
        others' values (17 − h,) in JOINT_NAMES order."""
        h = np.zeros(N_JOINTS, bool)
        h[hidden] = True
        s = ~h
        k = np.linalg.solve(self.cov[np.ix_(s, s)], self.cov[np.ix_(s, h)]).T  # Σ_hs Σ_ss⁻¹
        mean = self.mean[h] + k @ (np.asarray(seen_values, float) - self.mean[s])
        cov = self.cov[np.ix_(h, h)] - k @ self.cov[np.ix_(s, h)]
        return mean, 0.5 * (cov + cov.T)

    def to_dict(self) -> dict:
        return {"format": FORMAT, "joints": JOINT_NAMES, "mean": self.mean.tolist(), "cov": self.cov.tolist(),
                "source": self.source}

    @classmethod
    def from_dict(cls, d: dict) -> "SynergyPrior":
        if not isinstance(d, dict) or d.get("format") != FORMAT or d.get("joints") != JOINT_NAMES:
            raise FormatError(f"not a {FORMAT} record of the 17 joints")
        mean, cov = np.asarray(d["mean"], float), np.asarray(d["cov"], float)
        if mean.shape != (N_JOINTS,) or cov.shape != (N_JOINTS, N_JOINTS):
            raise FormatError(f"{FORMAT}: mean {mean.shape} / cov {cov.shape}, expected (17,) / (17, 17)")
        return cls(mean, cov, str(d.get("source", "")))


@functools.cache
def generic_prior() -> SynergyPrior:
    """The shipped prior (see the module docstring)."""
    text = resources.files("synergrasp.estimation").joinpath("data/synergy_prior.json").read_text()
    return SynergyPrior.from_dict(json.loads(text))
