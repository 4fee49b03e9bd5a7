"""``synergrasp generate``: the grasp set (objects × synergy sets × seeds) into the database."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from synergrasp.cli.app import app
from synergrasp.cli.common import console, emit_json, err_console, key_value_table, progress_bar
from synergrasp.cli.database import RAY_HELP
from synergrasp.errors import SynergraspError


@app.command("generate")
def generate_command(
    objects: str = typer.Option(..., "--objects", help="Comma-separated catalogue names (ball, cylinder, ...), mesh "
                                "files (.stl/.obj/.ply/.off, metres) and folders of meshes."),
    synergies: str | None = typer.Option(None, "--synergies", help="Comma-separated synergies JSON files and database "
                                         "synergy-set ids (default: the package's set, as synthesize uses)."),
    seeds: int = typer.Option(10, "--seeds", min=1, help="Seeds 0 … N−1 of every object and synergy set."),
    db: Path = typer.Option(..., "--db", help="The grasp database (SQLite file; created when missing)."),
    no_execute: bool = typer.Option(False, "--no-execute", help="Plans only, not executed on the simulated robot."),
    iterations: int = typer.Option(1000, "--iterations", min=1, help="Annealing iterations per plan."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="Compute again the rows that failed before."),
    workers: int = typer.Option(1, "--workers", "-j", min=1, help="Local worker processes (with --ray local: its CPUs)."),
    ray: str | None = typer.Option(None, "--ray", help=RAY_HELP),
    connect_timeout: float = typer.Option(10.0, "--connect-timeout", help="Seconds to reach a Ray cluster."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Plans for every object × synergy set × seed, executed (unless --no-execute) and stored: finished rows
    are skipped, so a run that was stopped finishes the rest when started again."""
    from synergrasp.executors import ExecutorSettings
    from synergrasp.generate import PRELOAD, GenerateReport, GenerateSettings, iter_generate, resolve_objects, resolve_synergies
    from synergrasp.raycluster import RaySettings

    specs = resolve_objects(objects.split(","))
    sets = resolve_synergies(synergies.split(",") if synergies else None, db)
    compute = ExecutorSettings(
        workers=workers, preload=PRELOAD,
        ray=None if ray is None else RaySettings(ray, num_cpus=workers if workers > 1 else None, connect_timeout_s=connect_timeout))
    settings = GenerateSettings(seeds=seeds, iterations=iterations, execute=not no_execute, retry_failed=retry_failed,
                                compute=compute)
    total = len(specs) * len(sets) * seeds
    start = time.perf_counter()
    outcomes = []
    started: dict = {}
    with progress_bar("generate", total, shown=not json_out) as advance:
        for outcome in iter_generate(specs, sets, db, settings, on_start=lambda pool: started.update(s=pool.start_s)):
            outcomes.append(outcome)
            advance(f"{outcome.object} seed {outcome.seed}: {outcome.status}")
    summary = GenerateReport(outcomes, time.perf_counter() - start, started.get("s", 0.0)).summary()
    summary.update(db=str(db), objects=len(specs), synergy_sets=len(sets), seeds=seeds,
                   executor="ray " + ray if ray else f"{workers} local worker{'s' * (workers > 1)}")
    if json_out:
        emit_json(summary)
    else:
        for o in outcomes:
            if o.status in ("failed", "busy"):
                console.print(f"[{'red' if o.status == 'failed' else 'yellow'}]{o.status:8s}[/] {o.object} × {o.synergies} "
                              f"seed {o.seed}: {o.message}")
        rows = {k: (f"{v:.1f}" if isinstance(v, float) else v) for k, v in summary.items() if k != "plans" and v is not None}
        console.print(key_value_table(f"generate → {db}", rows))
    if summary["failed"] and not summary["done"] and not summary["skipped"]:
        raise SynergraspError(f"all {summary['failed']} plans failed (their reasons are in the plans table of {db})")
    if summary["failed"]:
        err_console.print(f"warning: {summary['failed']} of {total} plans failed; their reasons are in the plans table "
                          f"(synergrasp db export --db {db} --plans -o plans.csv); --retry-failed computes them again",
                          style="yellow")
