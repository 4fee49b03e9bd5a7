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
import os
import random
import sqlite3
import time
import urllib.parse
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import pandas as pd

from synergrasp.atomic import json_default
from synergrasp.checks import check_fields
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

    def __post_init__(self):
        check_fields(self, DatabaseError, positive=("busy_timeout_s",), non_negative=("retry_s",))


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def _is_lock_error(exc: sqlite3.OperationalError) -> bool:
    text = str(exc).lower()
    return "locked" in text or "busy" in text


class GraspDatabase:
    """An open grasp database. Use as a context manager; ``create=False`` refuses a missing file."""

    def __init__(self, path: str | Path, *, create: bool = True, settings: StoreSettings | None = None,
                 read_only_ok: bool = False):
        """read_only_ok: a command that only reads opens the file read-only when it (or its folder,
        where SQLite keeps its -wal/-shm files) cannot be written."""
        self.path = Path(path)
        self.settings = settings or StoreSettings()
        if not create and not self.path.is_file():
            raise DatabaseError(f"{self.path}: no such database")
        if self.path.is_dir():
            raise DatabaseError(f"{self.path}: is a directory, not a database")
        self.created = not self.path.exists()
        self.read_only = False
        try:
            if create:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            try:
                self._open(read_only=False)
            except DatabaseError:
                if not (read_only_ok and self.path.is_file() and self._access_problem()):
                    raise
                self._open(read_only=True)
        except OSError as exc:
            self._discard_new()
            raise DatabaseError(f"{self.path}: cannot create: {exc.strerror or exc}") from None
        except BaseException:
            self._discard_new()
            raise

    def _open(self, read_only: bool) -> None:
        if read_only:
            # immutable: with no -wal beside it and a folder we cannot write, no one is writing it
            immutable = "&immutable=1" if not Path(f"{self.path}-wal").exists() else ""
            uri = f"file:{urllib.parse.quote(str(self.path.resolve()))}?mode=ro{immutable}"
            self.conn = sqlite3.connect(uri, uri=True, timeout=self.settings.busy_timeout_s, isolation_level=None,
                                        check_same_thread=False)
        else:
            # checked first: SQLite would open an unwritable file read-only and fail (or lose a WAL) later
            problem = self._access_problem()
            if problem:
                raise DatabaseError(f"{self.path}: cannot write: {problem}")
            try:
                self.conn = sqlite3.connect(str(self.path), timeout=self.settings.busy_timeout_s,
                                            isolation_level=None, check_same_thread=False)
            except sqlite3.Error as exc:
                raise self.error(exc, "open") from None
        self.read_only = read_only
        try:
            self._retry(self._check_identity)
            if read_only:
                if self.schema_version < SCHEMA_VERSION:
                    raise DatabaseError(f"{self.path}: schema version {self.schema_version} needs migrating, "
                                        "which cannot be done read-only (make it writable and run any db command)")
                return
            self._retry(lambda: self.conn.execute("PRAGMA journal_mode=WAL"))
            self.conn.execute("PRAGMA foreign_keys=ON")
            self.conn.execute(f"PRAGMA busy_timeout={int(self.settings.busy_timeout_s * 1000)}")
            self._migrate()
        except sqlite3.DatabaseError as exc:
            self.conn.close()
            raise self.error(exc, "open") from None
        except BaseException:
            self.conn.close()
            raise

    def _access_problem(self) -> str | None:
        """Why this process cannot write the database (file or folder), or None."""
        folder = self.path.parent
        if not folder.is_dir():
            return f"its folder {folder} does not exist"
        if self.path.exists() and not os.access(self.path, os.W_OK):
            return "the file is read-only"
        if not os.access(folder, os.W_OK | os.X_OK):
            return f"its folder {folder} is read-only (SQLite keeps its -wal and -shm files beside the database)"
        return None

    def _discard_new(self) -> None:
        """Remove the file this open created (a failed command leaves no empty database behind)."""
        if self.created:
            for suffix in ("", "-wal", "-shm", "-journal"):
                with contextlib.suppress(OSError):
                    Path(f"{self.path}{suffix}").unlink()

    def error(self, exc: sqlite3.Error, action: str) -> DatabaseError:
        """One line naming the real cause of an SQLite error met while doing ``action``."""
        text = str(exc).lower()
        cause = str(exc)
        if "readonly" in text or "read-only" in text or "unable to open" in text:
            cause = self._access_problem() or ("the file cannot be opened" if "unable to open" in text else cause)
        elif "full" in text:
            cause = "no space left on the device (or the database's size limit is reached)"
        elif _is_lock_error(exc):
            cause = f"locked by another process (gave up after {self.settings.retry_s:g} s)"
        elif "not a database" in text or "malformed" in text:
            cause = "not a usable SQLite database (not one, or damaged)"
        elif "disk i/o" in text:
            cause = "a disk I/O error"
        detail = "" if cause == str(exc) else f" [{exc}]"
        return DatabaseError(f"{self.path}: cannot {action}: {cause}{detail}")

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

    def __exit__(self, exc_type, *exc) -> None:
        empty = exc_type is not None and self.created and not self.read_only and self._is_empty()
        self.close()
        if empty:
            self._discard_new()

    def _is_empty(self) -> bool:
        """Whether nothing but the schema was ever written (sessions, grasps, imports, synergy sets)."""
        try:
            tables = [r[0] for r in self.conn.execute("SELECT name FROM sqlite_master WHERE type = 'table' AND name IN "
                                                      "('sessions', 'grasps', 'imports', 'synergy_sets')")]
            return not any(self.conn.execute(f"SELECT 1 FROM {t} LIMIT 1").fetchone() for t in tables)
        except sqlite3.Error:
            return False

    # -- transactions -------------------------------------------------------------------------

    def _retry(self, action, doing: str = "open"):
        deadline = time.monotonic() + self.settings.retry_s
        delay = 0.01
        while True:
            try:
                return action()
            except sqlite3.OperationalError as exc:
                if not _is_lock_error(exc) or time.monotonic() > deadline:
                    raise self.error(exc, doing) from None
                time.sleep(delay * (1.0 + random.random()))
                delay = min(delay * 2.0, 1.0)

    @contextlib.contextmanager
    def transaction(self) -> Iterator[sqlite3.Cursor]:
        """One atomic write transaction (BEGIN IMMEDIATE); rolled back on any exception."""
        if self.read_only:
            raise DatabaseError(f"{self.path}: cannot write: opened read-only (the file or its folder is read-only)")
        cur = self.conn.cursor()
        self._retry(lambda: cur.execute("BEGIN IMMEDIATE"), "write")
        try:
            yield cur
        except BaseException as exc:
            if self.conn.in_transaction:
                cur.execute("ROLLBACK")
            if isinstance(exc, sqlite3.OperationalError):
                raise self.error(exc, "write") from None
            raise
        self._retry(lambda: cur.execute("COMMIT"), "write")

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
        try:
            return pd.read_sql_query(query, self.conn, params=list(params))
        except pd.errors.DatabaseError as exc:  # pandas wraps the sqlite3 error
            raise self.error(exc.__cause__ or exc, "read") from None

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

    def set_session_metadata(self, session: str, given: dict) -> dict:
        """Set subject/object/grasp_type/trial of the session ``session`` (id or source path) and of its
        grasps; returns the session's new metadata with its id."""
        with self.transaction() as cur:
            query = "SELECT id, metadata FROM sessions WHERE " + ("id = ?" if session.isdigit() else "source_path = ?")
            row = cur.execute(query, (int(session) if session.isdigit() else str(session),)).fetchone()
            if row is None:
                raise DatabaseError(f"{self.path}: no session {session!r} (give its id or its file's path as stored)")
            sid, stored = row
            metadata = {**json.loads(stored or "{}"), **{k: str(v) for k, v in given.items()}}
            ids = {
                "subject_id": self.ensure(cur, "subjects", metadata.get("subject")),
                "object_id": self.ensure(cur, "objects", metadata.get("object")),
                "grasp_type_id": self.ensure(cur, "grasp_types", metadata.get("grasp_type")),
            }
            trial = metadata.get("trial")
            for table, key in (("sessions", "id"), ("grasps", "session_id")):
                cur.execute(f"UPDATE {table} SET subject_id = ?, object_id = ?, grasp_type_id = ?, trial = ? WHERE {key} = ?",
                            (*ids.values(), trial, sid))
            cur.execute("UPDATE sessions SET metadata = ? WHERE id = ?", (json.dumps(metadata), sid))
        return {"id": sid, **{k: metadata.get(k) for k in ("subject", "object", "grasp_type", "trial")}}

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
