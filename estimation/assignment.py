"""Identity assignment of unlabelled detections to model markers (gated Mahalanobis + Hungarian).

Each detection is compared with each marker's predicted position and its predicted covariance
(the prior's spread pushed through the kinematics, plus the detection's noise). Pairs beyond the
chi-square gate are forbidden; :func:`scipy.optimize.linear_sum_assignment` then picks the
cheapest one-to-one matching. Detections left over (distractors, clutter) stay unassigned.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from synergrasp.estimation._kernels import small_mahalanobis_nb

#: Cost used for forbidden pairs; far above any gate so Hungarian never prefers them.
_FORBIDDEN = 1e6


def mahalanobis_cost(pred: np.ndarray, cov: np.ndarray, obs: np.ndarray, obs_cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared Mahalanobis distances between observations and predicted markers.

    pred: (M, d) predicted marker positions; cov: (M, d, d) their covariance; obs: (N, d);
    obs_cov: (N, d, d) observation noise. Returns (d² (N, M), ln det (N, M)) of the innovation
    covariance cov_m + obs_cov_n. Gate on d²; rank by d² + ln det (the negative log-likelihood),
    so that a marker predicted with a wide spread does not win detections that a sharply
    predicted marker explains as well.
    """
    d = pred.shape[-1]
    if d in (2, 3):  # closed-form inverses, compiled: this runs on every frame
        args = [np.ascontiguousarray(a, dtype=float) for a in (pred, cov, obs, obs_cov)]
        out = np.empty((2, len(obs), len(pred)))
        small_mahalanobis_nb(*args, out)
        return out[0], out[1]
    total = cov[None, :, :, :] + obs_cov[:, None, :, :]
    diff = obs[:, None, :] - pred[None, :, :]
    sol = np.linalg.solve(total, diff[..., None])[..., 0]
    return np.einsum("nmd,nmd->nm", diff, sol), np.linalg.slogdet(total)[1]


def gated_cost(d2: np.ndarray, logdet: np.ndarray, gate: float) -> np.ndarray:
    """Assignment cost d² + ln det, NaN (forbidden) where d² exceeds the gate. Shapes (N, M)."""
    return np.where(d2 <= gate, d2 + logdet - logdet.min(initial=0.0), np.nan)


def assign(cost: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one assignment of rows (detections) to columns (markers) under a gate.

    cost: (N, M) with NaN or values > ``gate`` meaning "not this pair". Returns
    (detection indices, marker indices) of the accepted pairs, both (K,) int.
    """
    if cost.size == 0:
        empty = np.zeros(0, dtype=int)
        return empty, empty
    c = np.where(np.isfinite(cost) & (cost <= gate), cost, _FORBIDDEN)
    rows, cols = linear_sum_assignment(c)
    keep = c[rows, cols] < _FORBIDDEN
    return rows[keep], cols[keep]


def unambiguous(nll: np.ndarray, rows: np.ndarray, cols: np.ndarray, margin: float) -> np.ndarray:
    """Which assigned pairs are not explained much better by another marker.

    nll: (N, M) negative log-likelihood (d² + ln det) of every detection under every marker,
    including markers already matched to other detections; rows, cols: (K,) the assigned pairs.
    Returns (K,) bool, False where some other marker's nll is lower by more than ``margin``: such
    a detection is most likely a second fragment of that marker (a partly hidden marker split by
    an occluder's edge), and fusing it into the assigned marker would drag its finger there.
    """
    if not len(rows):
        return np.zeros(0, dtype=bool)
    other = nll[rows].copy()
    other[np.arange(len(rows)), cols] = np.inf
    return ~(np.nanmin(other, axis=1, initial=np.inf) < nll[rows, cols] - margin)
