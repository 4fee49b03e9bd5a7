"""``synergrasp bench STAGE``: measure one stage on generated data with known truth."""

from __future__ import annotations

import importlib
import os

import typer

from synergrasp.cli.app import app
from synergrasp.cli.common import console, emit_json, key_value_table
from synergrasp.errors import SynergraspError

#: The one study each stage that has one runs with ``--study``.
STUDIES = {"track": "broad", "robot": "hold"}
STAGES = ["capture", "detect", "track", "ingest", "synth", "robot", "retarget", "sources", "scale", "faults"]


@app.command("bench")
def bench(
    stage: str = typer.Argument(..., help="One of: " + ", ".join(STAGES)),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object of figures."),
    quick: bool = typer.Option(False, "--quick", help="A reduced run (smaller data, fewer repeats)."),
    study: str = typer.Option(None, "--study", help="track: 'broad', on held-out hands, markers and cameras; robot: "
                              "'hold', the hold predictor and the planner's own choice held in simulation."),
    seeds: str = typer.Option(None, "--seeds", help="track --study broad: 'held-out' (the default, the figures) or "
                              "'tuning' (the seeds settings may be chosen on)."),
) -> None:
    """Measure a stage on generated data and report its figures (docs/bench.md lists the keys)."""
    if stage not in STAGES:
        raise SynergraspError(f"unknown bench stage {stage!r}; choose one of {', '.join(STAGES)}")
    if study is not None and STUDIES.get(stage) != study:
        raise SynergraspError(f"--study {study} is not a study of bench {stage} (studies: "
                              + ", ".join(f"{s} {n}" for s, n in STUDIES.items()) + ")")
    module = importlib.import_module(f"synergrasp.bench.{stage}")
    extra = {} if study is None else {"study": study}
    if seeds is not None:
        if (stage, study) != ("track", "broad"):
            raise SynergraspError("--seeds is an option of bench track --study broad only")
        extra["seeds"] = seeds
    figures = {"stage": stage, **module.run(quick=quick, **extra), "cores": os.cpu_count()}
    if json_out:
        emit_json(figures)
    else:
        console.print(key_value_table(f"bench {stage}", {k: _fmt(v) for k, v in figures.items()}))


def _fmt(value):
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        return ", ".join(f"{k}={_fmt(v)}" for k, v in value.items())
    return value
