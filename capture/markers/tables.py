"""The detector's tables: the markers found in a frame (:class:`Detections`), the detections file
(:func:`detections_table`), and the per-mosaic blob tables the detector works on."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from synergrasp.capture.color_model import color_histogram
from synergrasp.errors import DetectionError


@dataclass
class Detections:
    """The markers found in one frame (unlabelled, N of them).

    uv: (N, 2) px sub-pixel centroids (full-frame coordinates).
    depth_m: (N,) m depth along the optical axis, NaN when no valid depth.
    xyz: (N, 3) m camera frame, NaN rows for 2-D-only detections.
    area_px: (N,) blob area in full-resolution px.
    score: (N,) in [0, 1].
    """

    uv: np.ndarray
    depth_m: np.ndarray
    xyz: np.ndarray
    area_px: np.ndarray
    score: np.ndarray

    @classmethod
    def empty(cls) -> "Detections":
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0))

    def __len__(self) -> int:
        return len(self.score)

    @property
    def has_depth(self) -> np.ndarray:
        """(N,) bool: the detection has a 3-D position."""
        return np.isfinite(self.depth_m)


DETECTION_COLUMNS = ["frame", "u", "v", "depth_m", "x", "y", "z", "area_px", "score"]


def detections_table(per_frame: list[Detections], frames: list[int] | None = None):
    """The detections file (docs/formats.md): one row per detection, columns DETECTION_COLUMNS.

    per_frame: one Detections per frame; frames: their frame indices (default 0, 1, 2, ...).
    """
    import pandas as pd

    frames = list(range(len(per_frame))) if frames is None else list(frames)
    if len(frames) != len(per_frame):
        raise DetectionError(f"{len(per_frame)} frames of detections but {len(frames)} frame indices")
    counts = [len(d) for d in per_frame]
    cat = (lambda arrays, shape: np.concatenate(arrays) if arrays else np.zeros(shape))
    uv = cat([d.uv for d in per_frame], (0, 2))
    xyz = cat([d.xyz for d in per_frame], (0, 3))
    return pd.DataFrame(
        {
            "frame": np.repeat(np.asarray(frames, dtype=np.int64), counts),
            "u": uv[:, 0].astype(float),
            "v": uv[:, 1].astype(float),
            "depth_m": cat([d.depth_m for d in per_frame], (0,)).astype(float),
            "x": xyz[:, 0].astype(float),
            "y": xyz[:, 1].astype(float),
            "z": xyz[:, 2].astype(float),
            "area_px": cat([d.area_px for d in per_frame], (0,)).astype(np.int64),
            "score": cat([d.score for d in per_frame], (0,)).astype(float),
        },
        columns=DETECTION_COLUMNS,
    )


@dataclass
class _Blobs:
    """Accepted blobs of one image (crop coordinates) and, for learning, their pixels' colours."""

    uv: np.ndarray
    depth: np.ndarray
    area: np.ndarray
    length: np.ndarray
    score: np.ndarray
    pixel_hue: np.ndarray
    pixel_sat: np.ndarray
    pixel_blob: np.ndarray

    def marker_colors(self, min_score: float) -> tuple[np.ndarray, np.ndarray]:
        """Hue and saturation (n,) of the pixels of blobs scoring at least ``min_score``."""
        good = self.score[self.pixel_blob] >= min_score if self.pixel_blob.size else np.zeros(0, bool)
        return self.pixel_hue[good], self.pixel_sat[good]

    def marker_histogram(self, min_score: float) -> np.ndarray:
        return color_histogram(*self.marker_colors(min_score))


def _empty_blobs() -> _Blobs:
    z = np.zeros(0)
    zi = np.zeros(0, np.intp)
    return _Blobs(np.zeros((0, 2)), z, np.zeros(0, np.int64), z, z, np.zeros(0, np.uint8), np.zeros(0, np.uint8), zi)


@dataclass
class _Layout:
    """Where the mosaic's windows come from: window i spans crop columns x0..x1, rows y0..y1 and
    starts at mosaic column mx0; the crop is w × h; ``inner`` as in ``MarkerDetector._find``."""

    x0: np.ndarray
    y0: np.ndarray
    x1: np.ndarray
    y1: np.ndarray
    mx0: np.ndarray
    w: int
    h: int
    inner: tuple[bool, bool, bool, bool]

    def windows(self, stats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Window index of each blob (cv2 stats rows) and whether it is cut: blobs touching an
        inner window edge are seen whole in another window, blobs touching a region-of-interest
        edge are partial (a biased centroid)."""
        left, top = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
        win = np.searchsorted(self.mx0, left, side="right") - 1
        bl = left - self.mx0[win]
        br = bl + stats[:, cv2.CC_STAT_WIDTH]
        bb = top + stats[:, cv2.CC_STAT_HEIGHT]
        x0, y0, x1, y1 = self.x0[win], self.y0[win], self.x1[win], self.y1[win]
        inner = self.inner
        cut = (((bl == 0) & ((x0 > 0) | inner[0])) | ((top == 0) & ((y0 > 0) | inner[1]))
               | ((br == x1 - x0) & ((x1 < self.w) | inner[2])) | ((bb == y1 - y0) & ((y1 < self.h) | inner[3])))
        return win, cut


@dataclass
class _BlobTable:
    """Blobs of one mosaic (k,) in crop coordinates and their pixels (n,): ``lab`` the blob of
    each pixel, its mosaic position, colour and depth."""

    u: np.ndarray
    v: np.ndarray
    z: np.ndarray
    area: np.ndarray
    length: np.ndarray
    aspect: np.ndarray
    fill: np.ndarray
    color: np.ndarray
    isolation: np.ndarray
    cut: np.ndarray
    lab: np.ndarray
    px: np.ndarray
    py: np.ndarray
    hue: np.ndarray
    sat: np.ndarray
    pixel_depth: np.ndarray

    BLOB_FIELDS = ("u", "v", "z", "area", "length", "aspect", "fill", "color", "isolation", "cut")
    PIXEL_FIELDS = ("px", "py", "hue", "sat", "pixel_depth")

    @classmethod
    def empty(cls) -> "_BlobTable":
        f = {name: np.zeros(0) for name in cls.BLOB_FIELDS + cls.PIXEL_FIELDS}
        f["cut"] = np.zeros(0, bool)
        f["hue"] = f["sat"] = np.zeros(0, np.uint8)
        f["px"] = f["py"] = np.zeros(0, np.intp)
        return cls(lab=np.zeros(0, np.intp), **f)

    def without(self, blobs: np.ndarray) -> "_BlobTable":
        """The table without the given blobs (and their pixels)."""
        keep = np.ones(len(self.z), bool)
        keep[blobs] = False
        index = np.cumsum(keep) - 1
        on = keep[self.lab]
        fields = {name: getattr(self, name)[keep] for name in self.BLOB_FIELDS}
        fields.update({name: getattr(self, name)[on] for name in self.PIXEL_FIELDS})
        return _BlobTable(lab=index[self.lab[on]], **fields)

    @classmethod
    def concat(cls, tables: list["_BlobTable"]) -> "_BlobTable":
        offsets = np.cumsum([0] + [len(t.z) for t in tables[:-1]])
        fields = {name: np.concatenate([getattr(t, name) for t in tables]) for name in cls.BLOB_FIELDS + cls.PIXEL_FIELDS}
        return cls(lab=np.concatenate([t.lab + o for t, o in zip(tables, offsets)]), **fields)
