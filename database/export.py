"""Export of the grasp database to files: grasps and trajectories as Parquet and CSV, synergy sets
as synergies JSON and GraspIt! XML. Each file is written whole or not at all."""

from __future__ import annotations

from pathlib import Path

from synergrasp.atomic import atomic_path, write_json, write_parquet
from synergrasp.database.published import write_graspit_xml
from synergrasp.database.store import GraspDatabase
from synergrasp.synergies import Synergies


def export_database(
    db: GraspDatabase, out_dir: str | Path, where: dict[str, list[str]] | None = None, synergy_sets: list[int] = ()
) -> dict[str, Path]:
    """Write grasps.{parquet,csv} and trajectories.{parquet,csv} (of the selected grasps' sessions;
    every finished session without a filter) and each requested synergy set; returns name → path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    grasps = db.grasps(where)
    query = (
        "SELECT s.content_hash, sub.name AS subject, o.name AS object, g.name AS grasp_type, s.trial, t.* "
        "FROM trajectories t JOIN sessions s ON s.id = t.session_id "
        "LEFT JOIN subjects sub ON sub.id = s.subject_id LEFT JOIN objects o ON o.id = s.object_id "
        "LEFT JOIN grasp_types g ON g.id = s.grasp_type_id WHERE s.status = 'done'"
    )
    params: list = []
    if where:
        ids = sorted({int(i) for i in grasps["session_id"].dropna()})
        query += f" AND t.session_id IN ({', '.join('?' * len(ids))})" if ids else " AND 0"
        params = ids
    trajectories = db.read_sql(query + " ORDER BY t.session_id, t.frame", params)
    written: dict[str, Path] = {}
    for name, table in (("grasps", grasps), ("trajectories", trajectories)):
        write_parquet(out_dir / f"{name}.parquet", table)
        with atomic_path(out_dir / f"{name}.csv") as tmp:
            table.to_csv(tmp, index=False)
        written[f"{name}_parquet"] = out_dir / f"{name}.parquet"
        written[f"{name}_csv"] = out_dir / f"{name}.csv"
    for set_id in synergy_sets:
        synergies = Synergies.from_dict(db.synergy_set(set_id))
        write_json(out_dir / f"synergies_{set_id}.json", synergies.to_dict())
        write_graspit_xml(out_dir / f"synergies_{set_id}.graspit.xml", synergies)
        written[f"synergies_{set_id}_json"] = out_dir / f"synergies_{set_id}.json"
        written[f"synergies_{set_id}_graspit_xml"] = out_dir / f"synergies_{set_id}.graspit.xml"
    return written
