"""Export of the grasp database to files: grasps and trajectories as Parquet and CSV, synergy sets
as synergies JSON and GraspIt! XML. Each file is written whole or not at all."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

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


#: The plans table's columns that a flat export keeps as they are.
PLAN_COLUMNS = ["id", "object", "object_kind", "object_path", "object_sha256", "synergy_key", "synergy_source",
                "synergy_set_id", "seed", "settings_hash", "status", "error", "attempts", "quality", "epsilon",
                "collision_free", "contacts", "grasp_type", "holds", "executed", "lifted", "held", "plan_s",
                "execute_s", "finished_at"]


def _plans_table(db: GraspDatabase) -> pd.DataFrame:
    """The plans table flattened for a learning pipeline: one row per plan, one number per column.

    Beside the table's own columns (booleans as 0/1, null where not known): ``amplitude_0``,
    ``amplitude_1``; the wrist in the world ``wrist_x … wrist_yaw`` (m, rad) and in the robot base
    ``wrist_base_x …``; the hand's joints ``preshape_<joint>`` and ``closed_<joint>`` (rad);
    ``disturbance_passed``; the object's ``object_centre_x/y/z`` (m); and ``plan_json`` with the
    whole plan. Failed rows are kept (status, error) with nulls for what they lack.
    """
    table = db.read_sql(f"SELECT {', '.join(PLAN_COLUMNS)}, plan, disturbance FROM plans ORDER BY id")
    flat = []
    for plan_text, disturbance_text in zip(table.pop("plan"), table.pop("disturbance")):
        row: dict = {}
        if isinstance(plan_text, str):
            plan = json.loads(plan_text)
            row.update({f"amplitude_{i}": float(a) for i, a in enumerate(plan["amplitudes"])})
            for prefix, pose in (("wrist", plan["wrist_world"]), ("wrist_base", plan["wrist_robot_base"])):
                row.update(zip([f"{prefix}_{n}" for n in ("x", "y", "z")], pose["xyz"]))
                row.update(zip([f"{prefix}_{n}" for n in ("roll", "pitch", "yaw")], pose["rpy"]))
            row.update(zip(("object_centre_x", "object_centre_y", "object_centre_z"), plan["object"]["centre"]))
            for key in ("preshape", "closed"):
                row.update({f"{key}_{joint}": float(v) for joint, v in plan[key].items()})
        disturbance = json.loads(disturbance_text) if isinstance(disturbance_text, str) else None
        row["disturbance_passed"] = None if disturbance is None else int(bool(disturbance.get("passed")))
        row["plan_json"] = plan_text
        flat.append(row)
    table = pd.concat([table, pd.DataFrame(flat, index=table.index)], axis=1)
    # nullable integers: a flag not known (not executed, failed) is null, not NaN in a float column
    flags = ["synergy_set_id", "collision_free", "contacts", "holds", "executed", "lifted", "held", "disturbance_passed"]
    return table.astype({c: "Int64" for c in flags})


def export_plans(db: GraspDatabase, out: str | Path) -> Path:
    """Write :func:`_plans_table` to ``out`` (Parquet, or CSV for a .csv name), whole or not at all."""
    out = Path(out)
    table = _plans_table(db)
    if out.suffix.lower() == ".csv":
        with atomic_path(out) as tmp:
            table.to_csv(tmp, index=False)
    else:
        write_parquet(out, table)
    return out
