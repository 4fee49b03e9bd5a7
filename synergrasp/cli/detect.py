"""``synergrasp detect SESSION -o detections.parquet [--rrd FILE]``: the blue markers of every frame."""

from __future__ import annotations

from pathlib import Path

import typer

from synergrasp.cli.app import app
from synergrasp.cli.capture import COLOR_TOPIC, DEPTH_TOPIC, INFO_TOPIC, INTRINSICS, open_from_options
from synergrasp.cli.common import console, emit_json, key_value_table, progress

LEARN_FRAMES = 10  # opening frames (calibration posture, markers visible) the colour model is learnt from


@app.command("detect")
def detect(
    session: Path = typer.Argument(..., help="The session file (MCAP)."),
    output: Path = typer.Option(..., "-o", "--output", help="Detections Parquet to write (one row per detection)."),
    rrd: Path = typer.Option(None, "--rrd", help="Also write a rerun recording of colour, depth and detections."),
    diameter: float = typer.Option(0.012, "--diameter", help="Marker diameter in m."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object."),
    color_topic: str = COLOR_TOPIC,
    depth_topic: str = DEPTH_TOPIC,
    info_topic: str = INFO_TOPIC,
    intrinsics: str = INTRINSICS,
) -> None:
    """Detect the blue markers in every frame of a session (colour model learnt from its opening frames)."""
    import contextlib
    import time

    import numpy as np

    from synergrasp.atomic import write_parquet
    from synergrasp.capture.markers import DetectorSettings, MarkerDetector, detections_table
    from synergrasp.errors import DetectionError

    if not diameter > 0:
        raise DetectionError(f"--diameter must be a positive length in m, got {diameter}")
    with open_from_options(session, color_topic, depth_topic, info_topic, intrinsics) as reader, contextlib.ExitStack() as stack:
        if reader.frame_count == 0:
            raise DetectionError(f"{session}: no paired colour/depth frames to detect markers in")
        detector = MarkerDetector(reader.intrinsics, DetectorSettings(marker_diameter_m=diameter))
        detector.learn([f.color for f in reader.frames(0, LEARN_FRAMES)])
        rec = None
        if rrd is not None:
            from synergrasp.viz import recording
            from synergrasp.viz.session import log_camera, log_detections

            rec = stack.enter_context(recording(rrd, "synergrasp-detect"))
            log_camera(rec, reader.intrinsics)
        per_frame, indices, busy = [], [], 0.0
        for frame in progress(reader.frames(), total=reader.frame_count, description="detecting"):
            t0 = time.perf_counter()
            dets = detector.detect(frame.color, frame.depth)
            busy += time.perf_counter() - t0
            per_frame.append(dets)
            indices.append(frame.index)
            if rec is not None:
                log_detections(rec, frame, dets)
        table = detections_table(per_frame, indices)
        write_parquet(output, table)

    counts = np.array([len(d) for d in per_frame])
    summary = {
        "session": str(session),
        "output": str(output),
        "frames": len(per_frame),
        "detections": int(counts.sum()),
        "per_frame_median": float(np.median(counts)),
        "with_depth_fraction": float(np.isfinite(table["depth_m"]).mean()) if len(table) else 0.0,
        "colour_model": "learnt" if detector.model.learnt else "prior",
        "detect_fps": len(per_frame) / busy if busy > 0 else None,
        "rrd": str(rrd) if rrd is not None else None,
    }
    if json_out:
        emit_json(summary)
        return
    rows = {
        "frames": summary["frames"],
        "detections": f"{summary['detections']} (median {summary['per_frame_median']:.0f} a frame, "
                      f"{100 * summary['with_depth_fraction']:.1f} % with depth)",
        "colour model": summary["colour_model"],
        "detection speed": f"{summary['detect_fps']:.0f} frames/s" if summary["detect_fps"] else "-",
        "written": str(output) + (f", {rrd}" if rrd is not None else ""),
    }
    console.print(key_value_table(f"detect {session.name}", rows))
