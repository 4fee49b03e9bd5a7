"""Blob measurement of the marker detector: moments, splitting of touching and chained discs,
colour classification, depth of a blob's surface, occlusion, duplicates."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from synergrasp.capture.color_model import ColorModel
from synergrasp.capture.markers._kernels import (
    classify_nb, moment_nb, occluded_nb, suppress_nb, surface_depth_nb, weak_box_sums_nb,
)
from synergrasp.capture.markers.settings import DetectorSettings


@dataclass
class _Moments:
    """Per-blob measurements (k,): area (px), weighted centroid (cx, cy), major-axis length of the
    moment-equivalent ellipse (px), aspect (major / minor), fill (area / ellipse area) and mean
    colour probability."""

    area: np.ndarray
    cx: np.ndarray
    cy: np.ndarray
    length: np.ndarray
    aspect: np.ndarray
    fill: np.ndarray
    color: np.ndarray


def _moments(lab: np.ndarray, k: int, px: np.ndarray, py: np.ndarray, prob: np.ndarray, sat: np.ndarray) -> _Moments:
    """Blob measurements from pixels: lab (n,) blob index 0..k-1 of each pixel, px, py (n,) their
    coordinates, prob (n,) colour probability, sat (n,) saturation (uint8).

    The centroid is weighted by probability × saturation, so mixed pixels at a marker's edge
    count in proportion to how blue they are; the shape uses binary moments (+1/12 px² per pixel
    for its own extent).
    """
    m = moment_nb(lab, k, px, py, prob, sat)
    return _Moments(area=m[0], cx=m[1], cy=m[2], length=m[3], aspect=m[4], fill=m[5], color=m[6])


def _split_touching(lab: np.ndarray, k: int, px: np.ndarray, py: np.ndarray, candidates: np.ndarray,
                    core: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Split candidate blobs made of several touching discs.

    The cores of a blob are where its distance transform (distance to the background) exceeds
    ``core`` × its maximum: one core for a disc, an ellipse or a blur streak, one per disc for
    discs that touch (the distance drops at each contact). With two or more cores, every pixel
    goes to its nearest core. Returns the new per-pixel blob index and (k',) the original blob
    of every blob.
    """
    lab = lab.copy()
    parent = list(range(k))
    order = np.argsort(lab, kind="stable")
    starts = np.concatenate([[0], np.cumsum(np.bincount(lab, minlength=k))])
    for i in candidates:
        idx = order[starts[i] : starts[i + 1]]
        x, y = px[idx] - px[idx].min() + 1, py[idx] - py[idx].min() + 1
        mask = np.zeros((y.max() + 2, x.max() + 2), np.uint8)
        mask[y, x] = 1
        dist = cv2.distanceTransform(mask, cv2.DIST_L2, 3)
        cores = (dist >= core * dist.max()).astype(np.uint8)
        if cv2.connectedComponents(cores, connectivity=8)[0] < 3:
            continue
        # labels of the nearest zero pixel of the source = the nearest core
        _, nearest = cv2.distanceTransformWithLabels(1 - cores, cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_CCOMP)
        part = nearest[y, x]
        for p in np.unique(part)[1:]:
            lab[idx[part == p]] = len(parent)
            parent.append(i)
    return lab, np.asarray(parent, dtype=np.intp)


def _split_chain(lab: np.ndarray, k: int, px: np.ndarray, py: np.ndarray, candidates: np.ndarray,
                 pieces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cut candidate blobs into ``pieces`` (per candidate) equal lengths along their major axis.

    Returns the new per-pixel blob index and (k',) the original blob of every blob.
    """
    lab = lab.copy()
    parent = list(range(k))
    order = np.argsort(lab, kind="stable")
    starts = np.concatenate([[0], np.cumsum(np.bincount(lab, minlength=k))])
    for i, n in zip(candidates, pieces):
        idx = order[starts[i] : starts[i + 1]]
        x, y = px[idx].astype(float), py[idx].astype(float)
        x, y = x - x.mean(), y - y.mean()
        cxx, cyy, cxy = (x * x).mean(), (y * y).mean(), (x * y).mean()
        angle = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
        t = x * np.cos(angle) + y * np.sin(angle)
        part = np.minimum(((t - t.min()) / max(t.max() - t.min(), 1e-9) * n).astype(int), n - 1)
        for p in range(1, n):
            lab[idx[part == p]] = len(parent)
            parent.append(i)
    return lab, np.asarray(parent, dtype=np.intp)


def _classify(hsv: np.ndarray, model: ColorModel, threshold: float
              ) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int, int]] | None:
    """uint8 mask (1 = marker colour), uint8 probability map (0–255) and the mask's bounding box
    (x, y, w, h) of an HSV image, or None when no pixel passes the threshold. Only pixels inside
    the model's gate box are looked up; one compiled pass, since the vectorised gate, lookup and
    box cost twice as much."""
    mask = np.zeros(hsv.shape[:2], np.uint8)
    pmap = np.zeros(hsv.shape[:2], np.uint8)
    x0, y0, x1, y1 = classify_nb(hsv, model.lut, model.gate_low, model.gate_high,
                                 int(np.ceil(threshold * 255)), mask, pmap)
    if x1 < 0:
        return None
    return mask, pmap, (x0, y0, x1 - x0 + 1, y1 - y0 + 1)


def _surround_mean(pmap: np.ndarray, stats: np.ndarray, own_sum: np.ndarray, own_count: np.ndarray,
                   strong: float) -> np.ndarray:
    """(k,) mean colour probability (0–255) around each blob: over its bounding box grown by 2 px,
    its own pixels and every clearly marker-coloured pixel (probability ≥ ``strong``: a
    neighbouring marker is no speckle) left out.

    stats: (k, 5) cv2 component stats; own_sum, own_count: (k,) sum of the blob's own weak
    probabilities (0–255) and their number.
    """
    total, n = weak_box_sums_nb(pmap, np.ascontiguousarray(stats[:, :4], dtype=np.int64), strong * 255.0)
    n -= own_count
    return np.where(n > 0, (total - own_sum) / np.maximum(n, 1), 0.0)


def _components(mask: np.ndarray, connectivity: int) -> tuple[int, np.ndarray, np.ndarray]:
    """cv2.connectedComponentsWithStats (count, labels, stats), with 16-bit labels when they fit
    (several times faster)."""
    ltype = cv2.CV_16U if mask.size < 2 * 65535 else cv2.CV_32S
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=connectivity, ltype=ltype)
    return n, labels, stats


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    """The mask with its enclosed holes filled (specular highlights inside a marker): the
    morphological clean-up that, unlike a closing, never bridges two markers a pixel apart.
    The background is flooded (4-connected) from a border around the mask; what the flood does
    not reach is a hole."""
    h, w = mask.shape
    padded = np.zeros((h + 2, w + 2), np.uint8)
    padded[1:-1, 1:-1] = mask
    cv2.floodFill(padded, None, (0, 0), 2, flags=4)
    return (padded[1:-1, 1:-1] != 2).view(np.uint8)


def _grouped_surface_depth(group: np.ndarray, values: np.ndarray, k: int,
                           valid_range: tuple[float, float], band: float) -> np.ndarray:
    """(k,) per group: the interquartile mean of the valid values within ``band`` above the
    group's 10th percentile (the nearest surface), NaN for groups without valid values.

    The interquartile mean is as robust as the median (a quarter of outliers on either side
    change nothing) but averages half the pixels, so it resolves depth finer than the sensor's
    quantisation step.
    """
    return surface_depth_nb(np.ascontiguousarray(group, dtype=np.intp), np.ascontiguousarray(values, dtype=np.float64),
                            k, float(valid_range[0]), float(valid_range[1]), float(band))


_RING_DIRECTIONS = np.stack([np.cos(np.arange(16) * np.pi / 8), np.sin(np.arange(16) * np.pi / 8)], axis=1)


def _occluded_fraction(depth: np.ndarray, u: np.ndarray, v: np.ndarray, radius: np.ndarray, z: np.ndarray,
                       band: float, valid_range: tuple[float, float]) -> np.ndarray:
    """(k,) fraction of the valid ones of 16 depth samples on a circle of ``radius`` px around
    each blob that lie more than ``band`` m in front of the blob's depth z (0 where z is NaN or
    no sample is valid)."""
    return occluded_nb(depth, u, v, radius, z, band, valid_range[0], valid_range[1], _RING_DIRECTIONS)


def _ring_depth(depth: np.ndarray, u: float, v: float, radius: float, s: DetectorSettings) -> float:
    """Depth of the surface around a blob without depth: the nearest-surface depth of the
    valid depths in a ring of width ``ring_px`` around its equivalent disc; NaN if none."""
    r_out = radius + 1.0 + s.ring_px
    h, w = depth.shape
    a0, a1 = max(int(u - r_out), 0), min(int(u + r_out) + 2, w)
    b0, b1 = max(int(v - r_out), 0), min(int(v + r_out) + 2, h)
    patch = depth[b0:b1, a0:a1]
    yy, xx = np.mgrid[b0:b1, a0:a1]
    rr = np.hypot(xx - u, yy - v)
    vals = patch[(rr > radius + 1.0) & (rr <= r_out)]
    return float(_grouped_surface_depth(np.zeros(len(vals), np.intp), vals, 1, s.depth_range_m, s.surface_band_m)[0])


def _crowded_specks(u: np.ndarray, v: np.ndarray, speck: np.ndarray, clearance: np.ndarray) -> np.ndarray:
    """(n,) True for the specks with another detection closer than their ``clearance`` (px)."""
    out = np.zeros(len(u), bool)
    if not speck.any() or len(u) < 2:
        return out
    d = np.hypot(u[speck, None] - u[None], v[speck, None] - v[None])
    d[np.arange(int(speck.sum())), np.nonzero(speck)[0]] = np.inf
    out[speck] = d.min(axis=1) < clearance[speck]
    return out


def _suppress_duplicates(uv: np.ndarray, score: np.ndarray, radius: float) -> np.ndarray:
    """Indices of detections kept when those within ``radius`` px of a better one are dropped."""
    if len(uv) < 2:
        return np.arange(len(uv))
    return suppress_nb(np.ascontiguousarray(uv, dtype=np.float64), np.ascontiguousarray(score, dtype=np.float64),
                       float(radius))
