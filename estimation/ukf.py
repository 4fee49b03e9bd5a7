"""filterpy's unscented Kalman filter with the process and measurement models batched over sigma points.

filterpy 2.0's :class:`~filterpy.kalman.UnscentedKalmanFilter` calls ``fx`` and ``hx`` once per
sigma point in Python and builds the cross covariance in a Python loop. With a forward kinematics
per call that costs ~12 ms a frame; here ``fx`` and ``hx`` take the whole ``(n_sigma, dim_x)``
array and return ``(n_sigma, ·)`` in one vectorised call. Everything else is filterpy's own: the
sigma points and weights of :class:`~filterpy.kalman.MerweScaledSigmaPoints`, the
unscented transform (:func:`_weighted_transform` computes filterpy's formula without its dense
weight matrix), the prior/posterior bookkeeping (including 2.0's
re-drawing of ``sigmas_f`` from the prior after ``predict``, which the tracker reuses for gating).

Sigma-point parameters. The Merwe scaling puts the points at ``x ± sqrt(α²(n+κ))·√P`` with centre
weights ``Wm0 = 1 − n/(α²(n+κ))`` and ``Wc0 = Wm0 + 1 − α² + β``. The textbook α = 1e-3 gives
Wm0 ≈ −1e6 for n = 23: the mean becomes a difference of huge numbers and the covariance estimate
loses positive definiteness. With κ = 0 and β = 2 (Gaussian prior), ``Wc0 = 4 − 1/α² − α²`` is
positive for α > 0.52, so every covariance weight is positive and the propagated covariance is
positive semi-definite by construction. Within that range the spread α√n·σ trades the centre
weight against nonlinearity: α = 1 (Wm0 = 0) puts the points 4.8 σ out for n = 23 (6.8 σ for the
46 constant-velocity states), far enough that cos-shaped finger kinematics bias the predicted
markers and the filter diverged in our measurements once the process noise was realistic;
α = 0.6 (Wm0 = −1.8, Wc0 = +0.86, spread 2.9 σ) stayed accurate over a 30× range of process noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from synergrasp.checks import check_fields
from synergrasp.errors import TrackingError

BatchFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SigmaSettings:
    """Merwe scaled sigma-point parameters (see the module docstring for why these values)."""

    alpha: float = 0.6
    beta: float = 2.0
    kappa: float = 0.0

    def __post_init__(self):
        check_fields(self, TrackingError, positive=("alpha",), non_negative=("beta",))


class BatchSigmaPoints(MerweScaledSigmaPoints):
    """filterpy's Merwe points and weights; the points built in one array operation instead of a
    Python loop over the state (identical values: x, x + U_k, x − U_k with U the upper Cholesky
    factor of (λ + n)·P, here the transposed lower factor of numpy's Cholesky, which costs a
    third of scipy's wrapper per call)."""

    def sigma_points(self, x, P):
        n = self.n
        lambda_ = self.alpha**2 * (n + self.kappa) - n
        U = np.linalg.cholesky((lambda_ + n) * np.atleast_2d(P)).T
        x = np.asarray(x, dtype=float)
        return np.concatenate([x[None, :], x + U, x - U])


def make_points(dim_x: int, settings: SigmaSettings | None = None) -> BatchSigmaPoints:
    """Merwe sigma points for ``dim_x`` states (2·dim_x + 1 points)."""
    s = settings or SigmaSettings()
    return BatchSigmaPoints(dim_x, alpha=s.alpha, beta=s.beta, kappa=s.kappa)


def _weighted_transform(sigmas, Wm, Wc, noise_cov=None, mean_fn=None, residual_fn=None):
    """filterpy's :func:`~filterpy.kalman.unscented_transform` for plain (additive) states without
    building the (n_sigma, n_sigma) diagonal weight matrix. sigmas: (n_sigma, n). Returns (x, P)."""
    x = Wm @ sigmas
    y = sigmas - x
    P = (y * Wc[:, None]).T @ y
    return x, (P if noise_cov is None else P + noise_cov)


def _nearest_spd(P: np.ndarray, floor: float = 1e-12) -> np.ndarray:
    """The symmetric matrix nearest to P with eigenvalues ≥ ``floor`` (P: (n, n))."""
    sym = 0.5 * (P + P.T)
    w, v = np.linalg.eigh(sym)
    return (v * np.maximum(w, floor)) @ v.T


class BatchUKF(UnscentedKalmanFilter):
    """UnscentedKalmanFilter whose ``fx(sigmas, dt)`` and ``hx(sigmas)`` act on all sigma points at once.

    ``fx``: (n_sigma, dim_x) → (n_sigma, dim_x). ``hx``: (n_sigma, dim_x) → (n_sigma, dim_z); the
    measurement size may change from call to call (only the markers seen in a frame are measured).
    The covariance is kept symmetric positive definite after every step.
    """

    def __init__(self, dim_x: int, dt: float, fx: BatchFn, points: MerweScaledSigmaPoints):
        super().__init__(dim_x=dim_x, dim_z=1, dt=dt, hx=None, fx=fx, points=points)
        self.nis = 0.0  # normalised innovation squared of the last update
        #: (dim_x,) largest variance each state may reach in prediction (None: unbounded)
        self.variance_cap: np.ndarray | None = None

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        fx = self.fx if fx is None else fx
        try:
            sigmas = self.points_fn.sigma_points(self.x, self.P)
        except np.linalg.LinAlgError:
            self.P = _nearest_spd(self.P, 1e-10)
            sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = fx(sigmas, dt, **fx_args)

    def predict(self, dt=None, UT=None, fx=None, **fx_args):
        """filterpy's predict (with :func:`_weighted_transform` as its unscented transform); then variances beyond ``variance_cap`` are scaled back (P ← D P D with
        D diagonal, which keeps P positive definite) and the prior sigma points redrawn."""
        super().predict(dt=dt, UT=UT or _weighted_transform, fx=fx, **fx_args)
        self.P = 0.5 * (self.P + self.P.T)
        if self.variance_cap is not None:
            d = np.sqrt(np.minimum(1.0, self.variance_cap / np.diag(self.P)))
            if np.any(d < 1.0):
                self.P = d[:, None] * self.P * d[None, :]
                self.sigmas_f = self.points_fn.sigma_points(self.x, self.P)
                self.P_prior = self.P.copy()

    def update(self, z, R=None, UT=None, hx=None, sigmas_h=None, **hx_args):
        """Update with measurement ``z`` (m,), noise ``R`` (m, m) and either a batched ``hx`` or the
        measurement sigma points ``sigmas_h`` (n_sigma, m) already computed from ``self.sigmas_f``."""
        if z is None or len(z) == 0:
            self.x_post, self.P_post = self.x.copy(), self.P.copy()
            self.nis = 0.0
            return
        self.sigmas_h = hx(self.sigmas_f, **hx_args) if sigmas_h is None else sigmas_h
        zp, self.S = (UT or _weighted_transform)(self.sigmas_h, self.Wm, self.Wc, R)
        Pxz = self.cross_variance(self.x, zp, self.sigmas_f, self.sigmas_h)
        self.y = z - zp
        # one solve with S for the gain and the innovation, instead of inverting S
        sol = np.linalg.solve(self.S, np.column_stack([Pxz.T, self.y]))
        self.K = sol[:, :-1].T
        self.nis = float(self.y @ sol[:, -1])
        self.x = self.x + self.K @ self.y
        P = self.P - Pxz @ self.K.T
        self.P = 0.5 * (P + P.T)
        try:
            np.linalg.cholesky(self.P)
        except np.linalg.LinAlgError:
            self.P = _nearest_spd(self.P, 1e-10)
        self.z = z
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        self._log_likelihood = self._likelihood = self._mahalanobis = None

    def cross_variance(self, x, z, sigmas_f, sigmas_h):
        """Pxz = Σ Wc_i (χ_i − x)(ζ_i − z)ᵀ, vectorised. Returns (dim_x, dim_z)."""
        return ((sigmas_f - x) * self.Wc[:, None]).T @ (sigmas_h - z)


def weighted_mean(w: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Σ_s w_s a_s: w (S,), a (S, ...) → (...) (a matrix product; tensordot's overhead is per frame)."""
    return (w @ a.reshape(len(w), -1)).reshape(a.shape[1:])


def weighted_cov(w: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Per-marker covariances Σ_s w_s d_s d_sᵀ: w (S,), d (S, M, k) → (M, k, k)."""
    return np.matmul(d.transpose(1, 2, 0), (d * w[:, None, None]).transpose(1, 0, 2))
