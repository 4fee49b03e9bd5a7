"""The typer application and its command groups; stage modules add their commands to these."""

import typer

app = typer.Typer(
    name="synergrasp",
    help="From RGB-D recordings of human grasps to synergy-based grasps for an arm-hand robot.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
session_app = typer.Typer(help="Inspect recorded sessions (MCAP).", no_args_is_help=True)
datasets_app = typer.Typer(help="Generate synthetic sessions with known truth.", no_args_is_help=True)
db_app = typer.Typer(help="The grasp database: inspect, export, import external data.", no_args_is_help=True)
experiments_app = typer.Typer(help="Reproduce the paper's experiments (Cordella, Zollo et al.).", no_args_is_help=True)

app.add_typer(session_app, name="session")
app.add_typer(datasets_app, name="datasets")
app.add_typer(db_app, name="db")
app.add_typer(experiments_app, name="experiments")
