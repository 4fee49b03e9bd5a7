"""Blue-marker detection in RGB-D frames: colour-histogram thresholding + connected components.

Per frame (or per region of interest the tracker passes):

1. Classification and proposals: the colour image is converted to HSV, gated by the colour
   model's box and looked up in its hue–saturation table
   (:mod:`synergrasp.capture.colour_model`) at full resolution; the mask is max-pooled (2× by
   default, so a marker seen edge-on, a line one pixel wide, survives) and
   ``cv2.connectedComponentsWithStats`` gives proposals (only a blue wall is dropped at once: a
   marker in front of a blue object merges with it).
2. Refinement at full resolution: a small window around each proposal is copied into one mosaic
   image, which is cleaned (enclosed holes, e.g. specular highlights, are filled) and labelled
   again, so markers merged at the coarse scale separate. Blobs too big for a marker at their
   depth that span depth gaps (a hand in front of a blue object, a finger in front of another)
   are split into their depth layers; blobs made of touching discs (fingers together) are split
   at the necks of their distance transform; thin streaks longer than any one disc (partly
   hidden markers end to end along a finger's edge) are cut into their discs. Every blob gets a
   sub-pixel centroid (weighted by colour probability × saturation, so mixed edge pixels count
   partly), its area, its second moments (length, aspect, fill) and its depth: a robust middle
   (interquartile mean) of the valid depths of its pixels on the nearest surface, or of a ring
   around it when it has none, or NaN (2-D only, never dropped for that).
3. Filters by what a marker of diameter d looks like at depth z: f·d/z px long and up to
   π/4·(f·d/z)² px in area, with slack for partial occlusion, oblique views (a disc seen edge-on
   is a thin ellipse as long as the disc) and motion blur; a compact shape; an island of colour,
   not a speckle of a large near-blue region; not seen through a gap in a nearer surface. Each
   detection gets a score in [0, 1] from its colour, length, shape and isolation.

The colour model is learnt from the session's opening frames (:meth:`MarkerDetector.learn`) and
follows slow lighting changes from confident detections (``adapt_rate``). Detections are unlabelled:
assigning marker identities is the tracker's job.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numba
import numpy as np

from synergrasp.capture.colour_model import SAT_STEP, ColourModel, ColourSettings, colour_histogram
from synergrasp.errors import DetectionError

_DILATE_KERNEL = np.ones((3, 3), np.uint8)
_MOSAIC_GAP = 2  # px of black between mosaic windows


@dataclass
class DetectorSettings:
    """Parameters of the marker detector (lengths in m, image sizes in full-resolution px).

    marker_diameter_m: physical diameter of a marker (the seed's paper markers: 10–15 mm).
    depth_range_m: depths at which markers can be (valid depth outside it is ignored).
    downsample: max-pooling factor of the proposal stage (1 = full resolution throughout).
    mask_prob: colour probability threshold of a marker pixel.
    area_ratio: accepted range of observed / expected area at the blob's depth (partial
        occlusion and obliquity shrink a marker; blur spreads it).
    sliver_ratio, sliver_colour: blobs smaller than ``sliver_ratio`` × the expected area (a
        disc seen edge-on, a marker mostly hidden) must be clearly marker-coloured (mean colour
        probability ≥ ``sliver_colour``): a few pixels of a near-blue surface are not enough.
    max_aspect: largest accepted ratio of the blob's principal axes (a disc seen at 80° from its
        normal is a 1:6 ellipse; motion blur elongates too).
    max_length_ratio: largest accepted major-axis length / expected diameter (an oblique disc is
        never longer than its diameter; blur adds a little): long thin blue things are not markers.
    split_length_ratio, split_area_ratio: blobs longer than this × the expected diameter or
        larger than this × the expected area are split into their discs when they are several
        (markers touching).
    chain_length_ratio, sliver_width_ratio, max_chain: blobs longer than ``chain_length_ratio``
        (and at most ``max_chain``) × the expected diameter and narrower than
        ``sliver_width_ratio`` × it are cut into round(length / diameter) equal pieces along their
        major axis: a disc seen obliquely is never longer than its diameter, and a blurred disc is
        as wide as the disc, so such a streak is several partly hidden markers end to end.
    min_fill: smallest accepted area / area of the moment-equivalent ellipse (rings, L shapes and
        fragments score low; a filled disc or ellipse scores 1).
    min_area_px: smaller blobs are noise.
    speck_px, speck_clearance: blobs of ``speck_px`` px up to ``min_area_px`` (a marker almost
        wholly hidden, its centre still showing) are kept, whatever their depth, only when
        clearly marker-coloured and no other detection lies within
        ``speck_clearance`` × the expected diameter: a speck beside a marker is a fragment of
        it, cut off by an occluding edge, not a marker of its own.
    min_isolation, strong_prob: smallest accepted 1 − (mean colour probability of the pixels
        around the blob, those of probability ≥ ``strong_prob`` left out) / (mean inside): a
        marker is a blue island, not a speckle of a large region whose colour hovers at the
        threshold; a neighbouring marker (clearly blue) does not count against it.
    max_proposal_px: coarse blobs larger than this (px) are not examined at all.
    margin_px: window margin around a proposal for the full-resolution stage.
    ring_px: width of the ring around a blob searched for depth when the blob has none.
    surface_band_m: depths further than this behind the nearest surface of a blob belong to
        what is behind the hand (silhouette edges) and are left out of its depth.
    occlusion_band_m, max_occluded: a blob with more than ``max_occluded`` of the depth around
        it more than ``occlusion_band_m`` in front of it is a piece of something behind the hand
        seen through a gap (a marker sits on the hand, not behind it).
    duplicate_px: detections closer than this are one.
    min_score: detections scoring less are dropped (speckle; a clear marker scores ≈ 0.9).
    learn_min_score: blobs used to learn the colour model must score at least this.
    adapt_rate, adapt_every, adapt_min_score: the colours of detections scoring at least
        ``adapt_min_score`` are blended into the model with weight ``adapt_rate`` every
        ``adapt_every`` frames (0 disables); only once the model has been learnt.
    """

    marker_diameter_m: float = 0.012
    depth_range_m: tuple[float, float] = (0.25, 2.0)
    downsample: int = 2
    mask_prob: float = 0.4
    area_ratio: tuple[float, float] = (0.04, 3.5)
    sliver_ratio: float = 0.15
    sliver_colour: float = 0.8
    max_aspect: float = 8.0
    max_length_ratio: float = 2.0
    split_length_ratio: float = 1.4
    split_area_ratio: float = 1.6
    chain_length_ratio: float = 1.6
    sliver_width_ratio: float = 0.7
    max_chain: float = 3.0
    min_fill: float = 0.55
    min_area_px: int = 3
    speck_px: int = 2
    speck_clearance: float = 1.0
    min_isolation: float = 0.85
    strong_prob: float = 0.7
    max_proposal_px: int = 20000
    margin_px: int = 5
    ring_px: int = 4
    surface_band_m: float = 0.02
    occlusion_band_m: float = 0.03
    max_occluded: float = 0.5
    duplicate_px: float = 1.5
    min_score: float = 0.2
    learn_min_score: float = 0.5
    adapt_rate: float = 0.02
    adapt_every: int = 10
    adapt_min_score: float = 0.7
    colour: ColourSettings = field(default_factory=ColourSettings)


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
    """The detections file (DESIGN.md): one row per detection, columns DETECTION_COLUMNS.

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
    score: np.ndarray
    pixel_hue: np.ndarray
    pixel_sat: np.ndarray
    pixel_blob: np.ndarray

    def marker_colours(self, min_score: float) -> tuple[np.ndarray, np.ndarray]:
        """Hue and saturation (n,) of the pixels of blobs scoring at least ``min_score``."""
        good = self.score[self.pixel_blob] >= min_score if self.pixel_blob.size else np.zeros(0, bool)
        return self.pixel_hue[good], self.pixel_sat[good]

    def marker_histogram(self, min_score: float) -> np.ndarray:
        return colour_histogram(*self.marker_colours(min_score))


def _empty_blobs() -> _Blobs:
    z = np.zeros(0)
    zi = np.zeros(0, np.intp)
    return _Blobs(np.zeros((0, 2)), z, np.zeros(0, np.int64), z, np.zeros(0, np.uint8), np.zeros(0, np.uint8), zi)


class MarkerDetector:
    """Finds blue markers in colour + registered depth frames of one camera."""

    def __init__(self, intrinsics, settings: DetectorSettings | None = None):
        self.intrinsics = intrinsics
        self.settings = settings or DetectorSettings()
        s = self.settings
        if s.marker_diameter_m <= 0 or not 0 < s.depth_range_m[0] < s.depth_range_m[1]:
            raise DetectionError(
                f"marker diameter must be > 0 and the depth range increasing and positive, got "
                f"{s.marker_diameter_m} m and {s.depth_range_m}"
            )
        if s.downsample < 1:
            raise DetectionError(f"downsample must be ≥ 1, got {s.downsample}")
        self.model = ColourModel(s.colour)
        self._focal = 0.5 * (float(intrinsics.fx) + float(intrinsics.fy))
        self._frames_seen = 0
        self._pending: list[tuple[np.ndarray, np.ndarray]] = []

    # ----------------------------------------------------------------------------------- learning
    def learn(self, colors: list[np.ndarray]) -> None:
        """Learn the colour model from the session's opening frames (RGB uint8, markers visible).

        Blobs accepted under the current model (the blue prior at first) give the marker colours,
        pixels far from anything bluish give the background's; two rounds, so the second sees
        with the session's own model. Frames where nothing is found leave the model unchanged.
        """
        if len(colors) == 0:
            raise DetectionError("learn() needs at least one colour frame")
        checked = [self._check(c, None)[0] for c in colors]
        for _ in range(2):
            fg = np.zeros_like(self.model.prob)
            bg = np.zeros_like(self.model.prob)
            for color in checked:
                blobs = self._find(color, None)
                fg += blobs.marker_histogram(self.settings.learn_min_score)
                bg += self._background_histogram(color)
            if fg.sum() == 0:
                return
            self.model.fit(fg, bg)

    def _background_histogram(self, color: np.ndarray) -> np.ndarray:
        """Colours (reduced resolution) of pixels neither dark nor near anything the gate passes."""
        hsv = cv2.cvtColor(self._downsampled(color), cv2.COLOR_RGB2HSV)
        near_blue = cv2.dilate(cv2.inRange(hsv, self.model.gate_low, self.model.gate_high), np.ones((7, 7), np.uint8))
        keep = (near_blue == 0) & (hsv[..., 2] >= self.model.settings.min_value)
        return colour_histogram(hsv[..., 0][keep], hsv[..., 1][keep])

    # ---------------------------------------------------------------------------------- detection
    def detect(self, color: np.ndarray, depth: np.ndarray | None,
               roi: tuple[int, int, int, int] | None = None) -> Detections:
        """Markers in one frame.

        color: (H, W, 3) uint8 RGB; depth: (H, W) float m registered to colour, NaN (or ≤ 0)
        invalid, or None (2-D only); roi: (u0, v0, u1, v1) px, the region to search (clipped to
        the image), the whole frame when None.
        """
        color, depth = self._check(color, depth)
        h, w = color.shape[:2]
        u0, v0, u1, v1 = self._roi(roi, w, h)
        blobs = self._find(color[v0:v1, u0:u1], None if depth is None else depth[v0:v1, u0:u1],
                           inner=(u0 > 0, v0 > 0, u1 < w, v1 < h))
        uv = blobs.uv + np.array([u0, v0], dtype=float)
        xyz = np.asarray(self.intrinsics.backproject(uv, blobs.depth), dtype=float).reshape(-1, 3)
        self._adapt(blobs)
        return Detections(uv=uv, depth_m=blobs.depth, xyz=xyz, area_px=blobs.area, score=blobs.score)

    def _adapt(self, blobs: _Blobs) -> None:
        s = self.settings
        if s.adapt_rate <= 0 or s.adapt_every <= 0 or not self.model.learnt:
            return
        # the colours are collected and counted once per adaptation, not per frame
        self._pending.append(blobs.marker_colours(s.adapt_min_score))
        self._frames_seen += 1
        if self._frames_seen % s.adapt_every == 0:
            hue, sat = zip(*self._pending)
            self.model.adapt(colour_histogram(np.concatenate(hue), np.concatenate(sat)), s.adapt_rate)
            self._pending = []

    def _check(self, color, depth) -> tuple[np.ndarray, np.ndarray | None]:
        if not isinstance(color, np.ndarray) or color.ndim != 3 or color.shape[2] != 3:
            shape = getattr(color, "shape", None)
            raise DetectionError(f"colour image must be an (H, W, 3) RGB array, got shape {shape}")
        if color.dtype != np.uint8:
            raise DetectionError(f"colour image must be uint8 RGB, got dtype {color.dtype}")
        h, w = color.shape[:2]
        if h == 0 or w == 0:
            raise DetectionError("colour image is empty")
        intr = self.intrinsics
        if int(intr.width) > 0 and int(intr.height) > 0 and (w, h) != (int(intr.width), int(intr.height)):
            raise DetectionError(f"colour image is {w}×{h} but the camera intrinsics are {intr.width}×{intr.height}")
        color = np.ascontiguousarray(color)
        if depth is None:
            return color, None
        if not isinstance(depth, np.ndarray) or depth.ndim != 2:
            raise DetectionError(f"depth image must be an (H, W) array, got shape {getattr(depth, 'shape', None)}")
        if depth.shape != (h, w):
            raise DetectionError(f"depth image is {depth.shape[1]}×{depth.shape[0]} but colour is {w}×{h}")
        if depth.dtype not in (np.float32, np.float64):
            raise DetectionError(
                f"depth image must be float metres (NaN invalid), got dtype {depth.dtype}; "
                "convert 16UC1 millimetres with depth / 1000 and 0 -> NaN"
            )
        return color, depth

    def _roi(self, roi, w: int, h: int) -> tuple[int, int, int, int]:
        if roi is None:
            return 0, 0, w, h
        try:
            u0, v0, u1, v1 = (int(np.floor(float(roi[0]))), int(np.floor(float(roi[1]))),
                              int(np.ceil(float(roi[2]))), int(np.ceil(float(roi[3]))))
        except (TypeError, ValueError, IndexError):
            raise DetectionError(f"roi must be (u0, v0, u1, v1) px, got {roi!r}") from None
        ds = self.settings.downsample
        # Align to the coarse grid so a region sees exactly the proposals the whole frame sees.
        u0, v0 = max(0, u0 - u0 % ds), max(0, v0 - v0 % ds)
        u1, v1 = min(w, u1), min(h, v1)
        if u1 <= u0 or v1 <= v0:
            raise DetectionError(f"roi {tuple(roi)} does not overlap the {w}×{h} image")
        return u0, v0, u1, v1

    def _downsampled(self, color: np.ndarray) -> np.ndarray:
        ds = self.settings.downsample
        if ds == 1:
            return color
        h, w = color.shape[0] // ds, color.shape[1] // ds
        return cv2.resize(color[: h * ds, : w * ds], (w, h), interpolation=cv2.INTER_AREA)

    def _expected_diameter(self, z: np.ndarray) -> np.ndarray:
        """(N,) px diameter of a marker at depth z (m)."""
        return self._focal * self.settings.marker_diameter_m / z

    def _surface_depth(self, lab: np.ndarray, k: int, dvals: np.ndarray | None) -> np.ndarray:
        """(k,) depth of each blob's nearest surface from its pixels' depths (NaN when none)."""
        if dvals is None:
            return np.full(k, np.nan)
        return _grouped_surface_depth(lab, dvals, k, self.settings.depth_range_m, self.settings.surface_band_m)

    def _find(self, color: np.ndarray, depth: np.ndarray | None,
              inner: tuple[bool, bool, bool, bool] = (False, False, False, False)) -> _Blobs:
        """Accepted blobs in one image (crop coordinates). ``inner`` says which sides (left, top,
        right, bottom) of the crop cut through the frame: blobs touching them are partial."""
        s = self.settings
        model = self.model
        ds = s.downsample
        h, w = color.shape[:2]
        # 1. classification at full resolution, proposals from it at reduced resolution
        hsv = cv2.cvtColor(color, cv2.COLOR_RGB2HSV)
        classified = _classify(hsv, model, s.mask_prob)
        if classified is None:
            return _empty_blobs()
        fine_full, pmap_full, (bx, by, bw, bh) = classified
        # Labelling only the box around the blue pixels (a small part of the frame) saves most
        # of its cost. The mask is max-pooled, not the image averaged: a marker seen edge-on is a
        # line one pixel wide, which averaging with its surround would wash out.
        bx0, by0 = max(bx - ds, 0) // ds * ds, max(by - ds, 0) // ds * ds
        box = fine_full[by0 : by + bh + ds, bx0 : bx + bw + ds]
        pooled = cv2.dilate(box, np.ones((ds, ds), np.uint8), anchor=(0, 0))[::ds, ::ds] if ds > 1 else box
        # dilating joins fragments of one marker and widens each window a little
        stats = _components(cv2.dilate(pooled, _DILATE_KERNEL), 8)[2][1:]
        stats[:, 0] += bx0 // ds
        stats[:, 1] += by0 // ds
        # Blue objects much larger than a marker still go on: a marker in front of one merges
        # with it and only depth can take them apart. A blue wall does not.
        stats = stats[stats[:, cv2.CC_STAT_AREA] * ds * ds <= s.max_proposal_px]
        if len(stats) == 0:
            return _empty_blobs()

        # 2. full-resolution windows packed side by side into one mosaic
        m = s.margin_px
        x0 = np.maximum(stats[:, 0] * ds - m, 0)
        y0 = np.maximum(stats[:, 1] * ds - m, 0)
        x1 = np.minimum((stats[:, 0] + stats[:, 2]) * ds + m, w)
        y1 = np.minimum((stats[:, 1] + stats[:, 3]) * ds + m, h)
        widths = x1 - x0
        mx0 = np.concatenate([[0], np.cumsum(widths + _MOSAIC_GAP)[:-1]])
        shape = (int((y1 - y0).max()), int(mx0[-1] + widths[-1]))
        mhsv = np.zeros(shape + (3,), np.uint8)
        mmask, pmap = np.zeros(shape, np.uint8), np.zeros(shape, np.uint8)
        mdepth = None if depth is None else np.full(shape, np.nan, np.float32)
        for i in range(len(stats)):
            dst = (slice(0, y1[i] - y0[i]), slice(mx0[i], mx0[i] + widths[i]))
            src = (slice(y0[i], y1[i]), slice(x0[i], x1[i]))
            mhsv[dst] = hsv[src]
            mmask[dst] = fine_full[src]
            pmap[dst] = pmap_full[src]
            if mdepth is not None:
                mdepth[dst] = depth[src]
        fine = _fill_holes(mmask)
        layout = _Layout(x0, y0, x1, y1, mx0, w, h, inner)
        table = self._blob_table([(fine, pmap)], mhsv, mdepth, layout)
        if mdepth is not None:
            layer = self._depth_layers(table)
            if layer is not None:
                # a marker in front of a blue object merges with it: measure each depth layer of
                # such blobs again as blobs of their own
                split = np.unique(table.lab[layer >= 0])
                layers = []
                for j in range(int(layer.max()) + 1):
                    on = layer == j
                    mask, others = np.zeros_like(fine), np.zeros_like(fine)
                    mask[table.py[on], table.px[on]] = 1
                    off = (layer >= 0) & ~on
                    others[table.py[off], table.px[off]] = 1
                    layers.append((mask, pmap * (1 - others)))
                table = _BlobTable.concat([table.without(split), self._blob_table(layers, mhsv, mdepth, layout)])
        return self._accept(table, depth)

    def _blob_table(self, layers: list[tuple[np.ndarray, np.ndarray]], mhsv: np.ndarray,
                    mdepth: np.ndarray | None, layout: "_Layout") -> "_BlobTable":
        """Measure every blob of mosaic masks (crop coordinates), splitting touching markers.

        layers: (mask, probability map) pairs; blobs never join across layers, and each blob's
        isolation is judged against its own layer's probabilities.
        """
        s = self.settings
        pixels, stats, surrounds = [], [], []
        k = 0
        no_depth = np.full((1, 1), np.nan, np.float32)
        for mask, pmap in layers:
            nb, labels, bstats = _components(mask, 8)
            if nb < 2:
                continue
            pixels.append(_gather(labels, pmap, mhsv, no_depth if mdepth is None else mdepth, mdepth is not None, k))
            stats.append(bstats[1:])
            surrounds.append((pmap, bstats[1:], k))
            k += nb - 1
        if k == 0:
            return _BlobTable.empty()
        px, py, lab, hue, sat, prob, dvals = (np.concatenate(c) for c in zip(*pixels))
        if mdepth is None:
            dvals = None
        bstats = np.concatenate(stats)
        mom = _moments(lab, k, px, py, prob, sat)
        # isolation: a marker is a blue island; speckle of a large near-threshold region is not
        weak = prob < s.strong_prob
        own_sum = np.bincount(lab, prob * weak, k) * 255.0
        own_count = np.bincount(lab, weak.astype(float), k)
        surround = np.concatenate([
            _surround_mean(pmap, st, own_sum[o : o + len(st)], own_count[o : o + len(st)], s.strong_prob)
            for pmap, st, o in surrounds]) / 255.0
        isolation = np.clip(1.0 - surround / np.maximum(mom.colour, 1e-6), 0.0, 1.0)
        win, cut = layout.windows(bstats)
        z = self._surface_depth(lab, k, dvals)

        # markers touching (fingers together) form one blob: split it into its discs
        d_blob = self._expected_diameter(np.where(np.isfinite(z), z, np.inf))
        touching = np.nonzero(~cut & (mom.area < 3.0 * s.area_ratio[1] * np.pi / 4 * d_blob**2) & (
            (mom.length > s.split_length_ratio * d_blob) | (mom.area > s.split_area_ratio * np.pi / 4 * d_blob**2)))[0]
        if len(touching):
            lab, parent = _split_touching(lab, k, px, py, touching)
            if len(parent) > k:
                k = len(parent)
                mom = _moments(lab, k, px, py, prob, sat)
                z = self._surface_depth(lab, k, dvals)
                isolation, cut, win = isolation[parent], cut[parent], win[parent]
                d_blob = self._expected_diameter(np.where(np.isfinite(z), z, np.inf))
        # partly hidden markers along a finger's edge join end to end into one thin streak with no
        # neck: a disc seen obliquely is never longer than its diameter, so cut it into its discs
        pieces = np.rint(mom.length / np.maximum(d_blob, 1e-9))
        chained = np.nonzero(~cut & (mom.length > s.chain_length_ratio * d_blob)
                             & (mom.length <= s.max_chain * d_blob)
                             & (mom.length / mom.aspect < s.sliver_width_ratio * d_blob))[0]
        if len(chained):
            lab, parent = _split_chain(lab, k, px, py, chained, np.maximum(pieces[chained], 2).astype(int))
            k = len(parent)
            mom = _moments(lab, k, px, py, prob, sat)
            z = self._surface_depth(lab, k, dvals)
            isolation, cut, win = isolation[parent], cut[parent], win[parent]
        return _BlobTable(
            u=mom.cx - layout.mx0[win] + layout.x0[win], v=mom.cy + layout.y0[win], z=z, area=mom.area,
            length=mom.length, aspect=mom.aspect, fill=mom.fill, colour=mom.colour, isolation=isolation, cut=cut,
            lab=lab, px=px, py=py, hue=hue, sat=sat,
            pixel_depth=np.full(len(px), np.nan) if dvals is None else dvals,
        )

    def _too_big(self, t: "_BlobTable") -> np.ndarray:
        """(k,) blobs larger or longer than any marker at their depth."""
        s = self.settings
        d_exp = self._expected_diameter(t.z)
        return (t.area > s.area_ratio[1] * np.pi / 4 * d_exp**2) | (t.length > s.max_length_ratio * d_exp)

    def _depth_layers(self, t: "_BlobTable") -> np.ndarray | None:
        """Depth layer (int over t's pixels) of the pixels of too-big blobs that span depth gaps
        of more than ``surface_band_m`` (a hand in front of a blue object, a finger in front of
        the palm): 0 for the nearest surface, 1 behind the first gap, ...; pixels without depth go
        to the last layer; −1 for the pixels of every other blob. None when no blob has a gap.

        A gap, not a spread: a blue box seen at a slant covers many depths without one. A layer
        in front of a gap must be able to be a marker, not a few stray depths.
        """
        s = self.settings
        big = np.nonzero(np.isfinite(t.z) & self._too_big(t))[0]
        if len(big) == 0:
            return None
        layer = np.full(len(t.lab), -1, np.intp)
        order = np.argsort(t.lab, kind="stable")
        starts = np.concatenate([[0], np.cumsum(np.bincount(t.lab, minlength=len(t.z)))])
        lo, hi = s.depth_range_m
        for i in big:
            idx = order[starts[i] : starts[i + 1]]
            d = t.pixel_depth[idx]
            vals = np.sort(d[np.isfinite(d) & (d >= lo) & (d <= hi)])
            gaps = np.nonzero(np.diff(vals) > s.surface_band_m)[0]
            min_px = max(s.min_area_px, s.sliver_ratio * np.pi / 4 * float(self._expected_diameter(vals[0])) ** 2)
            keep, last = [], -1
            for g in gaps:
                if g - last >= min_px:
                    keep.append(g)
                    last = g
            if keep:
                # pixels without depth go behind: along a silhouette they would bridge markers
                cuts = vals[keep]
                layer[idx] = np.where(np.isfinite(d), np.searchsorted(cuts, d, side="left"), len(cuts))
        return layer if (layer >= 0).any() else None

    def _accept(self, t: "_BlobTable", depth: np.ndarray | None) -> _Blobs:
        """Depth for blobs without their own, plausibility at the blob's depth, score, duplicates."""
        s = self.settings
        k = len(t.z)
        if k == 0:
            return _empty_blobs()
        z = t.z.copy()
        if depth is not None:
            # blobs without depth of their own: the surface in a ring around them, else NaN
            for i in np.nonzero(np.isnan(z) & ~t.cut & (t.area >= min(s.min_area_px, s.speck_px)))[0]:
                z[i] = _ring_depth(depth, t.u[i], t.v[i], np.sqrt(t.area[i] / np.pi), s)
        known = np.isfinite(z)
        # a piece of a blue object seen through a gap in the hand has the hand in front of it
        behind = np.zeros(k) if depth is None else _occluded_fraction(
            depth, t.u, t.v, 0.5 * t.length + 2.0, t.z, s.occlusion_band_m, s.depth_range_m)
        d_exp = self._expected_diameter(np.where(known, z, 1.0))
        d_near, d_far = (float(self._expected_diameter(np.array(r))) for r in s.depth_range_m)
        # at the blob's depth, or at any plausible depth when it has none
        a_lo = s.area_ratio[0] * np.pi / 4 * np.where(known, d_exp, d_far) ** 2
        a_hi = s.area_ratio[1] * np.pi / 4 * np.where(known, d_exp, d_near) ** 2
        # an oblique disc keeps its length (the diameter) while its width shrinks: size by length
        size_score = np.where(known, np.exp(-0.5 * (np.log(t.length / d_exp) / np.log(2.0)) ** 2), 0.75)
        small_blob = t.area < 12  # moments of a few pixels say little about shape
        shape_score = np.minimum(np.where(small_blob, np.maximum(t.fill, 0.8), t.fill), 1.0)
        score = np.clip(t.colour * size_score * shape_score * t.isolation, 0.0, 1.0)
        speck = (t.area >= s.speck_px) & (t.area < s.min_area_px) & (t.colour >= s.sliver_colour)
        ok = (
            ~t.cut
            & (((t.area >= max(s.min_area_px, 1)) & (t.area >= a_lo)) | speck)
            & ((t.area >= s.sliver_ratio * a_lo / s.area_ratio[0]) | (t.colour >= s.sliver_colour))
            & (t.area <= a_hi)
            & (small_blob | ((t.aspect <= s.max_aspect) & (t.fill >= s.min_fill)))
            & (t.length <= s.max_length_ratio * np.where(known, d_exp, d_near))
            & (t.isolation >= s.min_isolation)
            & (behind <= s.max_occluded)
            & ((score >= s.min_score) | speck)  # a speck's size score is low by definition
        )
        keep = np.nonzero(ok)[0]
        keep = keep[_suppress_duplicates(np.stack([t.u[keep], t.v[keep]], axis=1), score[keep], s.duplicate_px)]
        keep = keep[~_crowded_specks(t.u[keep], t.v[keep], speck[keep], s.speck_clearance * np.where(known, d_exp, d_near)[keep])]
        index = np.full(k, -1, np.intp)
        index[keep] = np.arange(len(keep))
        on = index[t.lab] >= 0
        return _Blobs(
            uv=np.stack([t.u[keep], t.v[keep]], axis=1),
            depth=z[keep],
            area=t.area[keep].astype(np.int64),
            score=score[keep],
            pixel_hue=t.hue[on],
            pixel_sat=t.sat[on],
            pixel_blob=index[t.lab[on]],
        )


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
    colour: np.ndarray
    isolation: np.ndarray
    cut: np.ndarray
    lab: np.ndarray
    px: np.ndarray
    py: np.ndarray
    hue: np.ndarray
    sat: np.ndarray
    pixel_depth: np.ndarray

    BLOB_FIELDS = ("u", "v", "z", "area", "length", "aspect", "fill", "colour", "isolation", "cut")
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
    colour: np.ndarray


def _moments(lab: np.ndarray, k: int, px: np.ndarray, py: np.ndarray, prob: np.ndarray, sat: np.ndarray) -> _Moments:
    """Blob measurements from pixels: lab (n,) blob index 0..k-1 of each pixel, px, py (n,) their
    coordinates, prob (n,) colour probability, sat (n,) saturation (uint8).

    The centroid is weighted by probability × saturation, so mixed pixels at a marker's edge
    count in proportion to how blue they are; the shape uses binary moments (+1/12 px² per pixel
    for its own extent).
    """
    m = _moment_kernel(lab, k, px, py, prob, sat)
    return _Moments(area=m[0], cx=m[1], cy=m[2], length=m[3], aspect=m[4], fill=m[5], colour=m[6])


@numba.njit(cache=True, nogil=True)
def _moment_kernel(lab, k, px, py, prob, sat):
    """(7, k): area, cx, cy, length, aspect, fill, colour of :func:`_moments`, in one pass over the
    pixels and one over the blobs."""
    acc = np.zeros((10, k))
    for i in range(len(lab)):
        j = lab[i]
        x, y, p = float(px[i]), float(py[i]), prob[i]
        w = p * (sat[i] / 255.0)
        acc[0, j] += 1.0
        acc[1, j] += w
        acc[2, j] += w * x
        acc[3, j] += w * y
        acc[4, j] += x
        acc[5, j] += y
        acc[6, j] += x * x
        acc[7, j] += y * y
        acc[8, j] += x * y
        acc[9, j] += p
    out = np.empty((7, k))
    for j in range(k):
        area = acc[0, j]
        n = max(area, 1.0)
        sw = acc[1, j] if acc[1, j] > 0 else 1e-12
        mx, my = acc[4, j] / n, acc[5, j] / n
        cxx = acc[6, j] / n - mx * mx + 1.0 / 12.0
        cyy = acc[7, j] / n - my * my + 1.0 / 12.0
        cxy = acc[8, j] / n - mx * my
        half_tr = 0.5 * (cxx + cyy)
        disc = np.sqrt(max(half_tr * half_tr - (cxx * cyy - cxy * cxy), 0.0))
        lam1, lam2 = half_tr + disc, max(half_tr - disc, 1e-6)
        out[0, j] = area
        out[1, j] = acc[2, j] / sw
        out[2, j] = acc[3, j] / sw
        out[3, j] = 4.0 * np.sqrt(lam1)
        out[4, j] = np.sqrt(lam1 / lam2)
        out[5, j] = area / (4.0 * np.pi * np.sqrt(lam1 * lam2))
        out[6, j] = acc[9, j] / n
    return out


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


def _classify(hsv: np.ndarray, model: ColourModel, threshold: float
              ) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int, int]] | None:
    """uint8 mask (1 = marker colour), uint8 probability map (0–255) and the mask's bounding box
    (x, y, w, h) of an HSV image, or None when no pixel passes the threshold. Only pixels inside
    the model's gate box are looked up; one compiled pass, since the vectorised gate, lookup and
    box cost twice as much."""
    mask = np.zeros(hsv.shape[:2], np.uint8)
    pmap = np.zeros(hsv.shape[:2], np.uint8)
    x0, y0, x1, y1 = _classify_kernel(hsv, model.lut, model.gate_low, model.gate_high,
                                      int(np.ceil(threshold * 255)), mask, pmap)
    if x1 < 0:
        return None
    return mask, pmap, (x0, y0, x1 - x0 + 1, y1 - y0 + 1)


@numba.njit(cache=True, nogil=True)
def _classify_kernel(hsv, lut, lo, hi, level, mask, pmap):
    h, w = hsv.shape[0], hsv.shape[1]
    x0, y0, x1, y1 = w, h, -1, -1
    for y in range(h):
        for x in range(w):
            hue, sat, val = hsv[y, x, 0], hsv[y, x, 1], hsv[y, x, 2]
            if lo[0] <= hue <= hi[0] and lo[1] <= sat <= hi[1] and lo[2] <= val <= hi[2]:
                p = lut[hue, sat // SAT_STEP]
                pmap[y, x] = p
                if p >= level:
                    mask[y, x] = 1
                    x0, x1, y0, y1 = min(x0, x), max(x1, x), min(y0, y), y
    return x0, y0, x1, y1


def _surround_mean(pmap: np.ndarray, stats: np.ndarray, own_sum: np.ndarray, own_count: np.ndarray,
                   strong: float) -> np.ndarray:
    """(k,) mean colour probability (0–255) around each blob: over its bounding box grown by 2 px,
    its own pixels and every clearly marker-coloured pixel (probability ≥ ``strong``: a
    neighbouring marker is no speckle) left out.

    stats: (k, 5) cv2 component stats; own_sum, own_count: (k,) sum of the blob's own weak
    probabilities (0–255) and their number.
    """
    total, n = _weak_box_sums(pmap, np.ascontiguousarray(stats[:, :4], dtype=np.int64), strong * 255.0)
    n -= own_count
    return np.where(n > 0, (total - own_sum) / np.maximum(n, 1), 0.0)


@numba.njit(cache=True, nogil=True)
def _gather(labels, pmap, hsv, depth, has_depth, offset):
    """The pixels of labelled blobs in row-major order: x, y (int32), blob index (label − 1 +
    offset), hue, saturation (uint8), colour probability (0–1) and depth (float32, NaN without)."""
    h, w = labels.shape
    n = 0
    for y in range(h):
        for x in range(w):
            if labels[y, x] > 0:
                n += 1
    px, py = np.empty(n, np.int32), np.empty(n, np.int32)
    lab = np.empty(n, np.intp)
    hue, sat = np.empty(n, np.uint8), np.empty(n, np.uint8)
    prob, d = np.empty(n), np.empty(n, np.float32)
    i = 0
    for y in range(h):
        for x in range(w):
            label = labels[y, x]
            if label > 0:
                px[i], py[i], lab[i] = x, y, label - 1 + offset
                hue[i], sat[i] = hsv[y, x, 0], hsv[y, x, 1]
                prob[i] = pmap[y, x] / 255.0
                d[i] = depth[y, x] if has_depth else np.nan
                i += 1
    return px, py, lab, hue, sat, prob, d


@numba.njit(cache=True, nogil=True)
def _weak_box_sums(pmap, boxes, strong):
    """Per box (x, y, w, h) grown by 2 px: the sum and the number of probabilities below ``strong``
    (direct sums over the small boxes, cheaper than two integral images of the whole mosaic)."""
    h, w = pmap.shape
    k = boxes.shape[0]
    total, count = np.zeros(k), np.zeros(k)
    for i in range(k):
        for y in range(max(boxes[i, 1] - 2, 0), min(boxes[i, 1] + boxes[i, 3] + 2, h)):
            for x in range(max(boxes[i, 0] - 2, 0), min(boxes[i, 0] + boxes[i, 2] + 2, w)):
                p = pmap[y, x]
                if p < strong:
                    total[i] += p
                    count[i] += 1.0
    return total, count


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
    return _surface_depth_kernel(np.ascontiguousarray(group, dtype=np.intp), np.ascontiguousarray(values, dtype=np.float64),
                                 k, float(valid_range[0]), float(valid_range[1]), float(band))


@numba.njit(cache=True, nogil=True)
def _surface_depth_kernel(group, values, k, lo, hi, band):
    out = np.full(k, np.nan)
    counts = np.zeros(k + 1, np.intp)
    for i in range(len(values)):
        v = values[i]
        if lo <= v <= hi:  # False for NaN
            counts[group[i] + 1] += 1
    start = np.cumsum(counts)
    fill = start[:-1].copy()
    vals = np.empty(start[-1])
    for i in range(len(values)):
        v = values[i]
        if lo <= v <= hi:
            vals[fill[group[i]]] = v
            fill[group[i]] += 1
    for j in range(k):
        a, b = start[j], start[j + 1]
        if b == a:
            continue
        g = np.sort(vals[a:b])
        near = g[int((b - a - 1) * 0.1)] + band
        end = np.searchsorted(g, near, side="right")
        q = end // 4
        out[j] = g[q:end - q].mean()
    return out


_RING_DIRECTIONS = np.stack([np.cos(np.arange(16) * np.pi / 8), np.sin(np.arange(16) * np.pi / 8)], axis=1)


def _occluded_fraction(depth: np.ndarray, u: np.ndarray, v: np.ndarray, radius: np.ndarray, z: np.ndarray,
                       band: float, valid_range: tuple[float, float]) -> np.ndarray:
    """(k,) fraction of the valid ones of 16 depth samples on a circle of ``radius`` px around
    each blob that lie more than ``band`` m in front of the blob's depth z (0 where z is NaN or
    no sample is valid)."""
    return _occluded_kernel(depth, u, v, radius, z, band, valid_range[0], valid_range[1], _RING_DIRECTIONS)


@numba.njit(cache=True, nogil=True)
def _occluded_kernel(depth, u, v, radius, z, band, lo, hi, directions):
    h, w = depth.shape
    out = np.zeros(len(u))
    for i in range(len(u)):
        if not np.isfinite(z[i]):
            continue
        valid = front = 0
        for k in range(directions.shape[0]):
            su = min(max(np.rint(u[i] + radius[i] * directions[k, 0]), 0), w - 1)
            sv = min(max(np.rint(v[i] + radius[i] * directions[k, 1]), 0), h - 1)
            d = depth[int(sv), int(su)]
            if lo <= d <= hi:
                valid += 1
                if d < z[i] - band:
                    front += 1
        out[i] = front / max(valid, 1)
    return out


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
    return _suppress_kernel(np.ascontiguousarray(uv, dtype=np.float64), np.ascontiguousarray(score, dtype=np.float64),
                            float(radius))


@numba.njit(cache=True, nogil=True)
def _suppress_kernel(uv, score, radius):
    order = np.argsort(-score, kind="mergesort")  # best first, ties in input order
    n = len(order)
    keep = np.ones(n, np.bool_)
    r2 = radius * radius
    for a in range(n):
        i = order[a]
        if not keep[i]:
            continue
        for b in range(a + 1, n):
            j = order[b]
            if keep[j] and (uv[i, 0] - uv[j, 0]) ** 2 + (uv[i, 1] - uv[j, 1]) ** 2 < r2:
                keep[j] = False
    return np.flatnonzero(keep)
