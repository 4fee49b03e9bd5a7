"""``synergrasp view FILE.rrd``: open a recording in the rerun viewer where one can run."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import typer

from synergrasp.cli.app import app
from synergrasp.cli.common import console
from synergrasp.errors import SynergraspError


@app.command("view")
def view(path: Path = typer.Argument(..., help="A .rrd recording written by --rrd.")) -> None:
    """Open a recording in the rerun viewer (needs a display); otherwise say how to open it."""
    from synergrasp.viz import entity_paths

    entities = entity_paths(path)
    has_display = sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if not has_display:
        console.print(f"{path}: {len(entities)} entities ({', '.join(sorted(entities)[:6])}{', …' if len(entities) > 6 else ''})")
        raise SynergraspError(
            "no display here to open the viewer: copy the file to a desktop and run `rerun "
            f"{path.name}`, or serve it with `python -m rerun --web-viewer {path}`"
        )
    viewer = [shutil.which("rerun")] if shutil.which("rerun") else [sys.executable, "-m", "rerun"]
    subprocess.Popen([*viewer, str(path)])
    console.print(f"opened {path} in the rerun viewer")
