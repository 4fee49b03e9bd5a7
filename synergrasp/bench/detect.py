"""``synergrasp bench detect``: marker detection against the truth of generated sessions.

Sessions come from the generator (distractors on; several subjects, objects and grasp types), are
read back with the session reader, and every frame is detected with a detector whose colour model
was learnt from the session's first frames. A detection is a true positive when it lies within
4 px of a visible marker's projected true position (one-to-one, Hungarian matching per frame).
The 3-D error is that of matched detections with depth, for markers 0.6–1.0 m from the camera.
The generator calls a marker visible when hand and scene (not another marker: overlapping pairs
count) leave its centre pixel or at least 40 % of its projected disc open; a smaller sliver of a hidden marker often shows and is detected, at the
centroid of its visible part. Those detections count as false positives in ``precision``;
``precision_any_marker`` counts them as true (matched to the hidden marker, one-to-one), so the
two bound the detector's real precision.
``fps`` times ``MarkerDetector.detect`` alone (whole frames, wall clock); ``cpu_fps`` the same in
process CPU time (less sensitive to other processes on a busy machine); ``roi_fps`` the wall-clock
rate with the region a tracker would pass (the previous frame's detections grown by 48 px; the
whole frame when there are none).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

MATCH_PX = 4.0
LEARN_FRAMES = 10
ROI_MARGIN_PX = 48
DEPTH_BAND_M = (0.6, 1.0)


def _truth_arrays(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(N, 21, 3) true marker positions (m, camera frame) and (N, 21) visibility from a truth file."""
    import pandas as pd

    table = pd.read_parquet(path)
    xyz = np.stack([table[[f"marker_{m:02d}_{a}" for a in "xyz"]].to_numpy(float) for m in range(21)], axis=1)
    visible = np.stack([table[f"marker_{m:02d}_visible"].to_numpy(bool) for m in range(21)], axis=1)
    return xyz, visible


def _match(det_uv: np.ndarray, true_uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one pairs (det index, truth index) closer than MATCH_PX."""
    from synergrasp.datasets.evaluation import match_within

    return match_within(det_uv, true_uv, MATCH_PX)


def _roi(dets, width: int, height: int):
    if len(dets) == 0:
        return None
    lo = dets.uv.min(axis=0) - ROI_MARGIN_PX
    hi = dets.uv.max(axis=0) + ROI_MARGIN_PX
    return (max(0, int(lo[0])), max(0, int(lo[1])), min(width, int(hi[0]) + 1), min(height, int(hi[1]) + 1))


def _specs(quick: bool):
    from synergrasp.datasets.generator import study_specs

    if quick:
        return study_specs(subjects=1, objects=["ball"], grasps=["power", "lateral"], trials=1, seed=11)
    return study_specs(subjects=3, objects=["ball", "cylinder"], grasps=["power", "tridigital", "lateral"],
                       trials=1, seed=11)


def run(quick: bool = False) -> dict:
    from synergrasp.capture.markers import MarkerDetector
    from synergrasp.capture.session import open_session
    from synergrasp.datasets.generator import generate_session

    specs = _specs(quick)
    tp = n_det = n_vis = near_hidden = 0
    err_mm, err_px = [], []
    busy = busy_roi = cpu = 0.0
    frames = with_depth = 0
    with tempfile.TemporaryDirectory(prefix="synergrasp-bench-detect-") as tmp:
        for spec in specs:
            session = generate_session(spec, tmp)
            xyz_true, visible = _truth_arrays(session.truth)
            with open_session(session.mcap) as reader:
                k = reader.intrinsics
                uv_true = k.project(xyz_true)
                detector = MarkerDetector(k)
                roi_detector = MarkerDetector(k)
                opening = [f.color for f in reader.frames(0, LEARN_FRAMES)]
                detector.learn(opening)
                roi_detector.learn(opening)
                previous = None
                for frame in reader.frames():
                    t0, c0 = time.perf_counter(), time.process_time()
                    dets = detector.detect(frame.color, frame.depth)
                    t1 = time.perf_counter()
                    cpu += time.process_time() - c0
                    roi = None if previous is None else _roi(previous, k.width, k.height)
                    previous = roi_detector.detect(frame.color, frame.depth, roi=roi)
                    busy += t1 - t0
                    busy_roi += time.perf_counter() - t1
                    frames += 1

                    i = frame.index
                    vis = np.nonzero(visible[i])[0]
                    rows, cols = _match(dets.uv, uv_true[i, vis])
                    tp += len(rows)
                    n_det += len(dets)
                    n_vis += len(vis)
                    with_depth += int(dets.has_depth.sum())
                    err_px.extend(np.linalg.norm(dets.uv[rows] - uv_true[i, vis[cols]], axis=1))
                    matched_true = xyz_true[i, vis[cols]]
                    band = dets.has_depth[rows] & (matched_true[:, 2] >= DEPTH_BAND_M[0]) & (matched_true[:, 2] <= DEPTH_BAND_M[1])
                    err_mm.extend(1000 * np.linalg.norm(dets.xyz[rows[band]] - matched_true[band], axis=1))
                    # unmatched detections of markers the truth calls hidden (their centre is
                    # covered, the rest of the disc shows): real markers, counted as false here
                    unmatched = np.setdiff1d(np.arange(len(dets)), rows)
                    hidden = np.nonzero(~visible[i])[0]
                    if len(unmatched) and len(hidden):
                        near_hidden += len(_match(dets.uv[unmatched], uv_true[i, hidden])[0])

    err_mm = np.asarray(err_mm)
    return {
        "precision": tp / n_det if n_det else 0.0,
        "recall": tp / n_vis if n_vis else 0.0,
        "median_error_mm": float(np.median(err_mm)) if err_mm.size else None,
        "p95_error_mm": float(np.percentile(err_mm, 95)) if err_mm.size else None,
        "fps": frames / busy if busy > 0 else None,
        "roi_fps": frames / busy_roi if busy_roi > 0 else None,
        "cpu_fps": frames / cpu if cpu > 0 else None,
        "median_error_px": float(np.median(err_px)) if err_px else None,
        "sessions": len(specs),
        "frames": frames,
        "visible_markers": n_vis,
        "detections": n_det,
        "with_depth_fraction": with_depth / n_det if n_det else 0.0,
        "false_positives_on_hidden_markers": near_hidden,
        "precision_any_marker": (tp + near_hidden) / n_det if n_det else 0.0,
        "depth_band_m": list(DEPTH_BAND_M),
    }
