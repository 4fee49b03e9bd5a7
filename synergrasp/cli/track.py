"""``synergrasp track SESSION -o trajectory.parquet [--rrd FILE] [--calibration FILE] [--save-calibration FILE]
[--prior-db DB]``: the hand's wrist pose and 17 joints per frame."""

from __future__ import annotations

from pathlib import Path

import typer

from synergrasp.cli.app import app
from synergrasp.cli.capture import COLOR_TOPIC, DEPTH_TOPIC, INFO_TOPIC, INTRINSICS
from synergrasp.cli.common import console, emit_json, key_value_table


@app.command("track")
def track(
    session: Path = typer.Argument(..., help="The session file (MCAP)."),
    output: Path = typer.Option(..., "-o", "--output", help="Trajectory Parquet to write (one row per frame)."),
    rrd: Path = typer.Option(None, "--rrd", help="Also write a rerun recording: colour, detections, tracked skeleton."),
    process: str = typer.Option("constant_velocity", "--process", help="Process model: constant_velocity or random_walk."),
    calibration: Path = typer.Option(None, "--calibration", help="Reuse this subject's calibration (synergrasp.calibration/1 JSON)."),
    save_calibration: Path = typer.Option(None, "--save-calibration", help="Write the subject's calibration (JSON) for later sessions."),
    prior_db: Path = typer.Option(None, "--prior-db", help="Hidden fingers follow the synergy prior of this grasp database's postures."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object."),
    color_topic: str = COLOR_TOPIC,
    depth_topic: str = DEPTH_TOPIC,
    info_topic: str = INFO_TOPIC,
    intrinsics: str = INTRINSICS,
) -> None:
    """Calibrate the subject's hand from the opening posture, track it with the UKF, find the grasp."""
    import time

    import numpy as np

    from synergrasp.atomic import write_parquet
    from synergrasp.capture.camera import Intrinsics
    from synergrasp.errors import TrackingError
    from synergrasp.estimation.handmodel import JOINT_NAMES
    from synergrasp.estimation.pipeline import process_session
    from synergrasp.estimation.subject import SubjectCalibration
    from synergrasp.estimation.tracker import TrackerSettings

    prior = _database_prior(prior_db) if prior_db is not None else None
    settings = TrackerSettings(process=process)   # refuses an unknown process model; the shipped prior unless --prior-db
    if not session.is_file():
        raise TrackingError(f"{session}: no such session file")
    given = Intrinsics.from_string(intrinsics) if intrinsics else None
    subject = SubjectCalibration.load(calibration) if calibration is not None else None
    t0 = time.perf_counter()
    result = process_session(session, settings, color_topic=color_topic,
                             depth_topic=depth_topic, info_topic=info_topic, intrinsics=given,
                             keep_detections=rrd is not None, calibration=subject, prior=prior)
    elapsed = time.perf_counter() - t0
    write_parquet(output, result.trajectory)
    if save_calibration is not None:
        result.subject.save(save_calibration)
    if rrd is not None:
        _write_recording(rrd, session, result, color_topic, depth_topic, info_topic, given)

    status = result.trajectory["status"].to_numpy()
    after = status != "calibrating"
    grasp = result.grasp
    summary = {
        "session": str(session),
        "output": str(output),
        "frames": result.frames,
        "calibration_frames": int((status == "calibrating").sum()),
        "tracked_fraction": float((status[after] == "tracking").mean()) if after.any() else 0.0,
        "lost_frames": int((status == "lost").sum()),
        "hand_length_m": result.calibration.geometry.hand_length,
        "fps": result.frames / elapsed if elapsed > 0 else None,
        "grasp": None if grasp is None else {
            "frame_start": grasp.frame_start, "frame_end": grasp.frame_end,
            "joints": dict(zip(JOINT_NAMES, np.asarray(grasp.joints).tolist())),
            "wrist_camera": np.asarray(grasp.wrist_camera).tolist(), "wrist_task": np.asarray(grasp.wrist_task).tolist(),
            "stability_rad_s": grasp.stability,
        },
        "task_frame": result.task_frame.tolist(),
        "problems": result.problems,
        "rrd": str(rrd) if rrd is not None else None,
        "calibration": str(calibration) if calibration is not None else None,
        "saved_calibration": str(save_calibration) if save_calibration is not None else None,
        "synergy_prior": None if prior is None else prior.source,
    }
    if json_out:
        emit_json(summary)
        return
    rows = {
        "frames": f"{summary['frames']} ({summary['calibration_frames']} calibrating)",
        "tracked": f"{100 * summary['tracked_fraction']:.1f} % of the frames after calibration ({summary['lost_frames']} lost)",
        "hand length": f"{1000 * summary['hand_length_m']:.0f} mm",
        "speed": f"{summary['fps']:.0f} frames/s (decode + detect + track)",
        "grasp": "none found" if grasp is None else (
            f"frames {grasp.frame_start}–{grasp.frame_end}, stability {np.degrees(grasp.stability):.1f} deg/s, "
            f"wrist in task frame {np.round(1000 * grasp.wrist_task[:3]).astype(int).tolist()} mm"),
        "written": ", ".join(str(f) for f in (output, rrd, save_calibration) if f is not None),
    }
    for problem in result.problems:
        rows.setdefault("problems", problem)
    console.print(key_value_table(f"track {session.name}", rows))


def _write_recording(path: Path, session: Path, result, color_topic, depth_topic, info_topic, given) -> None:
    from synergrasp.capture.session import open_session
    from synergrasp.viz import recording
    from synergrasp.viz.session import log_tracked_session

    with open_session(session, color_topic=color_topic, depth_topic=depth_topic, info_topic=info_topic,
                      intrinsics=given) as reader, recording(path, "synergrasp-track") as rec:
        log_tracked_session(rec, reader, result)


#: fewest grasps a database prior is built from (its 4 synergies and the rest's variance need more)
MIN_PRIOR_GRASPS = 6


def _database_prior(db: Path):
    """The synergy prior of the human postures of a grasp database's grasps."""
    from synergrasp.database.pca import select_postures
    from synergrasp.database.store import GraspDatabase
    from synergrasp.errors import DatabaseError
    from synergrasp.estimation.synergy_prior import SynergyPrior

    with GraspDatabase(db, create=False, read_only_ok=True) as store:
        postures, _ = select_postures(store.grasps(), "human")
    if len(postures) < MIN_PRIOR_GRASPS:
        raise DatabaseError(f"{db}: {len(postures)} grasps, a synergy prior needs at least {MIN_PRIOR_GRASPS}")
    return SynergyPrior.from_postures(postures, source=f"database {db} ({len(postures)} grasps)")
