"""``synergrasp experiments paper``: the paper's synthesis cases and robot validation, each claim checked."""

from __future__ import annotations

from pathlib import Path

import typer

from synergrasp.cli.app import experiments_app
from synergrasp.cli.common import console, emit_json, progress


@experiments_app.command("paper")
def paper(
    out: Path = typer.Option(..., "--out", help="Folder for report.md, results.json and plots/."),
    quick: bool = typer.Option(False, "--quick", help="The reduced setting: 3 seeds, 2 short robot trials per object."),
    seed: int = typer.Option(0, "--seed", help="Base seed; the runs use seed, seed+1, ..."),
    seeds: int | None = typer.Option(None, "--seeds", help="Seeds per configuration (default: 20, --quick 3)."),
    trials: int | None = typer.Option(None, "--trials", help="Robot trials per object (default: 3, --quick 2)."),
    bounds: str = typer.Option("reconstructed", "--bounds",
                               help="paper (Table I literally) | reconstructed (synthesis/bounds.py)."),
    synergies: Path | None = typer.Option(None, "--synergies", help="Synergies JSON (default: the package's set)."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object: the verdicts and the files written."),
) -> None:
    """Reproduce the paper's Cases 1-5, the wrist against the fixed wrist and Figs. 7, 9, 10 in simulation;
    each claim's verdict (holds / fails / undecided) from its 95 % interval over seeds."""
    from rich.table import Table

    from synergrasp.experiments import ExperimentSettings, run_paper, write_report
    from synergrasp.synthesis.planner import load_synergies

    changes = {"bounds": bounds} | ({"seeds": seeds} if seeds is not None else {}) | \
              ({"trials": trials} if trials is not None else {})
    settings = (ExperimentSettings.reduced if quick else ExperimentSettings.full)(seed, **changes)
    syn = load_synergies(synergies)
    results = run_paper(settings, syn, iterate=lambda cases: progress(cases, total=len(cases), description="experiments"))
    files = write_report(out, results)
    verdicts = {c["id"]: c["verdict"] for c in results["claims"]}
    if json_out:
        emit_json({"out": str(out), "quick": quick, "seed": seed, "seeds": settings.seeds, "bounds": bounds,
                   "claims": verdicts, **files, "timings": results["timings"]})
        return
    table = Table(title=f"experiments paper ({'quick' if quick else 'full'}, seed {seed}, {settings.seeds} seeds, "
                        f"bounds {bounds})")
    table.add_column("claim")
    table.add_column("verdict")
    word = {"holds": "[green]holds[/]", "fails": "[red]fails[/]", "undecided": "[yellow]undecided[/]",
            "not testable": "[yellow]not testable[/]"}
    for c in results["claims"]:
        table.add_row(c["claim"], word[c["verdict"]])
    console.print(table)
    console.print(f"report: {files['report']}")
