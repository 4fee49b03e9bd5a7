"""``synergrasp demo``: the whole pipeline on generated data (the README's first command)."""

from __future__ import annotations

from pathlib import Path

import typer

from synergrasp.cli.app import app
from synergrasp.cli.common import console, emit_json


@app.command("demo")
def demo(
    out: Path = typer.Option(Path("demo-out"), "--out", help="Folder for everything the demo writes."),
    keep_sessions: bool = typer.Option(False, "--keep-sessions", help="Keep every raw session (large)."),
    quick: bool = typer.Option(False, "--quick", help="A reduced study (for tests and a first look)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the generated study and of the planner."),
    verify: bool = typer.Option(True, "--verify/--no-verify", help="Check candidate plans in MuJoCo before keeping one "
                                "(synthesize --verify; off in --quick)."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as one JSON object."),
) -> None:
    """Generate a study, ingest it, extract synergies, synthesise and execute grasps; summarise."""
    import sys

    from synergrasp.demo import DemoSettings, run_demo, quick_settings

    from dataclasses import replace

    settings = replace(quick_settings(seed) if quick else DemoSettings(seed=seed), keep_sessions=keep_sessions,
                       verify=verify and not quick)
    if sys.stdout.isatty() and not json_out:
        with console.status("starting") as status:
            summary = run_demo(out, settings, step=lambda message: status.update(message))
    else:
        summary = run_demo(out, settings)
    if json_out:
        emit_json(summary)
    else:
        console.print(summary_table(summary))
        console.print(f"everything is in {out}/ ({summary['output_mb']} MB); "
                      f"open the recording with `synergrasp view {out}/demo.rrd`")


def summary_table(summary: dict):
    from rich.table import Table

    def fmt(value, unit="", digits=2):
        return "—" if value is None else f"{value:.{digits}f}{unit}"

    tr = summary["tracking"]
    table = Table(title="synergrasp demo", show_header=True)
    table.add_column("stage", style="bold")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_row("study", "sessions ingested", f"{summary['ingested']}/{summary['sessions']}")
    table.add_row("tracking", "joint RMSE vs truth", fmt(tr.get("joint_rmse_deg"), "°"))
    table.add_row("", "grasp posture error", fmt(tr.get("grasp_posture_error_deg"), "°"))
    table.add_row("", "wrist position RMSE", fmt(tr.get("wrist_position_rmse_mm"), " mm"))
    table.add_row("", "frames tracked", fmt(100 * tr.get("tracked_fraction", 0.0), " %", 1))
    evr = summary["synergies"]["explained_variance_ratio"]
    table.add_row("synergies", "explained variance (PC1, PC2)", ", ".join(f"{v:.3f}" for v in evr))
    for name, p in summary["plans"].items():
        table.add_row(f"synthesis: {name}", "Q / contacts / ε",
                      f"{p['quality']:.3f} / {p['contacts']} / {p['epsilon']:.3g}")
        table.add_row("", "planning time", fmt(p["planning_ms"], " ms", 1))
        if p.get("verification"):
            from synergrasp.robot.verify import describe
            from synergrasp.synthesis.plan import Verification

            table.add_row("", "checked in MuJoCo", describe(Verification.from_dict(p["verification"])))
        for note in p["warnings"]:
            table.add_row("", "note", note)
    for name, e in summary["executions"].items():
        table.add_row(f"robot: {name}", "lifted / held (disturbance test)",
                      f"{'yes' if e['lifted'] else 'no'} / {'yes' if e['held'] else 'no'}")
        table.add_row("", "wrist error", f"{e['wrist_position_error_mm']:.3f} mm, {e['wrist_orientation_error_deg']:.3f}°")
    table.add_row("time", "total", f"{sum(summary['timings_s'].values()):.0f} s")
    return table
