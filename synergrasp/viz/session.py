"""Rerun logging of a session: the camera, colour and depth, detections (``detect``) and the tracked skeleton (``track``).

Entities sit under ``prefix``: ``camera`` (pinhole, RDF), ``camera/color`` (JPEG), ``camera/depth``
(16-bit mm, every ``DEPTH_EVERY`` frames: a 4 s session stays near 12 MB instead of 150), ``camera/detections`` and ``camera/skeleton`` (2-D), ``detections``, ``hand/skeleton``,
``hand/markers`` (3-D, camera frame) and ``hand/status``; timelines ``frame`` and ``time``. The
skeleton is coloured by the tracker's status (blue calibrating, green tracking, red lost).
"""

from __future__ import annotations

import numpy as np

from synergrasp.estimation.handmodel import JOINT_NAMES, SKELETON_EDGES, WRIST_NAMES, markers_in_camera
from synergrasp.viz.recording import depth_image

STATUS_COLORS = {"calibrating": [80, 160, 255], "tracking": [40, 220, 90], "lost": [255, 60, 60]}
#: Depth is logged every this many frames (6 Hz at 30 fps); colour, detections and skeleton every frame.
DEPTH_EVERY = 5


def log_camera(rec, intrinsics, entity: str = "camera") -> None:
    """The camera as a rerun pinhole (optical frame: x right, y down, z forward), static."""
    import rerun as rr

    rec.log(entity, rr.Pinhole(image_from_camera=intrinsics.matrix(), width=intrinsics.width,
                               height=intrinsics.height, camera_xyz=rr.ViewCoordinates.RDF), static=True)


def log_detections(rec, frame, dets) -> None:
    """One frame of ``detect``: colour (JPEG), depth (mm), the detections in the image and in 3-D."""
    import rerun as rr

    rec.set_time("frame", sequence=int(frame.index))
    rec.set_time("time", duration=float(frame.t))
    rec.log("camera/color", rr.Image(frame.color).compress(jpeg_quality=85))
    rec.log("camera/depth", depth_image(frame.depth))
    rec.log("camera/detections", rr.Points2D(dets.uv, radii=2.0, colors=[255, 220, 0]))
    ok = dets.has_depth
    rec.log("detections", rr.Points3D(dets.xyz[ok], radii=0.004, colors=[255, 220, 0]))


def log_tracked_session(rec, reader, result, prefix: str = "", max_frames: int | None = None) -> None:
    """Log a session read by ``reader`` (a SessionReader) and its ``result`` (a ProcessedSession
    made with ``keep_detections=True``) into the rerun stream ``rec``."""
    import rerun as rr

    base = prefix.strip("/")
    path = (lambda name: f"{base}/{name}" if base else name)  # noqa: E731
    traj = result.trajectory
    markers = markers_in_camera(traj[WRIST_NAMES + JOINT_NAMES].to_numpy(), result.calibration.geometry)
    edges = np.asarray(SKELETON_EDGES)
    k = reader.intrinsics
    log_camera(rec, k, path("camera"))
    stop = result.frames if max_frames is None else min(result.frames, max_frames)
    for row, frame in enumerate(reader.frames(0, stop)):
        rec.set_time("frame", sequence=int(frame.index))
        rec.set_time("time", duration=float(frame.t))
        status = traj["status"].iat[row]
        color = STATUS_COLORS[status]
        uv_det, xyz_det = result.detections[row]
        m = markers[row]
        uv = k.project(m)
        rec.log(path("camera/color"), rr.Image(frame.color).compress(jpeg_quality=85))
        if row % DEPTH_EVERY == 0:
            rec.log(path("camera/depth"), depth_image(frame.depth))
        rec.log(path("camera/detections"), rr.Points2D(uv_det, radii=2.0, colors=[255, 220, 0]))
        rec.log(path("camera/skeleton"), rr.LineStrips2D(uv[edges], radii=1.0, colors=color))
        ok = np.isfinite(xyz_det).all(axis=1)
        rec.log(path("detections"), rr.Points3D(xyz_det[ok], radii=0.003, colors=[255, 220, 0]))
        rec.log(path("hand/skeleton"), rr.LineStrips3D(m[edges], radii=0.0015, colors=color))
        rec.log(path("hand/markers"), rr.Points3D(m, radii=0.003, colors=color))
        rec.log(path("hand/status"), rr.TextLog(status))
