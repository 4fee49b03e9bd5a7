"""Settings of the blue-marker detector."""

from __future__ import annotations

from dataclasses import dataclass, field

from synergrasp.capture.color_model import ColorSettings
from synergrasp.checks import check_fields
from synergrasp.errors import DetectionError


@dataclass(frozen=True)
class DetectorSettings:
    """Parameters of the marker detector (lengths in m, image sizes in full-resolution px).

    marker_diameter_m: physical diameter of a marker (the paper's markers: 10–15 mm).
    depth_range_m: depths at which markers can be (valid depth outside it is ignored).
    downsample: max-pooling factor of the proposal stage (1 = full resolution throughout).
    mask_prob: colour probability threshold of a marker pixel.
    area_ratio: accepted range of observed / expected area at the blob's depth (partial
        occlusion and obliquity shrink a marker; blur spreads it).
    sliver_ratio, sliver_color: blobs smaller than ``sliver_ratio`` × the expected area (a
        disc seen edge-on, a marker mostly hidden) must be clearly marker-coloured (mean colour
        probability ≥ ``sliver_color``): a few pixels of a near-blue surface are not enough.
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
    pair_length_ratio, pair_width_ratio: a blob longer than ``pair_length_ratio`` × the marker's
        diameter at its depth and at least ``pair_width_ratio`` × it wide is two overlapping
        markers (a fingertip over its DIP, neighbouring fingers crossing), cut in two across its
        major axis: a disc, however oblique, is never longer than its diameter, and overlapping
        discs have no neck to split at. The diameter is the session's own (see ``size_samples``).
        1.4: discs overlapping by up to half a diameter; a closer pair stays one detection, as a
        disc stretched by motion blur is as long (measured on the generator's blurred markers).
    size_samples, size_min_score: once this many detections scoring at least ``size_min_score``
        have depth, the marker's diameter is the median of their length × depth / focal length
        (a disc's major axis is its diameter at any obliquity), not ``marker_diameter_m``: markers
        come in several sizes, and only the true one tells a pair from one disc.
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
    sliver_color: float = 0.8
    max_aspect: float = 8.0
    max_length_ratio: float = 2.0
    split_length_ratio: float = 1.4
    split_area_ratio: float = 1.6
    chain_length_ratio: float = 1.6
    sliver_width_ratio: float = 0.7
    max_chain: float = 3.0
    pair_length_ratio: float = 1.4
    pair_width_ratio: float = 0.6
    size_samples: int = 30
    size_min_score: float = 0.8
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
    color: ColorSettings = field(default_factory=ColorSettings)

    def __post_init__(self):
        check_fields(self, DetectionError, positive=("marker_diameter_m", "depth_range_m", "area_ratio", "max_aspect", "max_length_ratio", "split_length_ratio",
                        "split_area_ratio", "chain_length_ratio", "sliver_width_ratio", "max_chain", "surface_band_m", "occlusion_band_m",
                        "pair_length_ratio", "pair_width_ratio"),
              non_negative=("sliver_ratio", "speck_clearance", "duplicate_px"), intervals=("depth_range_m", "area_ratio"),
              fractions=("mask_prob", "sliver_color", "min_fill", "min_isolation", "strong_prob", "max_occluded", "min_score",
                         "learn_min_score", "adapt_rate", "adapt_min_score", "size_min_score"),
              at_least={"downsample": 1, "min_area_px": 1, "speck_px": 1, "max_proposal_px": 1, "margin_px": 0, "ring_px": 0, "adapt_every": 0,
                        "size_samples": 1})
