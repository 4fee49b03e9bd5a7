"""``synergrasp session info``: what a session file holds and whether it can be read."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from synergrasp.cli.app import session_app
from synergrasp.cli.common import console, emit_json, key_value_table

COLOR_TOPIC = typer.Option(None, "--color-topic", help="Colour image topic (default: found by schema and encoding).")
DEPTH_TOPIC = typer.Option(None, "--depth-topic", help="Depth image topic, registered to colour.")
INFO_TOPIC = typer.Option(None, "--info-topic", help="Camera info / calibration topic.")
INTRINSICS = typer.Option(None, "--intrinsics", help="fx,fy,cx,cy in px, replacing the file's camera info.")


def open_from_options(session: Path, color_topic, depth_topic, info_topic, intrinsics, log_problems: bool = True):
    """Open a session with the shared topic and intrinsics options (for every command that reads one)."""
    from synergrasp.capture.camera import Intrinsics
    from synergrasp.capture.session import open_session

    k = Intrinsics.from_string(intrinsics) if intrinsics else None
    return open_session(session, color_topic=color_topic, depth_topic=depth_topic, info_topic=info_topic,
                        intrinsics=k, log_problems=log_problems)


@session_app.command("info")
def info(
    session: Path = typer.Argument(..., help="The session file (MCAP)."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object."),
    color_topic: str = COLOR_TOPIC,
    depth_topic: str = DEPTH_TOPIC,
    info_topic: str = INFO_TOPIC,
    intrinsics: str = INTRINSICS,
    check: bool = typer.Option(False, "--check", help="Also verify the data-section and summary CRCs; exit 1 on any fault."),
) -> None:
    """Channels, encodings, paired frames, rate, duration, intrinsics, metadata and problems of a session.

    Chunk CRCs are always verified; with --check the whole file is (like ``mcap doctor``) and any
    fault, truncation included, makes the exit code 1."""
    from synergrasp.errors import SessionError

    # truncation and faults are reported under "problems"
    reader = open_from_options(session, color_topic, depth_topic, info_topic, intrinsics, log_problems=False)
    with reader:
        faults = [f.text for f in reader.faults] + ([f"truncated: {reader.truncated}"] if reader.truncated else [])
        if check:
            extra = [f.text for f in reader.verify()]
            reader.problems.extend(extra)
            faults += extra
        k = reader.intrinsics
        summary = {
            "path": str(session),
            "frames": reader.frame_count,
            "rate_hz": reader.rate_hz,
            "duration_s": reader.duration_s,
            "width": k.width,
            "height": k.height,
            "intrinsics": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "model": k.model,
                           "distortion": k.distortion.tolist()},
            "channels": reader.channels,
            "metadata": reader.metadata,
            "problems": reader.problems,
        }
    if json_out:
        emit_json(summary)
        if check and faults:
            raise SessionError(f"{session.name}: {len(faults)} faults found by the check")
        return
    rows = {
        "frames": summary["frames"],
        "rate": f"{reader.rate_hz:.2f} Hz",
        "duration": f"{reader.duration_s:.2f} s",
        "size": f"{k.width}x{k.height}",
        "intrinsics": f"fx {k.fx:.1f} fy {k.fy:.1f} cx {k.cx:.1f} cy {k.cy:.1f} px ({k.model})",
    }
    rows.update({f"metadata {key}": value for key, value in reader.metadata.items()})
    for i, problem in enumerate(reader.problems, 1):
        rows[f"problem {i}"] = problem
    console.print(key_value_table(f"session {session.name}", rows))
    table = Table(title="channels")
    for column in ("topic", "schema", "encoding", "messages", "role"):
        table.add_column(column, overflow="fold")
    for c in reader.channels:
        table.add_row(c["topic"], c["schema"], c["encoding"] or "", str(c["messages"]), c["role"] or "")
    console.print(table)
    if check and faults:
        raise SessionError(f"{session.name}: {len(faults)} faults found by the check (listed above)")
