"""The grasp database: one SQLite file in WAL mode with foreign keys, a schema version and migrations.

Every write runs in ``BEGIN IMMEDIATE`` (the write lock is taken up front, so a transaction never
fails half-way on a lock), behind a busy timeout and a retry loop with back-off: concurrent
writers queue instead of surfacing "database is locked". Readers never block in WAL mode.
Opening a database of a newer schema, or a file that is not ours, is a :class:`DatabaseError`
raised before anything in the file is touched.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import random
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import pandas as pd

from synergrasp.atomic import json_default
from synergrasp.database.schema import APPLICATION_ID, MIGRATIONS, SCHEMA_VERSION, TRAJECTORY_COLUMNS
from synergrasp.errors import DatabaseError

#: Filterable grasp attributes → the SQL expression they compare to.
GRASP_FILTERS = {
    "subject": "subjects.name",
    "object": "objects.name",
    "grasp_type": "grasp_types.name",
    "source": "grasps.source",
    "session": "grasps.session_id",
    "import": "grasps.import_id",
}


@dataclass(frozen=True)
class StoreSettings:
    """busy_timeout_s: SQLite's own wait for a lock; retry_s: how long BEGIN IMMEDIATE is retried."""

    busy_timeout_s: float = 30.0
    retry_s: float = 600.0


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def _is_lock_error(exc: sqlite3.OperationalError) -> bool:
    text = str(exc).lower()
    return "locked" in text or "busy" in text


class GraspDatabase:
    """An open grasp database. Use as a context manager; ``create=False`` refuses a missing file."""

    def __init__(self, path: str | Path, *, create: bool = True, settings: StoreSettings | None = None):
        self.path = Path(path)
        self.settings = settings or StoreSettings()
        if not create and not self.path.is_file():
            raise DatabaseError(f"{self.path}: no such database")
        if self.path.is_dir():
            raise DatabaseError(f"{self.path}: is a directory, not a database")
        if create:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self.conn = sqlite3.connect(
            str(self.path), timeout=self.settings.busy_timeout_s, isolation_level=None, check_same_thread=False
        )
        try:
            self._retry(self._check_identity)
            self._retry(lambda: self.conn.execute("PRAGMA journal_mode=WAL"))
            self.conn.execute("PRAGMA foreign_keys=ON")
            self.conn.execute(f"PRAGMA busy_timeout={int(self.settings.busy_timeout_s * 1000)}")
            self._migrate()
        except sqlite3.DatabaseError as exc:
            self.conn.close()
            raise DatabaseError(f"{self.path}: not a usable SQLite database ({exc})") from None
        except BaseException:
            self.conn.close()
            raise

    # -- opening ------------------------------------------------------------------------------

    def _check_identity(self) -> None:
        version = self.conn.execute("PRAGMA user_version").fetchone()[0]
        app_id = self.conn.execute("PRAGMA application_id").fetchone()[0]
        tables = self.conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
        if app_id != APPLICATION_ID and (tables or version):
            self.conn.close()
            raise DatabaseError(f"{self.path}: an SQLite file but not a synergrasp grasp database")
        if version > SCHEMA_VERSION:
            self.conn.close()
            raise DatabaseError(
                f"{self.path}: database schema version {version} is newer than this synergrasp supports "
                f"({SCHEMA_VERSION}); upgrade synergrasp"
            )

    def _migrate(self) -> None:
        if self.schema_version == SCHEMA_VERSION:
            return
        with self.transaction() as cur:
            version = cur.execute("PRAGMA user_version").fetchone()[0]
            created = version == 0
            while version < SCHEMA_VERSION:
                for statement in MIGRATIONS[version].split(";\n"):
                    if statement.strip():
                        cur.execute(statement)
                version += 1
            cur.execute(f"PRAGMA application_id={APPLICATION_ID}")
            cur.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
            if created:
                cur.execute("INSERT INTO meta(key, value) VALUES ('created_at', ?)", (utc_now(),))
            cur.execute("INSERT OR REPLACE INTO meta(key, value) VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))

    @property
    def schema_version(self) -> int:
        return int(self.conn.execute("PRAGMA user_version").fetchone()[0])

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> "GraspDatabase":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- transactions -------------------------------------------------------------------------

    def _retry(self, action):
        deadline = time.monotonic() + self.settings.retry_s
        delay = 0.01
        while True:
            try:
                return action()
            except sqlite3.OperationalError as exc:
                if not _is_lock_error(exc) or time.monotonic() > deadline:
                    raise DatabaseError(f"{self.path}: {exc} (gave up after {self.settings.retry_s:.0f} s)") from None
                time.sleep(delay * (1.0 + random.random()))
                delay = min(delay * 2.0, 1.0)

    @contextlib.contextmanager
    def transaction(self) -> Iterator[sqlite3.Cursor]:
        """One atomic write transaction (BEGIN IMMEDIATE); rolled back on any exception."""
        cur = self.conn.cursor()
        self._retry(lambda: cur.execute("BEGIN IMMEDIATE"))
        try:
            yield cur
        except BaseException:
            if self.conn.in_transaction:
                cur.execute("ROLLBACK")
            raise
        self._retry(lambda: cur.execute("COMMIT"))

    # -- dimension tables ---------------------------------------------------------------------

    @staticmethod
    def ensure(cur: sqlite3.Cursor, table: str, name: str | None, **columns) -> int | None:
        """The id of the row ``name`` in subjects/objects/grasp_types, inserting it when new."""
        if name is None or str(name) == "":
            return None
        row = cur.execute(f"SELECT id FROM {table} WHERE name = ?", (str(name),)).fetchone()
        if row:
            return int(row[0])
        keys = ["name", *columns]
        values = [str(name), *(json.dumps(v) if isinstance(v, dict) else v for v in columns.values())]
        cur.execute(f"INSERT INTO {table}({', '.join(keys)}) VALUES ({', '.join('?' * len(keys))})", values)
        return int(cur.lastrowid)

    @staticmethod
    def insert(cur: sqlite3.Cursor, table: str, row: dict) -> int:
        """Insert one row given as {column: value}; returns its rowid."""
        cur.execute(f"INSERT INTO {table}({', '.join(row)}) VALUES ({', '.join('?' * len(row))})", list(row.values()))
        return int(cur.lastrowid)

    # -- reading ------------------------------------------------------------------------------

    def read_sql(self, query: str, params: tuple | list = ()) -> pd.DataFrame:
        return pd.read_sql_query(query, self.conn, params=list(params))

    def counts(self) -> dict:
        one = lambda q: int(self.conn.execute(q).fetchone()[0])  # noqa: E731
        by_status = dict(self.conn.execute("SELECT status, count(*) FROM sessions GROUP BY status").fetchall())
        by_source = dict(self.conn.execute("SELECT source, count(*) FROM grasps GROUP BY source").fetchall())
        return {
            "sessions": one("SELECT count(*) FROM sessions"),
            "grasps": one("SELECT count(*) FROM grasps"),
            "synergy_sets": one("SELECT count(*) FROM synergy_sets"),
            "sessions_by_status": {s: int(by_status.get(s, 0)) for s in ("done", "failed", "processing")},
            "grasps_by_source": {k: int(v) for k, v in by_source.items()},
            "trajectory_frames": one("SELECT count(*) FROM trajectories"),
            "subjects": one("SELECT count(*) FROM subjects"),
            "objects": one("SELECT count(*) FROM objects"),
            "grasp_types": one("SELECT count(*) FROM grasp_types"),
            "imports": one("SELECT count(*) FROM imports"),
            "plans": one("SELECT count(*) FROM plans"),
            "plans_by_status": {s: int(n) for s, n in self.conn.execute("SELECT status, count(*) FROM plans GROUP BY status")},
            "schema_version": self.schema_version,
        }

    def grasps(self, where: dict[str, list[str]] | None = None) -> pd.DataFrame:
        """Grasps with their subject, object and grasp-type names, filtered by ``where``.

        where: {filter: [allowed values]} with filters from GRASP_FILTERS; values match as text.
        """
        clauses, params = [], []
        for key, values in (where or {}).items():
            if key not in GRASP_FILTERS:
                raise DatabaseError(f"unknown grasp filter {key!r}; use one of {', '.join(GRASP_FILTERS)}")
            clauses.append(f"CAST({GRASP_FILTERS[key]} AS TEXT) IN ({', '.join('?' * len(values))})")
            params.extend(str(v) for v in values)
        query = (
            "SELECT grasps.*, subjects.name AS subject, objects.name AS object, grasp_types.name AS grasp_type "
            "FROM grasps LEFT JOIN subjects ON subjects.id = grasps.subject_id "
            "LEFT JOIN objects ON objects.id = grasps.object_id "
            "LEFT JOIN grasp_types ON grasp_types.id = grasps.grasp_type_id"
        )
        if clauses:
            query += " WHERE " + " AND ".join(clauses)
        return self.read_sql(query + " ORDER BY grasps.id", params)

    def trajectory(self, session_id: int) -> pd.DataFrame:
        """The stored per-frame trajectory of a session, with the trajectory file's columns."""
        table = self.read_sql(
            f"SELECT {', '.join(TRAJECTORY_COLUMNS)} FROM trajectories WHERE session_id = ? ORDER BY frame",
            (int(session_id),),
        )
        if table.empty:
            raise DatabaseError(f"{self.path}: session {session_id} has no stored trajectory")
        return table

    def session_grasps(self, session_id: int) -> pd.DataFrame:
        """The grasps extracted from one session (usually one row)."""
        return self.read_sql("SELECT * FROM grasps WHERE session_id = ? ORDER BY id", (int(session_id),))

    def sessions(self, status: str | None = None) -> pd.DataFrame:
        query = (
            "SELECT sessions.id, sessions.status, sessions.source_path, subjects.name AS subject, "
            "objects.name AS object, grasp_types.name AS grasp_type, sessions.trial, sessions.frames, "
            "(SELECT count(*) FROM grasps WHERE grasps.session_id = sessions.id) AS grasps, "
            "sessions.error, sessions.content_hash, sessions.started_at, sessions.finished_at "
            "FROM sessions LEFT JOIN subjects ON subjects.id = sessions.subject_id "
            "LEFT JOIN objects ON objects.id = sessions.object_id "
            "LEFT JOIN grasp_types ON grasp_types.id = sessions.grasp_type_id"
        )
        params: list = []
        if status:
            query += " WHERE sessions.status = ?"
            params.append(status)
        return self.read_sql(query + " ORDER BY sessions.id", params)

    # -- imports and synergy sets -------------------------------------------------------------

    @staticmethod
    def find_import(cur: sqlite3.Cursor, kind: str, fmt: str, content_hash: str) -> int | None:
        row = cur.execute(
            "SELECT id FROM imports WHERE kind = ? AND format = ? AND content_hash = ?", (kind, fmt, content_hash)
        ).fetchone()
        return int(row[0]) if row else None

    @staticmethod
    def add_import(cur: sqlite3.Cursor, kind: str, fmt: str, source_path: str, content_hash: str, details: dict) -> int:
        cur.execute(
            "INSERT INTO imports(kind, format, source_path, content_hash, details, imported_at) VALUES (?, ?, ?, ?, ?, ?)",
            (kind, fmt, source_path, content_hash, json.dumps(details), utc_now()),
        )
        return int(cur.lastrowid)

    @staticmethod
    def add_synergy_set(
        cur: sqlite3.Cursor, name: str, data: dict, provenance: dict, import_id: int | None = None
    ) -> int:
        cur.execute(
            "INSERT INTO synergy_sets(name, hand, n_components, data, provenance, import_id, created_at) "
            "VALUES (?, ?, ?, ?, ?, ?, ?)",
            (name, data["hand"], len(data["eigengrasps"]), json.dumps(data), json.dumps(provenance, default=json_default),
             import_id, utc_now()),
        )
        return int(cur.lastrowid)

    def synergy_sets(self) -> pd.DataFrame:
        return self.read_sql(
            "SELECT id, name, hand, n_components, import_id, created_at, provenance FROM synergy_sets ORDER BY id"
        )

    def synergy_set(self, set_id: int) -> dict:
        row = self.conn.execute("SELECT data FROM synergy_sets WHERE id = ?", (int(set_id),)).fetchone()
        if row is None:
            raise DatabaseError(f"{self.path}: no synergy set with id {set_id}")
        return json.loads(row[0])


def parse_where(text: str | None) -> dict[str, list[str]]:
    """``"subject=1,object=ball|cylinder"`` → {"subject": ["1"], "object": ["ball", "cylinder"]}."""
    where: dict[str, list[str]] = {}
    for part in (text or "").split(","):
        if not part.strip():
            continue
        key, sep, value = part.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not value.strip():
            raise DatabaseError(f"bad filter {part.strip()!r}: expected key=value (values separated by |)")
        if key not in GRASP_FILTERS:
            raise DatabaseError(f"unknown grasp filter {key!r}; use one of {', '.join(GRASP_FILTERS)}")
        where.setdefault(key, []).extend(v.strip() for v in value.split("|"))
    return where
