"""Frame-by-frame UKF tracking of the wrist pose and 17 joints from unlabelled marker detections.

State: wrist position (3, m, camera frame), wrist orientation error (3, rotation vector, rad, about
a reference orientation that absorbs it after each update so the filter never meets an Euler
singularity), the 17 joints (rad); with the constant-velocity process model, the 23 rates follow.

Each frame: predict (all sigma points through the process model in one call) → predicted marker
positions and covariances from the prior's sigma points (one batched forward kinematics) → gated
Mahalanobis + Hungarian identity assignment of the detections → update with only the markers seen
(3-D detections: camera-frame positions with depth noise growing with z²; 2-D-only detections:
their pixels through the camera's projection, lens model included) → joint-range projection → divergence watch on the
normalised innovation. A diverged or starved filter is marked ``lost`` and re-acquired by a robust
least-squares fit (:func:`~synergrasp.estimation.reacquire.robust_fit`) instead of drifting.

What the camera cannot see is not invented: a joint whose markers are hidden keeps its estimate
(the rates of the constant-velocity model decay with ``rate_time_constant_s``, and its variance is
capped so the sigma points stay inside the joint's range). Two weak, documented priors apply only
after a finger has stayed partly unseen for ``prior_after_frames`` frames (see :meth:`HandTracker._priors`):
PIP follows MCP when only the PIP marker is seen, and a finger seen only at its MCP is taken as
curled under the palm. With ``synergy_prior`` (on by default), a finger whose PIP, DIP and tip
stay unseen follows the synergy prior (:mod:`synergrasp.estimation.synergy_prior`) as well: its
joints given the seen ones, as a conditional Gaussian of grasp postures, applied only while they
stay unseen and the seen joints move (fused with the curl or the depth image's placement where
those apply).
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.spatial.transform import Rotation

from synergrasp.capture.camera import Intrinsics
from synergrasp.estimation.assignment import assign, gated_cost, mahalanobis_cost, unambiguous
from synergrasp.estimation.calibration import Calibration
from synergrasp.estimation.finger_refit import FINGER_JOINTS, LONG_MARKERS, FingerWatch, on_two_limits, refit_finger
from synergrasp.estimation.free_space import View, out_of_sight_flexion, seen_past
from synergrasp.estimation.handmodel import (
    FINGER_MARKERS, JOINT_LIMITS, JOINT_STATES, LONG_FINGERS, N_JOINTS, N_MARKERS, N_STATE, ORIENTATION_STATES, PALM_MARKERS,
    POSITION_STATES, STATE_INDEX, pose_markers,
)
from synergrasp.estimation.label_swaps import CHAINS, consider_swaps
from synergrasp.estimation.reacquire import robust_fit
from synergrasp.estimation.shared_blobs import shared_pairs
from synergrasp.estimation.synergy_prior import SynergyPrior, generic_prior
from synergrasp.estimation.tracker_settings import TrackerSettings
from synergrasp.estimation.ukf import BatchUKF, make_points, weighted_cov, weighted_mean
from synergrasp.rotations import rotvec_to_matrix

STATUS = ("calibrating", "tracking", "lost")
#: (4,) state indices of each long finger's MCP flexion, MCP abduction and PIP flexion.
MCP_FLEX = np.array([STATE_INDEX[f"{f}_mcp_flex"] for f in LONG_FINGERS])
MCP_ABD = np.array([STATE_INDEX[f"{f}_mcp_abd"] for f in LONG_FINGERS])
PIP_FLEX = np.array([STATE_INDEX[f"{f}_pip_flex"] for f in LONG_FINGERS])
THUMB_MCP_MARKER = FINGER_MARKERS["thumb"][1]
THUMB_MCP_ABD = STATE_INDEX["thumb_mcp_abd"]
CALIBRATING, TRACKING, LOST = 0, 1, 2
_NO_SHARED = (np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=int))


def pixel_box(uv: np.ndarray, margin: float, width: int, height: int) -> tuple[int, int, int, int] | None:
    """Pixel box (u0, v0, u1, v1) around points (N, 2) plus a margin, clipped to the image; None
    (the whole frame) when there are no points or the box is empty."""
    uv = uv[np.isfinite(uv).all(axis=1)]
    if len(uv) == 0:
        return None
    u0, v0 = np.floor(uv.min(axis=0) - margin).astype(int)
    u1, v1 = np.ceil(uv.max(axis=0) + margin).astype(int)
    box = (max(int(u0), 0), max(int(v0), 0), min(int(u1), width), min(int(v1), height))
    return box if box[2] > box[0] and box[3] > box[1] else None


class HandTracker:
    """The UKF tracker of one session. Call :meth:`predict`, optionally :meth:`roi`, then :meth:`update`
    once per frame (or :meth:`step`); results accumulate in preallocated arrays."""

    def __init__(self, calibration: Calibration, intrinsics: Intrinsics, dt: float, capacity: int,
                 settings: TrackerSettings | None = None, initial_joints: np.ndarray | None = None,
                 prior: SynergyPrior | None = None):
        self.s = s = settings or TrackerSettings()
        self.cv = s.process == "constant_velocity"
        self.geometry = calibration.geometry
        self.prior = prior or generic_prior()
        self.intrinsics = intrinsics
        self.dt = dt
        self.calibration_end = calibration.frame_end
        self.dim = 2 * N_STATE if self.cv else N_STATE
        self.ukf = BatchUKF(self.dim, dt, self._fx, make_points(self.dim, s.sigma))
        self.ukf.Q = self._process_noise(dt)
        cap = [np.full(3, s.max_sigma_pos), np.full(3, s.max_sigma_rot), np.full(N_JOINTS, s.max_sigma_joint)]
        if self.cv:
            cap.append(np.full(N_STATE, s.max_sigma_rate))
        self.ukf.variance_cap = np.concatenate(cap) ** 2
        self.reference = calibration.rotation.copy()
        x0 = np.zeros(N_STATE)
        x0[POSITION_STATES] = calibration.origin
        if initial_joints is not None:
            x0[JOINT_STATES] = initial_joints
        self._init_filter(x0)
        self.last_good = (x0.copy(), self.reference.copy())
        self.lost = False
        self._nis: deque = deque(maxlen=s.nis_window)
        self._res: deque = deque(maxlen=s.nis_window)
        self._starved = 0
        self._fine = 0  # frames in a row neither poor nor without a measurement
        self.count = 0
        self.position = np.zeros((capacity, 3))
        self.rotation = np.zeros((capacity, 3, 3))
        self.joints = np.zeros((capacity, N_JOINTS))
        self.detected = np.zeros(capacity, dtype=np.int32)
        self.residual = np.full(capacity, np.nan)
        self.status = np.zeros(capacity, dtype=np.int8)
        self.nis = np.full(capacity, np.nan)
        #: per frame and marker, the row of the detection assigned to it (−1: none)
        self.assignment = np.full((capacity, N_MARKERS), -1, dtype=np.int32)
        self._prior_markers: np.ndarray | None = None
        self._prior_mean: np.ndarray | None = None  # (21, 3) their weighted mean
        self._gone = np.zeros((4, 4), dtype=int)  # frames since each long finger's 4 markers were seen
        self._thumb_mcp_gone = 0  # frames since the thumb's MCP marker was seen whole
        self._watch = FingerWatch(s.refit)
        self._palm_anchor = self.reference.copy()  # the wrist's orientation when last seen by its palm

    # --- models -------------------------------------------------------------------------------
    def _fx(self, sigmas: np.ndarray, dt: float) -> np.ndarray:
        """Random walk: unchanged. Constant velocity with damped rates (a first-order
        Gauss–Markov velocity, time constant τ): v ← a·v, x ← x + τ(1 − a)·v, a = exp(−dt/τ), so a
        joint nobody sees any more (an occluded fingertip) stops instead of running to its limit."""
        if not self.cv:
            return sigmas
        tau = self.s.rate_time_constant_s
        a = np.exp(-dt / tau)
        out = sigmas.copy()
        out[:, :N_STATE] += tau * (1.0 - a) * sigmas[:, N_STATE:]
        out[:, N_STATE:] *= a
        return out

    def _process_noise(self, dt: float) -> np.ndarray:
        s = self.s
        if not self.cv:
            per = np.concatenate([np.full(3, s.step_pos), np.full(3, s.step_rot), np.full(N_JOINTS, s.step_joint)])
            return np.diag(per**2)
        # white-acceleration noise of the undamped model (τ ≫ dt, so the damping barely changes it)
        qc = np.concatenate([np.full(3, s.accel_pos), np.full(3, s.accel_rot), np.full(N_JOINTS, s.accel_joint)])
        q = np.zeros((self.dim, self.dim))
        i = np.arange(N_STATE)
        q[i, i] = qc * dt**3 / 3
        q[i, i + N_STATE] = q[i + N_STATE, i] = qc * dt**2 / 2
        q[i + N_STATE, i + N_STATE] = qc * dt
        return q

    def _init_filter(self, x0: np.ndarray) -> None:
        s = self.s
        x = np.zeros(self.dim)
        x[:N_STATE] = x0
        sd = [np.full(3, s.init_sigma_pos), np.full(3, s.init_sigma_rot), np.full(N_JOINTS, s.init_sigma_joint)]
        if self.cv:
            sd.append(np.full(N_STATE, s.init_sigma_vel))
        self.ukf.x = x
        self.ukf.P = np.diag(np.concatenate(sd) ** 2)

    # --- per frame ----------------------------------------------------------------------------
    def predict(self) -> None:
        """Propagate the state one frame and compute the prior's marker sigma points."""
        self.ukf.predict(dt=self.dt)
        self._prior_markers = pose_markers(self.ukf.sigmas_f, self.reference, self.geometry)
        # their mean, which the ROI, the 3-D and 2-D assignments, the swap check and the shared detections all read
        self._prior_mean = weighted_mean(self.ukf.Wm, self._prior_markers)

    def roi(self, width: int, height: int) -> tuple[int, int, int, int] | None:
        """Pixel box (u0, v0, u1, v1) around the predicted markers, or None (whole frame) when lost."""
        if self.lost or self._prior_markers is None:
            return None
        return pixel_box(self.intrinsics.project(self._prior_mean), self.s.roi_margin_px, width, height)

    def _noise_3d(self, xyz: np.ndarray, centroid_px: np.ndarray | None = None) -> np.ndarray:
        """(N, 3) detections → (N, 3, 3) covariance: lateral pixel noise, axial depth noise along the
        ray; a partly hidden marker's (``centroid_px`` (N,) > 0, its centroid's extra uncertainty)
        adds that lateral spread and ``partial_depth_sigma_m`` axially."""
        s = self.s
        z = xyz[:, 2]
        f = 0.5 * (self.intrinsics.fx + self.intrinsics.fy)
        lat = z * s.pixel_sigma / f
        ax = s.depth_sigma0 + s.depth_sigma_k * (z - s.depth_sigma_z0) ** 2
        extra_lat2 = extra_ax2 = 0.0
        if centroid_px is not None:
            partial = centroid_px > 0
            extra_lat2 = (z * centroid_px / f) ** 2
            extra_ax2 = np.where(partial, s.partial_depth_sigma_m**2, 0.0)
        ray = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
        iso = lat**2 + s.model_sigma**2 + extra_lat2
        return iso[:, None, None] * np.eye(3) + (ax**2 + extra_ax2 - lat**2 - extra_lat2)[:, None, None] * ray[:, :, None] * ray[:, None, :]

    def _noise_2d(self, depth: np.ndarray) -> np.ndarray:
        """(M,) marker depths (m) → (M,) pixel variance: centroid noise plus the model error seen at that depth."""
        f = 0.5 * (self.intrinsics.fx + self.intrinsics.fy)
        return self.s.pixel_sigma**2 + (f * self.s.model_sigma / depth) ** 2

    def update(self, uv: np.ndarray, xyz: np.ndarray, centroid_px: np.ndarray | None = None,
               depth: np.ndarray | None = None, marker_diameter_m: float | None = None,
               area_ratio: np.ndarray | None = None) -> None:
        """Assign and fuse one frame's detections: uv (N, 2) px, xyz (N, 3) m with NaN rows for 2-D
        only, centroid_px (N,) extra centroid uncertainty of each partly hidden detection (px; None:
        0), depth (H, W) m the frame's depth image (NaN invalid; None: not used),
        which tells where hidden markers cannot be (see :func:`~synergrasp.estimation.free_space.out_of_sight_flexion`),
        marker_diameter_m the markers' diameter (the detector's) and area_ratio (N,) each blob's
        area over a whole marker's at its depth (None: no detection is shared, see
        :mod:`~synergrasp.estimation.shared_blobs`).

        A partly hidden detection with depth enters in 3-D with its loose depth (:meth:`_noise_3d`)
        unless another marker explains it much better (a fragment of that marker); one no marker
        takes in 3-D, or whose depth the posterior rejects, is used in 2-D, its pixels being valid
        whatever its depth.
        Pairs the posterior still cannot explain (further than ``outlier_m`` from their marker,
        typically a detection taken by a neighbouring marker whose own detection dropped out) are
        removed and the update is redone from the prior without them.
        """
        s = self.s
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        xyz = np.asarray(xyz, dtype=float).reshape(-1, 3)
        spread = np.zeros(len(uv)) if centroid_px is None else np.asarray(centroid_px, dtype=float).reshape(-1)
        has3 = np.isfinite(xyz).all(axis=1) & (xyz[:, 2] > 0) if len(xyz) else np.zeros(0, dtype=bool)
        idx3 = np.flatnonzero(has3)
        p3 = xyz[has3]
        r3 = self._noise_3d(p3, spread[has3]) if len(p3) else np.zeros((0, 3, 3))
        rows3, cols3 = self._associate_3d(p3, r3, spread[has3] > 0)
        if s.swaps.enabled and len(rows3):
            rows3, cols3 = self._undo_swaps(p3, rows3, cols3)
        # 2-D detections and partly hidden ones (whose pixels hold where their depth does not)
        idx2 = np.flatnonzero(np.isfinite(uv).all(axis=1) & (~has3 | (spread > 0)))
        q2 = uv[idx2]
        e2 = spread[idx2] ** 2
        free2 = np.flatnonzero(~np.isin(idx2, idx3[rows3]))
        rows2, cols2 = self._associate_2d(q2[free2], e2[free2], cols3)
        rows2 = free2[rows2]
        shared = self._shared(idx3[rows3], cols3, idx2[rows2], cols2, uv, marker_diameter_m, area_ratio)
        if len(shared[0]):  # the assigned marker's own pair gives way to the shared measurement
            keep3, keep2 = ~np.isin(cols3, shared[0]), ~np.isin(cols2, shared[0])
            rows3, cols3, rows2, cols2 = rows3[keep3], cols3[keep3], rows2[keep2], cols2[keep2]
        whole = np.concatenate([cols3[spread[idx3[rows3]] == 0], cols2[e2[rows2] == 0]])
        seen = np.concatenate([cols3, cols2, shared[0], shared[1]])
        palm = int(np.isin(seen, PALM_MARKERS).sum())
        priors = self._priors(seen, whole, depth, cols3[spread[idx3[rows3]] == 0])
        if palm < s.min_palm_markers:
            priors = tuple(np.concatenate(pair) for pair in zip(priors, self._wrist_hold()))
        prior = (self.ukf.x.copy(), self.ukf.P.copy())
        nis = self._fuse(p3, q2, r3, rows3, cols3, rows2, cols2, priors, e2, shared)
        if not (np.isfinite(self.ukf.x).all() and np.isfinite(self.ukf.P).all()):  # numerically failed update
            self.ukf.x, self.ukf.P = prior
            rows3 = cols3 = rows2 = cols2 = np.zeros(0, dtype=int)
            shared = _NO_SHARED
            nis = np.nan
        post = pose_markers(self.ukf.x[:N_STATE], self.reference, self.geometry)
        if len(rows3) + len(rows2):
            bad3 = np.linalg.norm(post[cols3] - p3[rows3], axis=1) > s.outlier_m
            f = 0.5 * (self.intrinsics.fx + self.intrinsics.fy)
            bad2 = np.linalg.norm(self.intrinsics.project(post[cols2]) - q2[rows2], axis=1) > f * s.outlier_m / post[cols2, 2]
            if bad3.any() or bad2.any():
                # a partly hidden detection whose depth the posterior rejects keeps its pixels if they fit
                redo = bad3 & (spread[idx3[rows3]] > 0)
                back = np.searchsorted(idx2, idx3[rows3[redo]])
                fits = np.linalg.norm(self.intrinsics.project(post[cols3[redo]]) - q2[back], axis=1) <= (
                    f * s.outlier_m / post[cols3[redo], 2])
                rows2 = np.concatenate([rows2[~bad2], back[fits]])
                cols2 = np.concatenate([cols2[~bad2], cols3[redo][fits]])
                rows3, cols3 = rows3[~bad3], cols3[~bad3]
                self.ukf.x, self.ukf.P = prior
                nis = self._fuse(p3, q2, r3, rows3, cols3, rows2, cols2, priors, e2, shared)
                post = pose_markers(self.ukf.x[:N_STATE], self.reference, self.geometry)
        if self.count < len(self.assignment):
            self.assignment[self.count, cols3] = idx3[rows3]
            self.assignment[self.count, cols2] = idx2[rows2]
            self.assignment[self.count, shared[0]] = self.assignment[self.count, shared[1]] = shared[4]
        self._fold_orientation()
        if np.isin(np.concatenate([cols3, cols2, shared[0], shared[1]]), PALM_MARKERS).sum() >= s.min_palm_markers:
            self._palm_anchor = self.reference.copy()
        if s.refit.enabled:
            self._refit_fingers(p3, rows3, cols3, post)
        self._finish_frame(len(rows3) + len(rows2) + 2 * len(shared[0]), p3[rows3], post[cols3], nis, p3, post)

    def _refit_fingers(self, p3: np.ndarray, rows3: np.ndarray, cols3: np.ndarray, post: np.ndarray) -> None:
        """Long fingers whose labels may have locked wrong are fitted again from the detections no
        other finger took (:mod:`~synergrasp.estimation.finger_refit`); a fit that explains more
        of them, or as many off two joint limits, restarts its joints there."""
        r, x = self.s.refit, self.ukf.x
        for f in np.flatnonzero(self._watch.symptoms(x[:N_STATE], post, p3, rows3, cols3)):
            self._watch.reset(f)
            taken = np.zeros(len(p3), dtype=bool)
            taken[rows3[~np.isin(cols3, LONG_MARKERS[f])]] = True
            q, fit, own = refit_finger(lambda st: pose_markers(st, self.reference, self.geometry), x[:N_STATE], f,
                                       p3[~taken], r)
            new = x[:N_STATE].copy()
            new[FINGER_JOINTS[f]] = q
            freed = on_two_limits(x, r.limit_margin)[f] and not on_two_limits(new, r.limit_margin)[f]
            if fit >= r.min_explained and (fit > own or (freed and fit == own)):
                idx = np.concatenate([FINGER_JOINTS[f], FINGER_JOINTS[f] + N_STATE]) if self.cv else FINGER_JOINTS[f]
                x[idx] = np.concatenate([q, np.zeros(len(idx) - 3)])
                self.ukf.P[idx, :] = self.ukf.P[:, idx] = 0.0
                self.ukf.P[idx, idx] = np.where(idx < N_STATE, self.s.init_sigma_joint, self.s.init_sigma_vel) ** 2

    def _associate_3d(self, p3: np.ndarray, r3: np.ndarray, partial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gated Hungarian assignment of 3-D detections (N3, 3) with noise r3 (N3, 3, 3) to the
        predicted markers; a partly hidden one (``partial`` (N3,)) that another marker explains
        much better (:func:`unambiguous`) is left out. Returns (rows3, cols3): detection rows and
        marker indices."""
        s = self.s
        if not len(p3):
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        mean3 = self._prior_mean
        d2, logdet = mahalanobis_cost(mean3, weighted_cov(self.ukf.Wc, self._prior_markers - mean3), p3, r3)
        rows3, cols3 = assign(gated_cost(d2, logdet, s.gate_3d), np.inf)
        keep = ~partial[rows3] | unambiguous(d2 + logdet, rows3, cols3, s.ambiguity_nll)
        return rows3[keep], cols3[keep]

    def _undo_swaps(self, p3: np.ndarray, rows3: np.ndarray, cols3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The 3-D assignment (rows3, cols3) with the swapped labels of long fingers undone
        (:func:`~synergrasp.estimation.label_swaps.consider_swaps`; a finger's MCP where it was
        detected, else where it is predicted)."""
        marker_of = np.full(N_MARKERS, -1)
        marker_of[cols3] = rows3
        mcp_row = marker_of[CHAINS[:, 0]]
        mcp = np.where((mcp_row >= 0)[:, None], p3[mcp_row], self._prior_mean[CHAINS[:, 0]])
        marker_of, changed = consider_swaps(p3, marker_of, mcp, self.geometry.lengths, self.s.swaps)
        if not changed:
            return rows3, cols3
        cols3 = np.flatnonzero(marker_of >= 0)
        return marker_of[cols3], cols3

    def _shared(self, rows3: np.ndarray, cols3: np.ndarray, rows2: np.ndarray, cols2: np.ndarray, uv: np.ndarray,
                diameter_m: float | None, area_ratio: np.ndarray | None) -> tuple:
        """Detections two markers share (:mod:`~synergrasp.estimation.shared_blobs`): (a, b (K,) the
        marker assigned and the one sharing its detection, q (K, 2) px the detection, var (K,) px²
        its variance, row (K,) its row in the frame's detections). rows3 / rows2 (rows of ``uv``)
        and cols3 / cols2: the frame's pairs; area_ratio (N,) each blob's area over a whole marker's."""
        if not (self.s.shares.enabled and diameter_m and area_ratio is not None) or not (len(cols3) + len(cols2)):
            return _NO_SHARED
        mean = self._prior_mean
        pred_uv = self.intrinsics.project(mean)
        row = np.full(N_MARKERS, -1)
        row[cols3], row[cols2] = rows3, rows2
        f = 0.5 * (self.intrinsics.fx + self.intrinsics.fy)
        with np.errstate(invalid="ignore"):
            merged = (row >= 0) & (np.asarray(area_ratio)[row] >= self.s.shares.area_ratio)
        pairs = shared_pairs(pred_uv, mean[:, 2], merged, diameter_m, f, self.s.shares)
        if not len(pairs):
            return _NO_SHARED
        a, b = pairs.T
        sep = np.linalg.norm(pred_uv[a] - pred_uv[b], axis=1)
        var = self._noise_2d(0.5 * (mean[a, 2] + mean[b, 2])) + (sep / 4) ** 2
        return a, b, uv[row[a]], var, row[a]

    def _associate_2d(self, q2: np.ndarray, e2: np.ndarray, taken3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gated Hungarian assignment of 2-D detections (N2, 2) with extra centroid variance e2
        (N2,) px² to the markers ``taken3`` (marker indices assigned in 3-D) left free; a detection
        another marker explains much better is left out. Returns (rows2, cols2)."""
        s = self.s
        if not len(q2):
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        H = self._prior_markers
        wm, wc = self.ukf.Wm, self.ukf.Wc
        free = np.setdiff1d(np.arange(N_MARKERS), taken3)
        U = self.intrinsics.project(H)
        mean2 = weighted_mean(wm, U)
        cov2 = weighted_cov(wc, U - mean2)
        noise = self._noise_2d(self._prior_mean[:, 2])
        d2, logdet = mahalanobis_cost(mean2, cov2 + noise[:, None, None] * np.eye(2), q2, e2[:, None, None] * np.eye(2))
        rows2, c = assign(gated_cost(d2[:, free], logdet[:, free], s.gate_2d), np.inf)
        cols2 = free[c]
        keep = unambiguous(d2 + logdet, rows2, cols2, s.ambiguity_nll)
        return rows2[keep], cols2[keep]

    def _priors(self, seen: np.ndarray, whole: np.ndarray, depth: np.ndarray | None, firm: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pseudo-measurements for finger joints the camera cannot see this frame.

        seen: marker indices assigned this frame; whole: those of them seen whole (not partly
        hidden); firm: those seen whole in 3-D; depth: the frame's depth image or None. Returns (A (k, 23), b (k,), σ (k,)): measurements
        A·x ≈ b with standard deviations σ on the pose state.

        - A finger whose MCP marker is seen (within 3 frames) but none of its PIP, DIP and tip
          markers for ``prior_after_frames`` frames, while the camera looks onto the back of the
          hand (palm normal within acos(``curl_view_cos``) of the viewing ray), has curled under the
          palm: its MCP and PIP flexion are drawn to ``curl_prior`` and its abduction to 0 (a fist
          is adducted). Seen from the side (a semi-pronated hand), a finger vanishes behind the
          object or its neighbours at any flexion: no curl is assumed, but where the depth image
          shows the camera seeing past the finger's predicted markers, its MCP and PIP are drawn
          to the flexion that puts them out of sight (:func:`~synergrasp.estimation.free_space.out_of_sight_flexion`).
        - A finger whose PIP marker is seen but neither its DIP nor its tip (for as long) has an
          unobservable PIP: it follows the MCP, PIP ≈ ``pip_mcp_ratio``·MCP (the flexion coupling of grasping).
          Unless that PIP marker is seen whole in 3-D (``firm``: markers so assigned), its pixels
          leave MCP flexion and abduction to trade along the ray, so the abduction is drawn to the
          synergy prior's value given the other joints (σ ``coupled_abd_sigma``): on the tuning
          seeds' broad study a PIP marker taken with an occluder's depth dragged an index finger
          20° sideways and 60° off in flexion.
        - While the thumb's MCP marker is not seen whole, its MCP abduction is drawn to 0
          (σ ``thumb_abd_sigma``): only that marker's sideways offset of a few mm separates it from
          the CMC abduction, and a partly hidden marker's centroid is off by as much.
        - With ``synergy_prior``, every long finger whose PIP, DIP and tip markers have stayed
          unseen that long also follows :meth:`_synergy_rows` (the joint's most likely value given
          the seen ones) while the seen joints move (:meth:`_seen_joints_move`: pulled on every
          frame of a still hold, a finger last seen in it would be dragged to the population's
          grasp), except where the depth image bounds it: on a frame that pushes it out of
          sight, and while the prior's posture is one the camera would see past
          (:meth:`_synergy_fingers`); the synergy says where within the bounds a grasp puts it.
        """
        s = self.s
        hit = np.zeros(N_MARKERS, dtype=bool)
        hit[seen] = True
        self._thumb_mcp_gone = 0 if THUMB_MCP_MARKER in whole else self._thumb_mcp_gone + 1
        # frames since each long finger's MCP, PIP, DIP and tip markers were last seen (4, 4)
        gone = self._gone = np.where(hit[LONG_MARKERS], 0, self._gone + 1)
        mcp_seen, pip_seen = gone[:, 0] < 3, gone[:, 1] < 3
        distal_gone = gone[:, 2:].min(axis=1) >= s.prior_after_frames
        view = self.ukf.x[POSITION_STATES] / max(np.linalg.norm(self.ukf.x[POSITION_STATES]), 1e-9)
        back_in_view = float(self.reference[:, 1] @ view) > s.curl_view_cos
        hidden = mcp_seen & distal_gone & (gone[:, 1] >= s.prior_after_frames)
        curled = hidden & back_in_view
        coupled = pip_seen & distal_gone & ~curled
        rows, b, sig = [], [], []

        def pull(coefficients: dict[int, float], target: float, sigma: float) -> None:
            """Σ coefficient·x[joint] ≈ target (± sigma), joints as state indices."""
            a = np.zeros(N_STATE)
            for j, c in coefficients.items():
                a[j] = c
            rows.append(a)
            b.append(target)
            sig.append(sigma)

        moved = np.zeros(4, dtype=bool)  # fingers the depth image pushes out of sight this frame
        for f in np.flatnonzero(hidden & ~back_in_view):
            flex = out_of_sight_flexion(self._view(), self.ukf.x[:N_STATE], f, depth)
            if flex is not None:
                moved[f] = True
                pull({MCP_FLEX[f]: 1.0}, flex[0], s.coupling_sigma)
                pull({PIP_FLEX[f]: 1.0}, flex[1], s.coupling_sigma)
        # where the camera would see a finger it is not: that bound acts alone until it holds
        unseen = (gone[:, 1:] >= s.prior_after_frames).all(axis=1) & ~moved
        if s.synergy_prior and unseen.any() and self._seen_joints_move(np.flatnonzero(unseen)):
            fingers = self._synergy_fingers(np.flatnonzero(unseen), depth)
            if len(fingers):
                a, target = self._synergy_rows(fingers)
                rows.extend(a)
                b.extend(target)
                sig.extend(np.ones(len(target)))
        for f in np.flatnonzero(curled):
            pull({MCP_FLEX[f]: 1.0}, s.curl_prior[0], s.curl_sigma)
            pull({PIP_FLEX[f]: 1.0}, s.curl_prior[1], s.curl_sigma)
            pull({MCP_ABD[f]: 1.0}, 0.0, s.curl_sigma)
        if self._thumb_mcp_gone >= s.prior_after_frames:
            pull({THUMB_MCP_ABD: 1.0}, 0.0, s.thumb_abd_sigma)
        for f in np.flatnonzero(coupled):
            pull({PIP_FLEX[f]: 1.0, MCP_FLEX[f]: -s.pip_mcp_ratio}, 0.0, s.coupling_sigma)
            if LONG_MARKERS[f, 1] not in firm:
                abd = np.array([MCP_ABD[f] - JOINT_STATES.start])
                mean, _ = self.prior.conditional(abd, np.delete(self.ukf.x[JOINT_STATES], abd))
                pull({MCP_ABD[f]: 1.0}, float(mean[0]), s.coupled_abd_sigma)
        return np.array(rows).reshape(-1, N_STATE), np.array(b), np.array(sig)

    def _wrist_hold(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pseudo-measurements (A (3, 23), b (3,), σ (3,)) holding the wrist's orientation at
        ``_palm_anchor``, its value when at least ``min_palm_markers`` palm-fixed markers were last
        assigned. With fewer (a hand seen by its wrist and thumb alone, the fingers behind the
        object), the rotation about the markers seen is left to the finger joints, which trade it
        freely: on the tuning seeds' overhead holds it wandered 10–30°. The state's orientation is
        an error about ``reference``: R = reference·exp(x), so R = anchor at x = log(referenceᵀ·anchor)."""
        a = np.zeros((3, N_STATE))
        a[:, ORIENTATION_STATES] = np.eye(3)
        b = Rotation.from_matrix(self.reference.T @ self._palm_anchor).as_rotvec()
        return a, b, np.full(3, self.s.palm_hold_sigma)

    def _seen_joints_move(self, fingers: np.ndarray) -> bool:
        """Whether the joints other than those of long fingers ``fingers`` move: their RMS rate
        (the constant-velocity model's) at least ``synergy_min_rate``; always with the random walk,
        which has no rates. A synergy couples motions: while the seen joints hold still, nothing
        tells a hidden finger to move, and the filter keeps it where it was last seen."""
        if not self.cv:
            return True
        hidden = np.concatenate([[MCP_FLEX[f], MCP_ABD[f], PIP_FLEX[f]] for f in fingers])
        rates = np.delete(self.ukf.x[N_STATE:][JOINT_STATES], hidden - JOINT_STATES.start)
        return float(np.sqrt(np.mean(rates**2))) >= self.s.synergy_min_rate

    def _synergy_fingers(self, fingers: np.ndarray, depth: np.ndarray | None) -> np.ndarray:
        """Those of the unseen long fingers ``fingers`` whose most likely posture under the synergy
        prior the camera would not see past in ``depth`` (:func:`~synergrasp.estimation.free_space.seen_past`; all without a depth
        image): where it would, the prior is not followed, as the finger is not there."""
        if depth is None:
            return fingers
        hidden = self._hidden_joints(fingers)
        mean, _ = self.prior.conditional(hidden, np.delete(self.ukf.x[JOINT_STATES], hidden))
        state = self.ukf.x[:N_STATE].copy()
        state[hidden + JOINT_STATES.start] = mean
        return np.array([f for f in fingers if not seen_past(self._view(), state[None], f, depth)[0]], dtype=int)

    @staticmethod
    def _hidden_joints(fingers: np.ndarray) -> np.ndarray:
        """Sorted joint indices (into the 17) of long fingers ``fingers``' MCP flexion, abduction and PIP flexion."""
        return np.sort(np.concatenate([[MCP_FLEX[f], MCP_ABD[f], PIP_FLEX[f]] for f in fingers])) - JOINT_STATES.start

    def _synergy_rows(self, fingers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whitened pseudo-measurements (A (k, 23), b (k,), unit σ) of the synergy prior for long
        fingers ``fingers`` (0 = index): their MCP flexion, abduction and PIP flexion given the
        filter's other joints, x_h ~ N(μ, C) written as L⁻¹ x_h ≈ L⁻¹ μ with C = L Lᵀ."""
        hidden = self._hidden_joints(fingers)
        q = self.ukf.x[JOINT_STATES]
        mean, cov = self.prior.conditional(hidden, np.delete(q, hidden))
        inv = np.linalg.inv(np.linalg.cholesky(cov * self.s.synergy_scale**2))
        a = np.zeros((len(hidden), N_STATE))
        a[:, hidden + JOINT_STATES.start] = inv
        return a, inv @ mean

    def _view(self) -> View:
        """What the free-space tests need of the tracker: the current reference, the hand, the camera."""
        s = self.s
        return View(lambda states: pose_markers(states, self.reference, self.geometry), self.intrinsics,
                    s.free_space_patch_px, s.free_space_band_m, s.free_space_markers, s.flex_step)

    def _fuse(self, p3, q2, r3, rows3, cols3, rows2, cols2, priors=None, e2=None, shared=None) -> float:
        """The UKF update with the assigned markers only, the detections two markers share
        (``shared``, see :meth:`_shared`: the projection of their midpoint), and the
        pseudo-measurements ``priors`` (A, b, σ) of :meth:`_priors`. Returns NIS per measured dof
        (NaN if none)."""
        A, target, sig = priors if priors is not None else (np.zeros((0, N_STATE)), np.zeros(0), np.zeros(0))
        sa, sb, sq, svar, _ = shared if shared is not None else _NO_SHARED
        H = self._prior_markers
        n_sig = len(self.ukf.Wm)
        n3, n2, ns, nc = len(rows3), len(rows2), len(sa), len(target)
        m = 3 * n3 + 2 * n2 + 2 * ns + nc
        if not m:
            self.ukf.update(None)
            return np.nan
        z = np.concatenate([p3[rows3].ravel(), q2[rows2].ravel(), sq.ravel(), target])
        hs = np.empty((n_sig, m))
        hs[:, : 3 * n3] = H[:, cols3].reshape(n_sig, -1)
        hs[:, m - nc :] = self.ukf.sigmas_f[:, :N_STATE] @ A.T
        R = np.zeros((m, m))
        R[np.arange(m - nc, m), np.arange(m - nc, m)] = sig**2
        if ns:
            at = m - nc - 2 * ns + np.arange(2 * ns)
            hs[:, at] = self.intrinsics.project(0.5 * (H[:, sa] + H[:, sb])).reshape(n_sig, -1)
            R[at, at] = np.repeat(svar, 2)
        if n3:
            blk = 3 * np.arange(n3)[:, None, None] + np.arange(3)
            R[blk.transpose(0, 2, 1), blk] = r3[rows3]
        if n2:
            hs[:, 3 * n3 : 3 * n3 + 2 * n2] = self.intrinsics.project(H[:, cols2]).reshape(n_sig, -1)
            idx = 3 * n3 + np.arange(2 * n2)
            var = self._noise_2d(self._prior_mean[cols2, 2]) + (0.0 if e2 is None else e2[rows2])
            R[idx, idx] = np.repeat(var, 2)
        self.ukf.update(z, R=R, sigmas_h=hs)
        return self.ukf.nis / m

    def _fold_orientation(self) -> None:
        x = self.ukf.x
        x[JOINT_STATES] = np.clip(x[JOINT_STATES], JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
        self.reference = self.reference @ rotvec_to_matrix(x[ORIENTATION_STATES])
        x[ORIENTATION_STATES] = 0.0

    def _near(self, cloud: np.ndarray, markers: np.ndarray) -> int:
        """How many 3-D detections (N, 3) lie within the hand's reach around markers (21, 3)."""
        if not len(cloud):
            return 0
        centre = markers.mean(axis=0)
        radius = np.linalg.norm(markers - centre, axis=1).max() + self.s.near_margin_m
        return int((np.linalg.norm(cloud - centre, axis=1) < radius).sum())

    def _finish_frame(self, assigned: int, obs: np.ndarray, fitted: np.ndarray, nis: float, cloud: np.ndarray,
                      pred: np.ndarray) -> None:
        """Book-keeping after an update: residual, divergence watch, re-acquisition, the output row.

        A frame is poor when fewer than ``min_markers`` markers were assigned, fewer than
        ``min_markers_3d`` of them in 3-D (pixels alone hold the hand's depth loosely: held by
        five 2-D markers, a wrist drifted 15 cm along the optical axis), or the assigned 3-D
        detections are fewer than ``min_explained`` of those near the estimated hand (a filter
        locked onto a wrong configuration explains only part of the hand). ``starve_frames`` poor
        frames in a row, or a window whose mean NIS or residual is too high, mean divergence:
        those frames are marked lost and re-acquisition starts.
        """
        s = self.s
        k = self.count
        x = self.ukf.x
        residual = float(np.sqrt(((fitted - obs) ** 2).sum(axis=1).mean())) if len(obs) else np.nan
        if not np.isnan(nis):
            self._nis.append(nis)
            self._res.append(residual)
        poor = assigned < s.min_markers or len(obs) < s.min_markers_3d or len(obs) < s.min_explained * self._near(cloud, pred)
        self._starved = self._starved + 1 if poor else 0
        self._fine = 0 if poor or np.isnan(nis) else self._fine + 1
        full = len(self._nis) == s.nis_window
        diverged = self._starved >= s.starve_frames or (
            full and (sum(self._nis) / len(self._nis) > s.nis_limit or sum(self._res) / len(self._res) > s.residual_limit)
        )
        if diverged and not self.lost:
            self.lost = True
            self.status[max(0, k - self._starved + 1) : k] = LOST
        self.position[k] = x[POSITION_STATES]
        self.rotation[k] = self.reference
        self.joints[k] = x[JOINT_STATES]
        self.detected[k] = assigned
        self.residual[k] = residual
        self.nis[k] = nis
        if self.lost and not diverged and self._fine >= s.nis_window:
            self.lost = False  # a filter starved for a while that explains the hand again a whole window long
        if self.lost:
            self._reacquire(cloud)
        elif self._starved == 0 and not np.isnan(nis):
            self.last_good = (x[:N_STATE].copy(), self.reference.copy())
        self.status[k] = LOST if self.lost else (CALIBRATING if k < self.calibration_end else TRACKING)
        self.count += 1

    def _reacquire(self, cloud: np.ndarray) -> None:
        """Re-initialise from a robust fit of this frame's 3-D detections (N, 3) when one explains
        enough of them; otherwise stay lost and try again next frame."""
        s = self.s
        if len(cloud) < s.reacquire_min:
            return
        good_x, good_ref = self.last_good
        guesses = [self.last_good, (self.ukf.x[:N_STATE].copy(), self.reference.copy())]
        markers = pose_markers(good_x, good_ref, self.geometry)
        centre = markers.mean(axis=0)
        near = cloud[np.linalg.norm(cloud - centre, axis=1) < 0.25]
        if len(near):
            shifted = good_x.copy()
            shifted[POSITION_STATES] += np.median(near, axis=0) - centre
            guesses.append((shifted, good_ref))
        for gx, gref in guesses:
            x, ref, count, rms = robust_fit(cloud, gx, gref, self.geometry)
            if not (count >= s.reacquire_min and rms < s.reacquire_rms):
                continue
            if count < s.min_explained * self._near(cloud, pose_markers(x, ref, self.geometry)):
                continue
            self.reference = self._palm_anchor = ref
            self._init_filter(x)
            self._nis.clear()
            self._res.clear()
            self._starved = 0
            self.lost = False
            self.last_good = (x.copy(), ref.copy())
            # the row of this frame reports the re-acquired estimate
            k = self.count
            self.position[k], self.rotation[k], self.joints[k] = x[POSITION_STATES], ref, x[JOINT_STATES]
            self.detected[k] = count
            self.residual[k] = rms
            return

    def step(self, uv: np.ndarray, xyz: np.ndarray, centroid_px: np.ndarray | None = None,
             depth: np.ndarray | None = None, marker_diameter_m: float | None = None,
             area_ratio: np.ndarray | None = None) -> None:
        """predict + update for one frame."""
        self.predict()
        self.update(uv, xyz, centroid_px, depth, marker_diameter_m, area_ratio)
