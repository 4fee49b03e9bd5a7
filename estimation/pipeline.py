"""One session end to end: decode → detect → track → extract the grasp.

A single pass over the file. The first frame is detected over the whole image, the next ones
inside a box around its detections (the hand holds the calibration posture) while a
:class:`~synergrasp.estimation.calibration.MotionWatch` waits for the hand to move; then the
subject is calibrated from those frames, the tracker runs over them (their rows keep the status
``calibrating``), and every later frame is detected only inside the region around the markers the
tracker predicts (the whole frame again while it is ``lost``). The trajectory has one row per
paired frame with the columns of docs/formats.md.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from synergrasp.errors import TrackingError
from synergrasp.estimation.calibration import Calibration, MotionWatch, calibrate
from synergrasp.estimation.grasp import GraspInstant, extract_grasp
from synergrasp.estimation.handmodel import JOINT_NAMES, WRIST_NAMES
from synergrasp.estimation.subject import SubjectCalibration
from synergrasp.estimation.synergy_prior import SynergyPrior
from synergrasp.estimation.tracker import STATUS, TRACKING, HandTracker, TrackerSettings, pixel_box
from synergrasp.rotations import matrix_to_rpy

__all__ = ["CalibratedProcessor", "GraspInstant", "ProcessedSession", "TRAJECTORY_COLUMNS", "process_session", "_trajectory_frame"]

TRAJECTORY_COLUMNS: list[str] = ["frame", "t"] + WRIST_NAMES + JOINT_NAMES + ["markers_detected", "residual_m", "status"]


@dataclass
class ProcessedSession:
    """A processed session (contracts.md); ``calibration``, ``detections`` (per frame (uv, xyz) as
    the tracker got them, partly hidden markers 2-D only; with ``keep_detections``),
    ``timings`` (s spent decoding, detecting, calibrating + tracking) and ``problems`` follow the
    contract's fields."""

    metadata: dict
    frames: int
    trajectory: pd.DataFrame
    grasp: GraspInstant | None
    task_frame: np.ndarray
    calibration: Calibration | None = None
    detections: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    subject: SubjectCalibration | None = None  # what ``track --save-calibration`` writes


def _trajectory_frame(tracker: HandTracker, frames: np.ndarray, t: np.ndarray) -> pd.DataFrame:
    """The trajectory table (docs/formats.md) from a tracker's arrays (first ``len(frames)`` rows)."""
    n = len(frames)
    rpy = matrix_to_rpy(tracker.rotation[:n]) if n else np.zeros((0, 3))
    data = {"frame": np.asarray(frames, dtype=np.int64), "t": np.asarray(t, dtype=float)}
    for k, name in enumerate(WRIST_NAMES[:3]):
        data[name] = tracker.position[:n, k]
    for k, name in enumerate(WRIST_NAMES[3:]):
        data[name] = rpy[:, k]
    for k, name in enumerate(JOINT_NAMES):
        data[name] = tracker.joints[:n, k]
    data["markers_detected"] = tracker.detected[:n].astype(np.int64)
    data["residual_m"] = tracker.residual[:n]
    data["status"] = np.asarray(STATUS, dtype=object)[tracker.status[:n]]
    return pd.DataFrame(data, columns=TRAJECTORY_COLUMNS)


def _table_points(depth: np.ndarray, intrinsics, stride: int = 6) -> np.ndarray:
    """Back-projected depth pixels on a coarse grid (M, 3) m, for the table plane."""
    v, u = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride]
    z = depth[v, u].astype(float)
    ok = np.isfinite(z) & (z > 0)
    return np.asarray(intrinsics.backproject(np.stack([u[ok], v[ok]], axis=-1).astype(float), z[ok])).reshape(-1, 3)


def _measurement(det, detector, ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the tracker gets of one frame's detections: 3-D positions (N, 3) m (NaN: 2-D only),
    each blob's area over a whole marker's at its depth (N,) (NaN without depth: a blob well above
    1 may be two markers merged, :mod:`~synergrasp.estimation.shared_blobs`), and the centroid
    uncertainty (N,) px of partly hidden markers, blobs much smaller than a whole
    marker at their depth (below ``ratio`` of its area, the marker's diameter being the session's
    own, :attr:`MarkerDetector.marker_diameter_m`): the centroid of the visible part of a disc of
    radius r with a fraction φ showing lies up to about r·(1 − φ) from its centre (0 for whole
    markers). A partly hidden marker keeps its depth: the tracker takes it loosely
    (``TrackerSettings.partial_depth_sigma_m``), as the edge of an occluder may lie in it."""
    xyz = det.xyz
    sigma = np.zeros(len(xyz))
    z = det.depth_m
    diameter = 0.5 * (detector.intrinsics.fx + detector.intrinsics.fy) * detector.marker_diameter_m / z
    with np.errstate(invalid="ignore", divide="ignore"):
        shown = det.area_px / (np.pi / 4 * diameter**2)
    if not len(xyz) or ratio <= 0:
        return xyz, shown, sigma
    partial = np.isfinite(z) & (shown < ratio)
    sigma[partial] = 0.5 * diameter[partial] * (1.0 - shown[partial])
    return xyz, shown, sigma


def _calibrate(path, clouds: list[np.ndarray], table_points, settings: TrackerSettings, end: int,
               subject: SubjectCalibration | None) -> Calibration:
    """:func:`calibrate` (with the subject's geometry when given), with the session named in its errors."""
    try:
        calibration = calibrate(clouds, table_points, settings.calibration, frame_end=end,
                                geometry=None if subject is None else subject.geometry)
        if subject is not None:  # what the subject's own calibration assumed still holds
            calibration.fallbacks[:0] = [replace(f, what=f"{f.what} (in {subject.source or 'the reused calibration'})")
                                         for f in subject.fallbacks]
        return calibration
    except TrackingError as exc:
        raise TrackingError(f"{Path(path).name}: {exc}") from None


def process_session(path, settings: TrackerSettings | None = None, *, color_topic: str | None = None,
                    depth_topic: str | None = None, info_topic: str | None = None, intrinsics=None,
                    learn_frames: int = 5, keep_detections: bool = False,
                    calibration: SubjectCalibration | None = None,
                    prior: SynergyPrior | None = None) -> ProcessedSession:
    """Decode, detect, track and extract the grasp of one session file (see the module docstring).
    ``calibration``: the subject's hand from an earlier session, instead of fitting it to this one's
    opening posture. ``prior``: the synergy prior the tracker uses when ``settings.synergy_prior``
    is on (None: the shipped generic one). The trajectory's ``attrs["synergrasp.calibration"]`` (kept in its Parquet) is
    the subject calibration used, fallbacks and their consequences included.

    Raises SessionError for an unreadable file, TrackingError when no hand can be calibrated.
    """
    from threadpoolctl import threadpool_limits

    s = settings or TrackerSettings()
    # The filter's matrices are small (≤ 100): a multi-threaded BLAS only waits for its threads,
    # badly so when other processes share the cores (measured: a 46 × 46 Cholesky 12 µs with one
    # thread, 55 µs with two on a loaded two-core machine).
    with threadpool_limits(limits=1, user_api="blas"):
        return _process(path, s, color_topic, depth_topic, info_topic, intrinsics, learn_frames, keep_detections,
                        calibration, prior)


def _process(path, s: TrackerSettings, color_topic, depth_topic, info_topic, intrinsics, learn_frames: int,
             keep_detections: bool, subject: SubjectCalibration | None,
             prior: SynergyPrior | None) -> ProcessedSession:
    from synergrasp.capture.markers import MarkerDetector
    from synergrasp.capture.session import open_session

    timings = {"decode_s": 0.0, "detect_s": 0.0, "track_s": 0.0}
    with open_session(Path(path), color_topic=color_topic, depth_topic=depth_topic, info_topic=info_topic,
                      intrinsics=intrinsics) as reader:
        intr = reader.intrinsics
        n = reader.frame_count
        detector = MarkerDetector(intr, s.detector)
        watch = MotionWatch(s.calibration)
        index = np.zeros(n, dtype=np.int64)
        times = np.zeros(n)
        kept: list[tuple[np.ndarray, np.ndarray]] = []
        pending: list[tuple[np.ndarray, np.ndarray]] = []
        table_points = None
        calibration_roi = None  # after the first frame: around its detections (the hand holds still)
        tracker: HandTracker | None = None
        calibration: Calibration | None = None
        count = 0
        clock = time.perf_counter()
        it = reader.frames()
        opening = []
        for frame in it:
            opening.append(frame)
            if len(opening) >= learn_frames:
                break
        timings["decode_s"] += time.perf_counter() - clock
        clock = time.perf_counter()
        detector.learn([f.color for f in opening])
        timings["detect_s"] += time.perf_counter() - clock

        def frames():
            yield from opening
            yield from it

        def start_tracking(end: int) -> tuple[Calibration, HandTracker]:
            """Calibrate the hand on the first ``end`` pending frames, then track all of them."""
            calibration = _calibrate(path, [p[1] for p in pending[:end]], table_points, s, end, subject)
            tracker = HandTracker(calibration, intr, 1.0 / reader.rate_hz, n, s, prior=prior)
            for uv, xyz, _, sigma in pending:
                tracker.step(uv, xyz, sigma)
            if keep_detections:
                kept.extend(p[:2] for p in pending)
            return calibration, tracker

        clock = time.perf_counter()
        for frame in frames():
            now = time.perf_counter()
            timings["decode_s"] += now - clock
            index[count], times[count] = frame.index, frame.t
            if tracker is None:
                det = detector.detect(frame.color, frame.depth, calibration_roi)
                if table_points is None:
                    table_points = _table_points(frame.depth, intr)
                    calibration_roi = pixel_box(det.uv, s.calibration_roi_margin_px, intr.width, intr.height)
                clock = time.perf_counter()
                timings["detect_s"] += clock - now
                pending.append((det.uv, *_measurement(det, detector, s.partial_area_ratio)))
                if watch.push(det.xyz):
                    calibration, tracker = start_tracking(watch.end)
                    pending = []
                    timings["track_s"] += time.perf_counter() - clock
            else:
                tracker.predict()
                roi = tracker.roi(frame.color.shape[1], frame.color.shape[0])
                t1 = time.perf_counter()
                det = detector.detect(frame.color, frame.depth, roi)
                t2 = time.perf_counter()
                xyz, area, sigma = _measurement(det, detector, s.partial_area_ratio)
                tracker.update(det.uv, xyz, sigma, frame.depth, detector.marker_diameter_m, area)
                if keep_detections:
                    kept.append((det.uv, xyz))
                clock = time.perf_counter()
                timings["detect_s"] += t2 - t1
                timings["track_s"] += (t1 - now) + (clock - t2)
            count += 1
            clock = time.perf_counter()
        if tracker is None:  # the hand never moved: the whole session is its calibration
            if count < s.calibration.min_frames:
                raise TrackingError(f"{Path(path).name}: {count} frames are too few to calibrate the hand")
            calibration, tracker = start_tracking(count)
        metadata = dict(reader.metadata)
        problems = list(reader.problems) + list(calibration.problems)
    traj = _trajectory_frame(tracker, index[:count], times[:count])
    used = SubjectCalibration(calibration.geometry, tuple(calibration.fallbacks), Path(path).name)
    traj.attrs["synergrasp.calibration"] = used.to_dict()
    usable = tracker.status[:count] == TRACKING
    grasp = extract_grasp(times[:count], tracker.joints[:count], tracker.position[:count], tracker.rotation[:count],
                          usable, calibration.task_frame, s.grasp, frames=index[:count])
    if grasp is None:
        problems.append("no stable final hold: no grasp extracted")
    return ProcessedSession(metadata=metadata, frames=count, trajectory=traj, grasp=grasp,
                            task_frame=calibration.task_frame, calibration=calibration, detections=kept,
                            timings=timings, problems=problems, subject=used)


@dataclass(frozen=True)
class CalibratedProcessor:
    """:func:`process_session` with one subject's calibration, as an ingest processor (picklable)."""

    calibration: SubjectCalibration

    def __call__(self, path) -> ProcessedSession:
        return process_session(path, calibration=self.calibration)
