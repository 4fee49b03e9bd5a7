"""``synergrasp datasets synth``: generate a study of synthetic sessions with known truth."""

from __future__ import annotations

from pathlib import Path

import typer

from synergrasp.cli.app import datasets_app
from synergrasp.cli.common import console, emit_json, key_value_table, progress
from synergrasp.errors import SynergraspError


def _names(text: str | None, what: str) -> list[str] | None:
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise SynergraspError(f"--{what} needs at least one name")
    if len(set(names)) != len(names):
        raise SynergraspError(f"--{what} names a {what[:-1]} twice: {text}")
    return names


@datasets_app.command("synth")
def synth(
    out: Path = typer.Option(..., "--out", help="Folder for the sessions (<name>.mcap + <name>.truth.parquet)."),
    subjects: int = typer.Option(3, "--subjects", help="Number of subjects (hand sizes 0.85–1.15)."),
    objects: str = typer.Option("ball,cylinder", "--objects", help="Comma-separated catalogue objects."),
    grasps: str | None = typer.Option(None, "--grasps", help="Comma-separated grasp types (default: all)."),
    trials: int = typer.Option(1, "--trials", help="Trials per subject, object and grasp type."),
    seed: int = typer.Option(0, "--seed", help="Study seed (the same seed gives the same sessions)."),
    workers: int = typer.Option(1, "--workers", help="Sessions generated in parallel processes."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Every subject × object × grasp type × trial as one session."""
    import time

    from synergrasp.datasets.grasptypes import GRASP_TYPES
    from synergrasp.datasets.generator import iter_generate, study_specs

    grasp_list = _names(grasps, "grasps") or list(GRASP_TYPES)
    specs = study_specs(subjects, _names(objects, "objects"), grasp_list, trials, seed)
    start = time.perf_counter()
    results = list(progress(iter_generate(specs, out, workers=workers), total=len(specs), description="generating"))
    elapsed = time.perf_counter() - start
    frames = sum(r.frames for r in results)
    summary = {
        "out": str(out),
        "sessions": len(results),
        "frames": frames,
        "seconds": round(elapsed, 2),
        "frames_per_s": round(frames / elapsed, 1) if elapsed > 0 else None,
        "names": [r.name for r in results],
    }
    if json_out:
        emit_json(summary)
    else:
        console.print(key_value_table("datasets synth", {k: v for k, v in summary.items() if k != "names"}))
