"""Capture: reading and writing RGB-D sessions (MCAP), frames, the camera model, blue-marker detection.

What a user imports::

    from synergrasp.capture import open_session, SessionWriter, MarkerDetector
"""

from synergrasp.capture.camera import Intrinsics
from synergrasp.capture.markers import DetectorSettings, Detections, MarkerDetector, detections_table
from synergrasp.capture.session import Frame, SessionReader, open_session
from synergrasp.capture.writer import SessionWriter

__all__ = ["DetectorSettings", "Detections", "Frame", "Intrinsics", "MarkerDetector", "SessionReader", "SessionWriter",
           "detections_table", "open_session"]
