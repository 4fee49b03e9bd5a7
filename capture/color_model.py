"""The markers' colour model: a hue–saturation histogram turned into a per-colour probability.

Colours are OpenCV HSV of 8-bit RGB: hue 0–179 (2° a unit), saturation and value 0–255. The model
is a lookup table ``lut[hue, sat // SAT_STEP]`` in [0, 1]: how much a pixel of that colour looks
like a marker. It starts from a broad blue prior; :meth:`ColorModel.fit` combines it with the
likelihood ratio of the markers' own colours (pixels of blobs accepted under the prior, in the
session's opening frames) against the background's colours (pixels far from anything bluish), so
the session's camera and lighting decide what "blue" is. :meth:`ColorModel.adapt` blends in the
colours of later confident detections slowly, which follows a gradual change of lighting.

Value (brightness) is not modelled, only gated (very dark pixels have no reliable hue): a marker
stays a marker when the light dims or brightens.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import DetectionError

HUE_BINS = 180
SAT_STEP = 4
SAT_BINS = 256 // SAT_STEP


@dataclass(frozen=True)
class ColorSettings:
    """Prior and learning parameters (OpenCV HSV units).

    prior_hue: centre of the blue prior (112 ≈ 224°: blue paper under daylight or LED light).
    prior_hue_flat: half-width of the prior's flat top (hue units); prior_hue_sigma: its
        Gaussian flanks beyond (hue units). Together they span ≈ 95–129 (190°–258°) at 0.5.
    prior_sat_mid, prior_sat_width: the prior rises with saturation as a logistic centred at
        ``prior_sat_mid`` (highlights and grey surfaces are unsaturated).
    min_value: pixels darker than this are never markers (their hue is noise).
    gate_prob: colours with a probability below this are not even looked up (the gate box).
    fg_sigma: Gaussian blur of the learnt marker histogram, (hue units, saturation units):
        the tolerance around the colours actually seen.
    bg_sigma: blur of the background histogram (hue units, saturation units).
    bg_weight: weight of the background density against the marker density.
    prior_weight: share of the prior in the marker density the background is weighed against.
    floor: relative marker density (of its peak) at which the probability falls to ≈ 0.5
        where no background competes.
    """

    prior_hue: float = 112.0
    prior_hue_flat: float = 10.0
    prior_hue_sigma: float = 6.0
    prior_sat_mid: float = 70.0
    prior_sat_width: float = 10.0
    min_value: int = 30
    gate_prob: float = 0.05
    fg_sigma: tuple[float, float] = (3.0, 12.0)
    bg_sigma: tuple[float, float] = (1.0, 4.0)
    bg_weight: float = 1.0
    prior_weight: float = 0.3
    floor: float = 0.05

    def __post_init__(self):
        check_fields(self, DetectionError, positive=("prior_hue_sigma", "prior_sat_width", "fg_sigma", "bg_sigma"), non_negative=("prior_hue", "prior_hue_flat", "prior_sat_mid", "bg_weight"),
              fractions=("gate_prob", "prior_weight", "floor"), at_least={"min_value": 0})


def _blue_prior(settings: ColorSettings) -> np.ndarray:
    """The default model: (HUE_BINS, SAT_BINS) probabilities, a flat-topped blue hue band × a
    saturation logistic."""
    hue = np.arange(HUE_BINS, dtype=float)
    d = np.abs((hue - settings.prior_hue + 90.0) % 180.0 - 90.0)
    beyond = np.maximum(d - settings.prior_hue_flat, 0.0)
    p_hue = np.exp(-0.5 * (beyond / settings.prior_hue_sigma) ** 2)
    sat = (np.arange(SAT_BINS) + 0.5) * SAT_STEP
    p_sat = 1.0 / (1.0 + np.exp(-(sat - settings.prior_sat_mid) / settings.prior_sat_width))
    return p_hue[:, None] * p_sat[None, :]


def color_histogram(hue: np.ndarray, sat: np.ndarray) -> np.ndarray:
    """Counts of (hue, sat) pairs: uint8 arrays of any equal shape -> (HUE_BINS, SAT_BINS) float."""
    index = hue.astype(np.intp).ravel() * SAT_BINS + (sat.ravel() // SAT_STEP).astype(np.intp)
    return np.bincount(index, minlength=HUE_BINS * SAT_BINS).astype(float).reshape(HUE_BINS, SAT_BINS)


def _blur(hist: np.ndarray, sigma: tuple[float, float]) -> np.ndarray:
    """Gaussian blur of a histogram, circular in hue, clamped in saturation."""
    sh, ss = sigma[0], sigma[1] / SAT_STEP
    pad = int(np.ceil(3 * sh)) + 1
    wrapped = np.concatenate([hist[-pad:], hist, hist[:pad]], axis=0).astype(np.float32)
    blurred = cv2.GaussianBlur(wrapped, (0, 0), sigmaX=max(ss, 1e-3), sigmaY=max(sh, 1e-3),
                               borderType=cv2.BORDER_REPLICATE)
    return blurred[pad:-pad].astype(float)


def _background_density(bg: np.ndarray, settings: ColorSettings) -> np.ndarray:
    """The blurred, normalised background density from its counts (HUE_BINS, SAT_BINS)."""
    b = _blur(bg, settings.bg_sigma)
    return b / max(b.sum(), 1e-12)


def _marker_probability(fg: np.ndarray, bg_density: np.ndarray, prior: np.ndarray, settings: ColorSettings) -> np.ndarray:
    """Marker probability per colour from marker counts, the background density and the prior.

    All arrays (HUE_BINS, SAT_BINS). The learnt shape L = f / (f + floor·max f), f the blurred
    marker density, is made monotone in saturation (a colour more saturated than a seen marker
    colour of the same hue is at least as marker-like: brighter light does not lose markers).
    The positive evidence is max(prior, L): learning widens the model to the colours this camera
    gives the markers (compression, white balance) but never narrows the prior. Background
    colours then suppress it by the ratio r = m / (m + w·b), m the marker density mixed with the
    prior's (weight ``prior_weight``), b the blurred background density.
    """
    f = _blur(fg, settings.fg_sigma)
    f = np.maximum.accumulate(f / max(f.sum(), 1e-12), axis=1)
    learnt = f / (f + settings.floor * max(f.max(), 1e-12))
    m = (1.0 - settings.prior_weight) * f + settings.prior_weight * prior / max(prior.sum(), 1e-12)
    ratio = m / (m + settings.bg_weight * bg_density + 1e-12)
    return np.maximum(prior, learnt) * ratio


class ColorModel:
    """The current marker-colour lookup table and the counts it was made from."""

    def __init__(self, settings: ColorSettings | None = None):
        self.settings = settings or ColorSettings()
        self.fg: np.ndarray | None = None
        self.bg: np.ndarray | None = None
        self.prior = _blue_prior(self.settings)
        self._set(self.prior)

    @property
    def learnt(self) -> bool:
        return self.fg is not None

    def _set(self, prob: np.ndarray) -> None:
        self.prob = prob
        self.lut = np.clip(np.rint(prob * 255.0), 0, 255).astype(np.uint8)
        self.gate_low, self.gate_high = self._gate_box(prob)

    def _gate_box(self, prob: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The HSV box (cv2.inRange bounds) holding every colour with probability ≥ gate_prob."""
        hue_ok = np.nonzero((prob >= self.settings.gate_prob).any(axis=1))[0]
        sat_ok = np.nonzero((prob >= self.settings.gate_prob).any(axis=0))[0]
        if hue_ok.size == 0:
            return np.array([1, 1, 1], np.uint8), np.array([0, 0, 0], np.uint8)  # empty box
        lo_h, hi_h = int(hue_ok[0]), int(hue_ok[-1])
        if hi_h - lo_h + 1 > hue_ok.size:
            # The support wraps around red (or has gaps): gate on saturation and value only.
            lo_h, hi_h = 0, HUE_BINS - 1
        return (np.array([lo_h, sat_ok[0] * SAT_STEP, self.settings.min_value], np.uint8),
                np.array([hi_h, 255, 255], np.uint8))

    def fit(self, fg: np.ndarray, bg: np.ndarray) -> None:
        """Learn from marker counts ``fg`` and background counts ``bg`` (see :func:`_marker_probability`)."""
        self.fg = np.asarray(fg, dtype=float).copy()
        self.bg = np.asarray(bg, dtype=float).copy()
        self._bg_density = _background_density(self.bg, self.settings)
        self._set(_marker_probability(self.fg, self._bg_density, self.prior, self.settings))

    def adapt(self, fg: np.ndarray, rate: float) -> None:
        """Blend new marker counts into the learnt ones: fg ← (1−rate)·fg + rate·new (both as
        densities), keeping the background. A model never learnt stays the prior."""
        total = fg.sum()
        if self.fg is None or total <= 0:
            return
        old = self.fg / max(self.fg.sum(), 1e-12)
        self.fg = (1.0 - rate) * old + rate * (fg / total)
        self._set(_marker_probability(self.fg, self._bg_density, self.prior, self.settings))
