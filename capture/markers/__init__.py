"""Blue-marker detection in RGB-D frames: colour-histogram thresholding + connected components.

Per frame (or per region of interest the tracker passes):

1. Classification and proposals: the colour image is converted to HSV, gated by the colour
   model's box and looked up in its hue–saturation table
   (:mod:`synergrasp.capture.color_model`) at full resolution; the mask is max-pooled (2× by
   default, so a marker seen edge-on, a line one pixel wide, survives) and
   ``cv2.connectedComponentsWithStats`` gives proposals (only a blue wall is dropped at once: a
   marker in front of a blue object merges with it).
2. Refinement at full resolution: a small window around each proposal is copied into one mosaic
   image, which is cleaned (enclosed holes, e.g. specular highlights, are filled) and labelled
   again, so markers merged at the coarse scale separate. Blobs too big for a marker at their
   depth that span depth gaps (a hand in front of a blue object, a finger in front of another)
   are split into their depth layers; blobs made of touching discs (fingers together) are split
   at the necks of their distance transform; blobs without a neck but longer than any one disc
   (markers overlapping by up to half a diameter) are cut in two across their major axis, the
   diameter being the session's own, measured from its clear detections; thin streaks longer than any one disc (partly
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

from synergrasp.capture.markers.detector import MarkerDetector
from synergrasp.capture.markers.settings import DetectorSettings
from synergrasp.capture.markers.tables import DETECTION_COLUMNS, Detections, detections_table

__all__ = ["DETECTION_COLUMNS", "Detections", "DetectorSettings", "MarkerDetector", "detections_table"]
