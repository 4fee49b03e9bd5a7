"""The RGB-D sensor's effects on a rendered frame (:func:`apply_sensor`, numba, per frame): a
global (per-channel) gain, additive colour noise; depth with the Xtion axial noise
σ(z) = 0.0012 + 0.0019·(z − 0.4)² m, quantised in disparity to 1/8 px (baseline 0.075 m), invalid
(NaN) outside the range, at depth discontinuities and where a dropout field says so. Noise and
dropout fields are drawn once per session and read at a random offset each frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synergrasp.datasets._kernels import LUT_STEP, SensorFrame, sensor_nb


@dataclass(frozen=True)
class SensorModel:
    """The Xtion-like sensor's colour and depth effects (defaults from its datasheet and the
    published axial-noise fit σ(z) = 0.0012 + 0.0019·(z − 0.4)² m).

    color_noise: σ of the additive colour noise (8-bit levels). baseline_m: projector–camera
    baseline; disparity_step: disparity quantisation (px). depth range (m). edge_jump_m: a depth
    step larger than this to a 4-neighbour invalidates the pixel (silhouettes). dropout: fraction of
    pixels randomly invalid (small clusters). noise_pad: extra rows/columns of the noise fields.
    """

    color_noise: float = 2.5
    sigma0: float = 0.0012
    sigma2: float = 0.0019
    baseline_m: float = 0.075
    disparity_step: float = 1.0 / 8.0
    min_depth_m: float = 0.45
    max_depth_m: float = 3.5
    edge_jump_m: float = 0.02
    dropout: float = 0.004
    noise_pad: int = 64

    def sigma(self, z):
        """Axial depth noise σ (m) at depth z (m)."""
        return self.sigma0 + self.sigma2 * (np.asarray(z) - 0.4) ** 2

    def quantisation_step(self, z, fx: float):
        """Depth step (m) of one disparity quantum at depth z (m)."""
        return np.asarray(z) ** 2 / (fx * self.baseline_m) * self.disparity_step


@dataclass
class SensorFields:
    """Per-session random fields read at a random offset each frame."""

    color: np.ndarray   # (H + pad, W + pad, 3) int8, σ = color_noise (rounded to whole levels)
    depth: np.ndarray   # (H + pad, W + pad) float32, standard normal
    dropout: np.ndarray  # (H + pad, W + pad) bool
    _lut: tuple = ()

    def quantised_depth(self, model: SensorModel, fx: float) -> np.ndarray:
        """The disparity quantisation table of :func:`_quantisation_table`, built once."""
        if not self._lut or self._lut[0] != (model, fx):
            self._lut = ((model, fx), _quantisation_table(model, fx))
        return self._lut[1]

    @classmethod
    def draw(cls, model: SensorModel, width: int, height: int, rng: np.random.Generator) -> "SensorFields":
        shape = (height + model.noise_pad, width + model.noise_pad)
        color = np.clip(np.rint(rng.standard_normal(shape + (3,), dtype=np.float32) * model.color_noise), -127, 127).astype(np.int8)
        depth = rng.standard_normal(shape, dtype=np.float32)
        seeds = rng.random(shape, dtype=np.float32) < model.dropout / 3.0
        drop = seeds.copy()
        drop[1:] |= seeds[:-1]
        drop[:, 1:] |= seeds[:, :-1]
        return cls(color, depth, drop)


def _quantisation_table(model: "SensorModel", fx: float) -> np.ndarray:
    """Depth after disparity quantisation for depths 0, 0.1 mm, 0.2 mm, … up past the range."""
    z = np.arange(1, int((model.max_depth_m + 0.5) / LUT_STEP) + 1) * LUT_STEP
    fb = fx * model.baseline_m
    q = model.disparity_step
    return np.concatenate([[np.nan], fb / (np.floor(fb / (z * q) + 0.5) * q)]).astype(np.float32)


def apply_sensor(
    color: np.ndarray,
    depth: np.ndarray,
    model: SensorModel,
    fields: SensorFields,
    gain: np.ndarray,
    fx: float,
    rng: np.random.Generator,
    out_color: np.ndarray | None = None,
    out_depth: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The sensor's view of a rendered frame.

    color (H, W, 3) uint8 shaded radiance, depth (H, W) float32 m (inf: no surface); gain (3,)
    per-channel lighting gain. Returns colour (H, W, 3) uint8 and depth (H, W) float32 m, NaN invalid.
    """
    h, w = depth.shape
    out_color = np.empty((h, w, 3), np.uint8) if out_color is None else out_color
    out_depth = np.empty((h, w), np.float32) if out_depth is None else out_depth
    pad = model.noise_pad
    o = rng.integers(0, pad + 1, 6)
    g = np.rint(np.asarray(gain, float) * 256).astype(np.int32)
    lut = fields.quantised_depth(model, fx)
    coy, cox, doy, dox, poy, pox = o
    frame = SensorFrame(fields.color, coy, cox, fields.depth, doy, dox, fields.dropout, poy, pox, g[0], g[1], g[2],
                        model.sigma0, model.sigma2, lut, model.min_depth_m, model.max_depth_m, model.edge_jump_m)
    sensor_nb(color, depth, out_color, out_depth, frame)
    return out_color, out_depth
