"""Estimation: the human hand model, per-subject calibration, UKF tracking, grasp-instant extraction.

What a user imports::

    from synergrasp.estimation import process_session, HandTracker, Calibration
"""

from synergrasp.estimation.calibration import Calibration, calibrate
from synergrasp.estimation.pipeline import ProcessedSession, process_session
from synergrasp.estimation.subject import SubjectCalibration
from synergrasp.estimation.tracker import HandTracker, TrackerSettings

__all__ = ["Calibration", "HandTracker", "ProcessedSession", "SubjectCalibration", "TrackerSettings", "calibrate",
           "process_session"]
