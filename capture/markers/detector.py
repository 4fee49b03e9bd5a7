"""The blue-marker detector of one camera (the pipeline is described in :mod:`synergrasp.capture.markers`)."""

from __future__ import annotations

from collections import deque

import cv2
import numpy as np

from synergrasp.capture.color_model import ColorModel, color_histogram
from synergrasp.capture.markers._kernels import gather_nb
from synergrasp.capture.markers.blobs import (
    _classify, _components, _crowded_specks, _fill_holes, _grouped_surface_depth, _moments, _occluded_fraction,
    _ring_depth, _split_chain, _split_touching, _suppress_duplicates, _surround_mean,
)
from synergrasp.capture.markers.settings import DetectorSettings
from synergrasp.capture.markers.tables import _Blobs, _BlobTable, _empty_blobs, _Layout, Detections
from synergrasp.errors import DetectionError

_DILATE_KERNEL = np.ones((3, 3), np.uint8)
_MOSAIC_GAP = 2  # px of black between mosaic windows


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
        self.model = ColorModel(s.color)
        self._focal = 0.5 * (float(intrinsics.fx) + float(intrinsics.fy))
        self._frames_seen = 0
        self._pending: list[tuple[np.ndarray, np.ndarray]] = []
        self._sizes: deque = deque(maxlen=20 * s.size_samples)  # m, recent clear detections' diameters

    @property
    def marker_diameter_m(self) -> float:
        """The markers' diameter (m): the session's own once ``size_samples`` clear detections
        with depth measured it, ``settings.marker_diameter_m`` until then."""
        if len(self._sizes) < self.settings.size_samples:
            return self.settings.marker_diameter_m
        return float(np.median(self._sizes))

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
        return color_histogram(hsv[..., 0][keep], hsv[..., 1][keep])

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
        clear = np.isfinite(blobs.depth) & (blobs.score >= self.settings.size_min_score)
        self._sizes.extend(blobs.length[clear] * blobs.depth[clear] / self._focal)
        return Detections(uv=uv, depth_m=blobs.depth, xyz=xyz, area_px=blobs.area, score=blobs.score)

    def _adapt(self, blobs: _Blobs) -> None:
        s = self.settings
        if s.adapt_rate <= 0 or s.adapt_every <= 0 or not self.model.learnt:
            return
        # the colours are collected and counted once per adaptation, not per frame
        self._pending.append(blobs.marker_colors(s.adapt_min_score))
        self._frames_seen += 1
        if self._frames_seen % s.adapt_every == 0:
            hue, sat = zip(*self._pending)
            self.model.adapt(color_histogram(np.concatenate(hue), np.concatenate(sat)), s.adapt_rate)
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
            pixels.append(gather_nb(labels, pmap, mhsv, no_depth if mdepth is None else mdepth, mdepth is not None, k))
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
        isolation = np.clip(1.0 - surround / np.maximum(mom.color, 1e-6), 0.0, 1.0)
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
            d_blob = self._expected_diameter(np.where(np.isfinite(z), z, np.inf))
        # overlapping markers: one blob longer than any disc, without a neck; measured on its clearly
        # marker-coloured pixels, as motion blur stretches a disc by a half-coloured fringe
        d_own = d_blob * (self.marker_diameter_m / s.marker_diameter_m)
        strong = prob >= s.strong_prob
        core = _moments(lab[strong], k, px[strong], py[strong], prob[strong], sat[strong])
        pairs = np.nonzero(~cut & (core.length > s.pair_length_ratio * d_own) & (mom.length <= s.max_length_ratio * d_own)
                           & (core.length / core.aspect >= s.pair_width_ratio * d_own))[0]
        if len(pairs):
            lab, parent = _split_chain(lab, k, px, py, pairs, np.full(len(pairs), 2))
            k = len(parent)
            mom = _moments(lab, k, px, py, prob, sat)
            z = self._surface_depth(lab, k, dvals)
            isolation, cut, win = isolation[parent], cut[parent], win[parent]
        return _BlobTable(
            u=mom.cx - layout.mx0[win] + layout.x0[win], v=mom.cy + layout.y0[win], z=z, area=mom.area,
            length=mom.length, aspect=mom.aspect, fill=mom.fill, color=mom.color, isolation=isolation, cut=cut,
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
        score = np.clip(t.color * size_score * shape_score * t.isolation, 0.0, 1.0)
        speck = (t.area >= s.speck_px) & (t.area < s.min_area_px) & (t.color >= s.sliver_color)
        ok = (
            ~t.cut
            & (((t.area >= max(s.min_area_px, 1)) & (t.area >= a_lo)) | speck)
            & ((t.area >= s.sliver_ratio * a_lo / s.area_ratio[0]) | (t.color >= s.sliver_color))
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
            length=t.length[keep],
            score=score[keep],
            pixel_hue=t.hue[on],
            pixel_sat=t.sat[on],
            pixel_blob=index[t.lab[on]],
        )
