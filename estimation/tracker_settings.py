"""The estimation stage's settings (SI units): the filter, its priors and watches, calibration,
grasp extraction and the detector the pipeline runs (:class:`TrackerSettings`; what each does is
described in :mod:`synergrasp.estimation.tracker`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from synergrasp.capture.markers import DetectorSettings
from synergrasp.checks import check_fields
from synergrasp.errors import TrackingError
from synergrasp.estimation.calibration import CalibrationSettings
from synergrasp.estimation.finger_refit import RefitSettings
from synergrasp.estimation.grasp import GraspSettings
from synergrasp.estimation.label_swaps import SwapSettings
from synergrasp.estimation.shared_blobs import ShareSettings
from synergrasp.estimation.ukf import SigmaSettings


@dataclass(frozen=True)
class TrackerSettings:
    """Settings of the estimation stage (SI units): the filter, calibration, grasp extraction and the
    detector the pipeline runs. Process noise: spectral densities of white acceleration (constant
    velocity, per s³) or per-frame standard deviations (random walk)."""

    process: Literal["constant_velocity", "random_walk"] = "constant_velocity"   # or "random_walk"; chosen by measurement (bench track)
    accel_pos: float = 1.5        # m²/s³
    accel_rot: float = 15.0       # rad²/s³
    accel_joint: float = 30.0     # rad²/s³
    rate_time_constant_s: float = 0.3  # damping of the rates (constant-velocity model)
    step_pos: float = 0.008       # m per frame (random walk)
    step_rot: float = 0.06        # rad per frame
    step_joint: float = 0.10      # rad per frame
    depth_sigma0: float = 0.0012  # σ(z) = σ0 + k (z − z0)², axial (Xtion)
    depth_sigma_k: float = 0.0019
    depth_sigma_z0: float = 0.4
    pixel_sigma: float = 0.7      # px, centroid noise
    model_sigma: float = 0.0025   # m, marker vs model (skin, DIP coupling, calibration)
    gate_3d: float = 16.3         # χ²(3) 99.9 %
    gate_2d: float = 13.8         # χ²(2) 99.9 %
    init_sigma_pos: float = 0.01
    init_sigma_rot: float = 0.05
    init_sigma_joint: float = 0.1
    init_sigma_vel: float = 0.2   # per-unit rates (m/s, rad/s)
    nis_window: int = 8           # frames of normalised innovation averaged for divergence
    nis_limit: float = 6.0        # mean NIS per measured dof that means divergence (≈1 when consistent)
    residual_limit: float = 0.012  # m, mean posterior marker residual over the window that means divergence
    min_markers: int = 4          # fewer assigned markers than this ...
    min_markers_3d: int = 3       # ... or fewer assigned 3-D detections (2-D ones alone let the depth drift) ...
    min_explained: float = 0.6    # ... or fewer assigned than this fraction of the detections near the hand ...
    starve_frames: int = 3        # ... for this many frames means the filter lost the hand
    near_margin_m: float = 0.04   # detections this far beyond the hand's extent are not the hand's
    curl_prior: tuple[float, float] = (1.4, 1.6)  # rad, MCP, PIP of a finger curled out of sight (≈85 % of range)
    curl_sigma: float = 0.25      # rad
    curl_view_cos: float = 0.75   # the curl prior needs the back of the hand facing the camera (≤ 41°)
    free_space_band_m: float = 0.02  # depth this far behind a hidden marker: the camera would see it there
    flex_step: float = 0.087      # rad (5°), search step of the flexion that puts a hidden finger out of sight
    free_space_patch_px: int = 3  # half-size of the depth patch that must lie behind a hidden marker
    free_space_markers: int = 1   # hidden markers of a finger the camera must see past to move it
    pip_mcp_ratio: float = 1.15   # PIP ≈ ratio·MCP flexion when only the PIP marker of a finger is seen
    coupling_sigma: float = 0.15  # rad
    coupled_abd_sigma: float = 0.15  # rad, ... and its abduction to the synergy's value unless the PIP marker is seen whole in 3-D
    thumb_abd_sigma: float = 0.15  # rad, thumb MCP abduction drawn to 0 while its marker is unseen
    prior_after_frames: int = 5   # frames a finger must stay partly unseen before its prior applies
    # unseen fingers follow the synergy prior while the seen joints move (with the curl and the depth
    # image's placement where those apply): on the tuning seeds' broad study joints 7.84° → 6.57°,
    # grasps 9.83° → 7.35°; the plain bench track unchanged (its hidden fingers hide in still holds)
    synergy_prior: bool = True
    synergy_scale: float = 1.0    # its conditional standard deviations are scaled by this
    synergy_min_rate: float = 0.3  # rad/s, RMS rate of the seen joints below which the prior does not pull
    # fewer assigned palm-fixed markers than this leave the wrist's rotation to the finger joints: it is
    # held where the palm was last seen, with this σ (rad) (see HandTracker._wrist_hold)
    min_palm_markers: int = 3
    palm_hold_sigma: float = 0.1
    outlier_m: float = 0.010      # posterior residual that marks an assigned pair as wrong
    max_sigma_pos: float = 0.05   # prediction never spreads wider than this (m) ...
    max_sigma_rot: float = 0.3    # ... (rad) ...
    max_sigma_joint: float = 0.3  # ... (rad): an occluded finger stays within its range
    max_sigma_rate: float = 3.0   # (m/s, rad/s)
    reacquire_rms: float = 0.007  # m, accepted robust-fit residual
    reacquire_min: int = 10       # markers the robust fit must explain
    roi_margin_px: float = 25.0   # px around the predicted markers searched by the detector
    partial_area_ratio: float = 0.2  # blobs below this fraction of a marker's area are partly hidden ...
    # ... and their depth is taken with this extra axial σ (on the tuning seeds such blobs' depth lay a
    # median 5 mm in front of the marker, the occluder's edge in it, 90 % within 14–20 mm)
    partial_depth_sigma_m: float = 0.015
    ambiguity_nll: float = 4.6    # a 2-D blob another marker explains 10× likelier (2 ln 10 in d² + ln det) is not used
    calibration_roi_margin_px: float = 60.0  # px around the first frame's detections while calibrating
    sigma: SigmaSettings = field(default_factory=SigmaSettings)
    refit: RefitSettings = field(default_factory=RefitSettings)
    swaps: SwapSettings = field(default_factory=SwapSettings)
    shares: ShareSettings = field(default_factory=ShareSettings)
    calibration: CalibrationSettings = field(default_factory=CalibrationSettings)
    grasp: GraspSettings = field(default_factory=GraspSettings)
    detector: DetectorSettings | None = None   # the marker detector's own defaults when None

    def __post_init__(self):
        check_fields(self, TrackingError, positive=("accel_pos", "accel_rot", "accel_joint", "rate_time_constant_s", "step_pos", "step_rot", "step_joint",
                        "depth_sigma0", "depth_sigma_z0", "pixel_sigma", "model_sigma", "gate_3d", "gate_2d", "init_sigma_pos",
                        "init_sigma_rot", "init_sigma_joint", "init_sigma_vel", "nis_limit", "residual_limit", "curl_prior", "curl_sigma",
                        "flex_step", "pip_mcp_ratio", "palm_hold_sigma", "coupling_sigma", "coupled_abd_sigma", "thumb_abd_sigma", "synergy_scale", "outlier_m",
                        "max_sigma_pos", "max_sigma_rot", "max_sigma_joint", "max_sigma_rate", "reacquire_rms",
                        "partial_depth_sigma_m"),
              non_negative=("depth_sigma_k", "synergy_min_rate", "near_margin_m", "free_space_band_m", "roi_margin_px", "ambiguity_nll",
                            "calibration_roi_margin_px"),
              fractions=("min_explained", "partial_area_ratio"),
              at_least={"nis_window": 1, "min_markers": 1, "min_markers_3d": 0, "min_palm_markers": 0, "starve_frames": 1, "free_space_patch_px": 0, "free_space_markers": 0,
                        "prior_after_frames": 0, "reacquire_min": 1})
