"""``synergrasp ingest``, ``synergrasp db ...`` and ``synergrasp synergies``: the grasp database's commands."""

from __future__ import annotations

from pathlib import Path

import typer

from synergrasp.cli.app import app, db_app
from synergrasp.cli.common import console, emit_json, err_console, key_value_table, progress_bar
from synergrasp.errors import SynergraspError

DB_OPTION = typer.Option(..., "--db", help="The grasp database (SQLite file).")
JSON_OPTION = typer.Option(False, "--json", help="Print one JSON object.")
RAY_HELP = ("Run on Ray: local (an embedded Ray on this machine), auto (the cluster of `ray start`) "
            "or HOST:PORT (a cluster's head).")
MAPPING_OPTION = typer.Option("kinematic", "--mapping", help="Human → robot: kinematic (fingertip retargeting, "
                              "synergrasp.database.retarget) or joint (joint by joint, the old rule).")
CLIP_OPTION = typer.Option(False, "--clip", help="Clip angles outside the human hand's anatomical limits (counted either way).")


def _check_mapping(mapping: str) -> None:
    if mapping not in ("kinematic", "joint"):
        raise SynergraspError(f"unknown --mapping {mapping!r}; use kinematic or joint")


def _warn(notes) -> None:
    for note in notes:
        if note:
            err_console.print(f"warning: {note}", style="yellow", soft_wrap=True)


WHERE_HELP = "Filter grasps: key=value[|value...],... with keys subject, object, grasp_type, source, session, import."


@app.command("ingest")
def ingest_command(
    sessions: list[Path] = typer.Argument(..., help="Session MCAP files."),
    db: Path = DB_OPTION,
    workers: int = typer.Option(1, "--workers", "-j", min=1, help="Worker processes (with --ray local: its CPUs)."),
    calibration: Path = typer.Option(None, "--calibration", help="One subject's calibration (JSON) for every session."),
    mapping: str = MAPPING_OPTION,
    ray: str | None = typer.Option(None, "--ray", help=RAY_HELP),
    connect_timeout: float = typer.Option(10.0, "--connect-timeout", help="Seconds to reach a Ray cluster."),
    subject: str = typer.Option(None, "--subject", help="Subject of every session given (overrides its metadata)."),
    object_: str = typer.Option(None, "--object", help="Object grasped in every session given."),
    grasp_type: str = typer.Option(None, "--grasp-type", help="Grasp type of every session given."),
    trial: str = typer.Option(None, "--trial", help="Trial of every session given."),
    json_out: bool = JSON_OPTION,
) -> None:
    """Process sessions (decode, detect, track, extract the grasp) into the database, in parallel.

    A session's metadata is its MCAP's synergrasp.session record, overridden by a sidecar
    NAME.meta.json or NAME.meta.yaml beside NAME.mcap (one mapping of subject, object, grasp_type,
    trial), overridden by these options. A session with none
    is stored with a one-line warning; fix it later with synergrasp db set-meta."""
    import time

    from synergrasp.database.ingest import IngestReport, IngestSettings, iter_ingest
    from synergrasp.raycluster import RaySettings

    _check_mapping(mapping)
    processor = None
    if calibration is not None:
        from synergrasp.estimation.pipeline import CalibratedProcessor
        from synergrasp.estimation.subject import SubjectCalibration

        processor = CalibratedProcessor(SubjectCalibration.load(calibration))
    start = time.perf_counter()
    outcomes = []
    ray_settings = None if ray is None else RaySettings(ray, num_cpus=workers if workers > 1 else None,
                                                        connect_timeout_s=connect_timeout)
    given = {"subject": subject, "object": object_, "grasp_type": grasp_type, "trial": trial}
    stream = iter_ingest(sessions, db, processor, settings=IngestSettings(
        workers=workers, mapping=mapping, ray=ray_settings,
        metadata={k: v for k, v in given.items() if v is not None}))
    with progress_bar("ingest", len(sessions), shown=not json_out) as advance:
        for outcome in stream:
            outcomes.append(outcome)
            advance(f"{Path(outcome.path).name}: {outcome.status}")
    summary = IngestReport(outcomes, time.perf_counter() - start).summary()
    if json_out:
        emit_json(summary)
    else:
        for o in outcomes:
            if o.status != "done" or o.message:
                style = {"failed": "red", "busy": "yellow"}.get(o.status, "dim")
                console.print(f"[{style}]{o.status:8s}[/] {o.path}: {o.message}")
        rows = {k: (f"{v:.1f}" if k == "elapsed_s" else v) for k, v in summary.items() if k != "sessions"}
        console.print(key_value_table(f"ingest → {db}", rows))
    if summary["failed"]:
        raise SynergraspError(
            f"{summary['failed']} of {len(outcomes)} sessions failed (their errors are recorded: synergrasp db list --db {db} --status failed)"
        )


@db_app.command("info")
def info_command(db: Path = DB_OPTION, json_out: bool = JSON_OPTION) -> None:
    """Counts of sessions, grasps, synergy sets and more."""
    from synergrasp.database.store import GraspDatabase

    with GraspDatabase(db, create=False, read_only_ok=True) as store:
        counts = {"path": str(db), **store.counts()}
    if json_out:
        emit_json(counts)
    else:
        console.print(key_value_table(f"grasp database {db}", counts))


@db_app.command("set-meta")
def set_meta_command(
    session: str = typer.Argument(..., help="The session: its id in the database, or its file's path."),
    db: Path = DB_OPTION,
    subject: str = typer.Option(None, "--subject"),
    object_: str = typer.Option(None, "--object"),
    grasp_type: str = typer.Option(None, "--grasp-type"),
    trial: str = typer.Option(None, "--trial"),
    json_out: bool = JSON_OPTION,
) -> None:
    """Set a stored session's subject, object, grasp type or trial (and its grasps'), without re-ingesting."""
    from synergrasp.database.store import GraspDatabase

    given = {"subject": subject, "object": object_, "grasp_type": grasp_type, "trial": trial}
    given = {k: v for k, v in given.items() if v is not None}
    if not given:
        raise SynergraspError("nothing to set: give --subject, --object, --grasp-type or --trial")
    with GraspDatabase(db, create=False) as store:
        row = store.set_session_metadata(session, given)
    if json_out:
        emit_json(row)
    else:
        console.print(key_value_table(f"session {row['id']} in {db}", row))


@db_app.command("list")
def list_command(
    what: str = typer.Argument("sessions", help="sessions, grasps or synergies."),
    db: Path = DB_OPTION,
    where: str = typer.Option("", "--where", help=WHERE_HELP),
    status: str = typer.Option("", "--status", help="Sessions only: processing, done or failed."),
    limit: int = typer.Option(50, "--limit", min=0, help="Rows to show (0 = all); --json gives all."),
    json_out: bool = JSON_OPTION,
) -> None:
    """List sessions, grasps or synergy sets."""
    from synergrasp.database.store import GraspDatabase, parse_where

    with GraspDatabase(db, create=False, read_only_ok=True) as store:
        if what == "sessions":
            table = store.sessions(status or None)
            table["file"] = [Path(p).name for p in table["source_path"]]
            shown = ["id", "status", "subject", "object", "grasp_type", "trial", "frames", "grasps", "file"]
            shown += ["error"] if table["error"].notna().any() else []
        elif what == "grasps":
            table = store.grasps(parse_where(where))
            shown = ["id", "source", "subject", "object", "grasp_type", "trial", "stability"]
        elif what == "synergies":
            table = store.synergy_sets()
            shown = ["id", "name", "hand", "n_components", "import_id"]
        else:
            raise SynergraspError(f"cannot list {what!r}; use sessions, grasps or synergies")
    if json_out:
        emit_json({"what": what, "rows": table.astype(object).where(table.notna(), None).to_dict("records")})
        return
    from rich.table import Table

    # errors are long: one whole line each under the table, never a column cut at the terminal's width
    errors = "error" in shown
    shown = [c for c in shown if c != "error"]
    out = Table(title=f"{what} in {db} ({len(table)})")
    for column in shown:
        out.add_column(column, overflow="fold", min_width=min(len(column), 5))
    rows = table if limit == 0 else table.head(limit)
    for _, row in rows.iterrows():
        out.add_row(*("" if v is None or v != v else f"{v:.4g}" if isinstance(v, float) else str(v) for v in row[shown]))
    console.print(out)
    if errors:
        for _, row in rows[rows["error"].notna()].iterrows():
            console.print(f"session {row['id']} ({row['status']}): {row['error']}", soft_wrap=True, markup=False, highlight=False)


@db_app.command("export")
def export_command(
    db: Path = DB_OPTION,
    out: Path = typer.Option(..., "--out", "-o", help="Folder for grasps/trajectories .parquet and .csv; with --plans, "
                             "the plans file (.parquet, or .csv)."),
    where: str = typer.Option("", "--where", help=WHERE_HELP),
    synergy_set: list[int] = typer.Option([], "--synergy-set", help="Also write this set's JSON and GraspIt XML."),
    plans: bool = typer.Option(False, "--plans", help="Export the plans table (synergrasp generate) as one flat table."),
    json_out: bool = JSON_OPTION,
) -> None:
    """Export grasps and trajectories to Parquet and CSV, or the plans (each file written whole or not at all)."""
    from synergrasp.database.export import export_database, export_plans
    from synergrasp.database.store import GraspDatabase, parse_where

    with GraspDatabase(db, create=False, read_only_ok=True) as store:
        if plans:
            if where or synergy_set:
                raise SynergraspError("--plans exports the plans table alone (no --where or --synergy-set)")
            written = {"plans": export_plans(store, out)}
        else:
            written = export_database(store, out, parse_where(where), synergy_set)
    if json_out:
        emit_json({"files": {k: str(v) for k, v in written.items()}})
    else:
        console.print(key_value_table(f"exported {db}", {k: str(v) for k, v in written.items()}))


@db_app.command("plans")
def plans_command(db: Path = DB_OPTION, json_out: bool = JSON_OPTION) -> None:
    """The plans table (synergrasp generate) per synergy set x object: found, held, time per plan, why each miss missed."""
    from rich.table import Table

    from synergrasp.database.plans_summary import plans_summary, source_totals
    from synergrasp.database.store import GraspDatabase

    with GraspDatabase(db, create=False, read_only_ok=True) as store:
        records = plans_summary(store)
    if not records:
        raise SynergraspError(f"{db}: the plans table is empty (synergrasp generate fills it)")
    totals = source_totals(records)
    if json_out:
        emit_json({"groups": records, "sources": totals})
        return

    def held(r: dict) -> str:
        return "–" if r["held"] is None else f"{r['held']}/{r['plans']} ({r['held_rate']:.0%})"

    def misses(r: dict) -> str:
        pending = [f"still being computed ×{r['pending']}"] if r["pending"] else []
        return "; ".join([f"{k} ×{n}" for k, n in r["misses"].items()] + pending) or "–"

    def name(source: str) -> str:   # a synergies file by its name, a database set or the default as stored
        return Path(source).stem if source.endswith(".json") else source

    table = Table(title=f"plans in {db}")
    for column in ("synergies", "object", "found", "lifted", "held", "median s / plan", "misses"):
        table.add_column(column, overflow="fold")
    for r in records:
        table.add_row(name(r["synergies"]), r["object"], f"{r['found']}/{r['plans']}", f"{r['lifted']}/{r['plans']}", held(r),
                      "–" if r["median_plan_s"] is None else f"{r['median_plan_s']:.2f}", misses(r))
    for t in totals:
        table.add_row(name(t["synergies"]), "all", f"{t['found']}/{t['plans']}", f"{t['lifted']}/{t['plans']}", held(t), "",
                      misses(t), style="bold")
    console.print(table)


@db_app.command("import-glove")
def import_glove_command(
    file: Path = typer.Argument(..., help="West–Hogan X_R2G_SUBJECTbyOBJECT_raw.mat, or a CSV."),
    fmt: str = typer.Option(..., "--format", help="west-hogan or csv (layout: see synergrasp.database.glove)."),
    db: Path = DB_OPTION,
    times: Path = typer.Option(None, "--times", help="West–Hogan time stamps (default: the t_… file beside FILE)."),
    mapping: str = MAPPING_OPTION,
    clip: bool = CLIP_OPTION,
    json_out: bool = JSON_OPTION,
) -> None:
    """Import glove recordings of real grasps (one grasp posture per repetition)."""
    from synergrasp.database.glove import import_glove
    from synergrasp.database.store import GraspDatabase

    _check_mapping(mapping)
    with GraspDatabase(db) as store:
        result = import_glove(store, file, fmt, times, mapping=mapping, clip=clip)
    _warn([result["warning"]])
    if json_out:
        emit_json(result)
    elif result["skipped"]:
        console.print(f"{file}: already imported (import {result['import_id']}), nothing added")
    else:
        console.print(f"{file}: imported {result['grasps']} grasps (import {result['import_id']})")


@db_app.command("import-synergies")
def import_synergies_command(
    files: list[Path] = typer.Argument(..., help="SynGrasp S_matrix.mat + qm.mat, or GraspIt! eigengrasp XML files."),
    fmt: str = typer.Option(..., "--format", help="syngrasp or graspit."),
    db: Path = DB_OPTION,
    out: Path = typer.Option(None, "--out", "-o", help="Also write the robot-space set as a synergies JSON "
                             "(for synthesize --synergies; several sets: FILE's stem + .NAME)."),
    mapping: str = MAPPING_OPTION,
    clip: bool = CLIP_OPTION,
    json_out: bool = JSON_OPTION,
) -> None:
    """Import published synergy sets (kept in their own layout and mapped onto the DLR/HIT Hand II)."""
    from synergrasp.database.published import import_synergies
    from synergrasp.database.store import GraspDatabase

    _check_mapping(mapping)
    with GraspDatabase(db) as store:
        records = import_synergies(store, files, fmt, mapping=mapping, clip=clip, out=out)
    for r in records:
        _warn(f"{r['name']}: {note}" for note in r["warnings"])
    if json_out:
        emit_json({"imports": [{k: v for k, v in r.items() if k != "robot"} for r in records]})
        return
    for r in records:
        state = "already imported" if r["skipped"] else "imported"
        written = f", robot set written to {r['out']}" if r.get("out") else ""
        console.print(f"{r['name']}: {state}, synergy sets {', '.join(map(str, r['synergy_sets']))}{written}")


@app.command("synergies")
def synergies_command(
    db: Path = DB_OPTION,
    out: Path = typer.Option(..., "--out", "-o", help="The synergies JSON to write (a .scree.png goes beside it)."),
    where: str = typer.Option("", "--where", help=WHERE_HELP),
    space: str = typer.Option("robot", "--space", help="robot (15 DLR/HIT Hand II joints) or human (17)."),
    n_components: int = typer.Option(2, "-n", "--components", min=1, help="Eigengrasps to keep."),
    graspit_xml: Path = typer.Option(None, "--graspit-xml", help="Also write the set as GraspIt! eigengrasp XML."),
    mapping: str = MAPPING_OPTION,
    json_out: bool = JSON_OPTION,
) -> None:
    """Postural synergies (PCA) of the selected grasps, stored in the database and written to a file."""
    from synergrasp.database.pca import SynergySettings, extract_synergies, scree_path, store_synergies
    from synergrasp.database.store import GraspDatabase, parse_where

    if space not in ("robot", "human"):
        raise SynergraspError(f"unknown --space {space!r}; use robot or human")
    _check_mapping(mapping)
    with GraspDatabase(db, create=False) as store:
        fit, grasps = extract_synergies(store, parse_where(where),
                                        SynergySettings(n_components=n_components, space=space, mapping=mapping))
        set_id = store_synergies(store, fit, grasps["id"].tolist(), out, graspit_xml)
    _warn(fit.warnings)
    s = fit.synergies
    summary = {
        "synergy_set": set_id,
        "hand": s.hand,
        "grasps": int(len(grasps)),
        "explained_variance_ratio": s.explained_variance_ratio.tolist(),
        "self_collision_fraction": s.self_collision_fraction,
        "mapping": s.source.get("mapping"),
        "warnings": fit.warnings,
        "amplitude_limits": s.amplitude_limits.tolist(),
        "wrist_rpy_start": s.wrist_rpy_start.tolist(),
        "out": str(out),
        "scree_plot": str(scree_path(out)),
        "graspit_xml": str(graspit_xml) if graspit_xml else None,
    }
    if json_out:
        emit_json(summary)
        return
    import numpy as np

    rows = {
        "synergy set": set_id, "hand": s.hand, "grasps": len(grasps),
        "explained variance": ", ".join(f"{v:.3f}" for v in s.explained_variance_ratio),
        "cumulative": f"{s.explained_variance_ratio.sum():.3f}",
        "mapping": s.source.get("mapping", "-"),
        "self-collision (share of the amplitude box)": "-" if s.self_collision_fraction is None else f"{s.self_collision_fraction:.2f}",
        "amplitude limits (rad)": ", ".join(f"[{lo:.2f}, {hi:.2f}]" for lo, hi in s.amplitude_limits),
        "wrist rpy start (deg)": ", ".join(f"{v:.1f}" for v in np.degrees(s.wrist_rpy_start)),
        "written": ", ".join(str(p) for p in (out, scree_path(out), graspit_xml) if p),
    }
    console.print(key_value_table("synergies", rows))
