"""The grasp database's schema (SQLite DDL), its version, and the migrations between versions.

The version lives in ``PRAGMA user_version``; ``PRAGMA application_id`` marks the file as ours.
Joint values are plain REAL columns named after the joints (human: the names of docs/conventions.md; robot:
``robot_<finger>_<joint>``), so the file reads directly with ``sqlite3`` and ``pandas.read_sql``.
JSON columns hold text JSON.
"""

from __future__ import annotations

from synergrasp.database.mapping import ROBOT_JOINT_NAMES
from synergrasp.estimation.handmodel import JOINT_NAMES, WRIST_NAMES

SCHEMA_VERSION = 2
#: "SYNG" as a 32-bit integer.
APPLICATION_ID = 0x53594E47

POSE_NAMES = ["x", "y", "z", "roll", "pitch", "yaw"]
TRAJECTORY_COLUMNS: list[str] = ["frame", "t", *WRIST_NAMES, *JOINT_NAMES, "markers_detected", "residual_m", "status"]
ROBOT_COLUMNS: list[str] = [f"robot_{n}" for n in ROBOT_JOINT_NAMES]
WRIST_CAMERA_COLUMNS: list[str] = [f"wrist_camera_{n}" for n in POSE_NAMES]
WRIST_TASK_COLUMNS: list[str] = [f"wrist_task_{n}" for n in POSE_NAMES]
SESSION_STATUSES = ("processing", "done", "failed")
PLAN_STATUSES = SESSION_STATUSES


def _reals(names: list[str], not_null: bool = False) -> str:
    suffix = " NOT NULL" if not_null else ""
    return ",\n    ".join(f"{n} REAL{suffix}" for n in names)


_V1 = f"""
CREATE TABLE meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE subjects (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    details TEXT NOT NULL DEFAULT '{{}}'
);
CREATE TABLE objects (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    kind TEXT,
    description TEXT NOT NULL DEFAULT '{{}}'
);
CREATE TABLE grasp_types (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    description TEXT
);
CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    content_hash TEXT NOT NULL UNIQUE,
    source_path TEXT NOT NULL,
    metadata TEXT NOT NULL DEFAULT '{{}}',
    status TEXT NOT NULL CHECK (status IN {SESSION_STATUSES!r}),
    error TEXT,
    claimed_by TEXT,
    subject_id INTEGER REFERENCES subjects(id),
    object_id INTEGER REFERENCES objects(id),
    grasp_type_id INTEGER REFERENCES grasp_types(id),
    trial TEXT,
    frames INTEGER,
    task_frame TEXT,
    created_at TEXT NOT NULL,
    started_at TEXT,
    finished_at TEXT
);
CREATE INDEX sessions_status ON sessions(status);
CREATE TABLE trajectories (
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    frame INTEGER NOT NULL,
    t REAL NOT NULL,
    {_reals(WRIST_NAMES + JOINT_NAMES)},
    markers_detected INTEGER,
    residual_m REAL,
    status TEXT,
    PRIMARY KEY (session_id, frame)
) WITHOUT ROWID;
CREATE TABLE imports (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL CHECK (kind IN ('glove', 'synergies')),
    format TEXT NOT NULL,
    source_path TEXT NOT NULL,
    content_hash TEXT NOT NULL,
    details TEXT NOT NULL DEFAULT '{{}}',
    imported_at TEXT NOT NULL,
    UNIQUE (kind, format, content_hash)
);
CREATE TABLE grasps (
    id INTEGER PRIMARY KEY,
    source TEXT NOT NULL,
    session_id INTEGER REFERENCES sessions(id) ON DELETE CASCADE,
    import_id INTEGER REFERENCES imports(id) ON DELETE CASCADE,
    subject_id INTEGER REFERENCES subjects(id),
    object_id INTEGER REFERENCES objects(id),
    grasp_type_id INTEGER REFERENCES grasp_types(id),
    trial TEXT,
    frame_start INTEGER,
    frame_end INTEGER,
    {_reals(JOINT_NAMES)},
    {_reals(ROBOT_COLUMNS, not_null=True)},
    {_reals(WRIST_CAMERA_COLUMNS)},
    {_reals(WRIST_TASK_COLUMNS)},
    stability REAL,
    created_at TEXT NOT NULL,
    CHECK ((session_id IS NULL) <> (import_id IS NULL))
);
CREATE INDEX grasps_session ON grasps(session_id);
CREATE INDEX grasps_import ON grasps(import_id);
CREATE TABLE synergy_sets (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    hand TEXT NOT NULL,
    n_components INTEGER NOT NULL,
    data TEXT NOT NULL,
    provenance TEXT NOT NULL DEFAULT '{{}}',
    import_id INTEGER REFERENCES imports(id) ON DELETE CASCADE,
    created_at TEXT NOT NULL
);
"""

# Version 2: the grasp set of ``synergrasp generate``, one row per (object, synergy set, seed,
# settings). object_key is the catalogue name or "sha256:<mesh content hash>"; synergy_key the
# sha256 of the set's canonical JSON (the same set from a file or from synergy_sets is one key);
# settings_hash covers every planner and executor setting but the random seed. The claim columns follow
# the sessions table's life (claimed → done | failed). JSON columns: plan (synergrasp.plan/1),
# execution (synergrasp.execution/1), disturbance, timings, settings, provenance.
_V2 = f"""
CREATE TABLE plans (
    id INTEGER PRIMARY KEY,
    object_key TEXT NOT NULL,
    object TEXT NOT NULL,
    object_kind TEXT NOT NULL,
    object_path TEXT,
    object_sha256 TEXT,
    synergy_key TEXT NOT NULL,
    synergy_source TEXT NOT NULL,
    synergy_set_id INTEGER REFERENCES synergy_sets(id) ON DELETE SET NULL,
    seed INTEGER NOT NULL,
    settings_hash TEXT NOT NULL,
    settings TEXT NOT NULL DEFAULT '{{}}',
    status TEXT NOT NULL CHECK (status IN {PLAN_STATUSES!r}),
    error TEXT,
    claimed_by TEXT,
    attempts INTEGER NOT NULL DEFAULT 0,
    plan TEXT,
    execution TEXT,
    quality REAL,
    epsilon REAL,
    collision_free INTEGER,
    contacts INTEGER,
    grasp_type TEXT,
    holds INTEGER,
    executed INTEGER,
    lifted INTEGER,
    held INTEGER,
    disturbance TEXT,
    plan_s REAL,
    execute_s REAL,
    timings TEXT NOT NULL DEFAULT '{{}}',
    provenance TEXT NOT NULL DEFAULT '{{}}',
    created_at TEXT NOT NULL,
    started_at TEXT,
    finished_at TEXT,
    UNIQUE (object_key, synergy_key, seed, settings_hash)
);
CREATE INDEX plans_status ON plans(status)
"""

#: MIGRATIONS[v] takes a database at version v to v + 1 (run inside one transaction).
MIGRATIONS: dict[int, str] = {0: _V1, 1: _V2}
