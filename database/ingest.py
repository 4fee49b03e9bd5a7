"""Parallel ingest of recorded sessions: decode → detect → track → extract, one transaction each.

Worker processes only compute (the session processor is injectable; the CLI uses
:func:`synergrasp.estimation.pipeline.process_session`); the parent alone writes the database.

A session's life in the ``sessions`` table, keyed by the sha256 of its file:

1. *claim* (one short transaction): a new hash is inserted as ``processing`` and owned by this
   run; ``done`` is skipped; ``failed``, or ``processing`` whose owner is dead
   (a run killed with ``kill -9``), is claimed again and redone; ``processing`` by a live process
   (a concurrent ingest) is left to it. The owner is ``host:pid:run``; liveness is checked with
   the pid on the same host (another host's claim is assumed alive).
2. *commit* (one transaction): trajectory, grasp and the ``done`` status together, or the
   ``failed`` status with its error. A crash before the commit leaves only the ``processing``
   claim, which the next run redoes; SQLite's journal makes a crash inside the commit roll back.

Claims are taken lazily, as the executor has room (two per worker, :mod:`synergrasp.executors`), so
two ingests of the same batch share the work. A session whose worker dies is run again (twice at
most) before it is recorded as failed. Workers (and their forkserver) die with the ingest that
started them, even under SIGKILL (:mod:`synergrasp.lifetime`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import multiprocessing
import os
import socket
import time
import uuid
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Literal

import numpy as np
import pandas as pd

from synergrasp.checks import check_fields
from synergrasp.database.retarget import map_human
from synergrasp.database.schema import (
    ROBOT_COLUMNS,
    TRAJECTORY_COLUMNS,
    WRIST_CAMERA_COLUMNS,
    WRIST_TASK_COLUMNS,
)
from synergrasp.database.store import GraspDatabase, StoreSettings, utc_now
from synergrasp.errors import DatabaseError, SynergraspError
from synergrasp.estimation.handmodel import JOINT_NAMES
from synergrasp.executors import ExecutorSettings, Task, drive, executor
from synergrasp.raycluster import RaySettings

#: A session processor: path → a ProcessedSession (metadata, frames, trajectory, grasp, task_frame).
Processor = Callable[[Path], Any]


@dataclass(frozen=True)
class IngestSettings:
    """workers: processes computing sessions (1 = in this process); ray: compute on a Ray cluster
    instead (synergrasp.raycluster); max_retries: re-runs of a session whose worker died;
    start_method: forkserver (the server imports the processor's module once and forks ready
    workers) or spawn."""

    workers: int = 1
    mapping: Literal["kinematic", "joint"] = "kinematic"                    # human → robot (retarget.py): kinematic or joint
    ray: RaySettings | None = None
    max_retries: int = 2
    start_method: Literal["fork", "forkserver", "spawn"] = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    store: StoreSettings = field(default_factory=StoreSettings)
    metadata: dict = field(default_factory=dict)  # subject/object/grasp_type/trial given for every session

    def __post_init__(self):
        check_fields(self, DatabaseError, at_least={"workers": 1, "max_retries": 0})


#: The session metadata the database keys grasps by (docs/formats.md: the ``synergrasp.session`` record).
METADATA_KEYS = ("subject", "object", "grasp_type", "trial")
#: Sidecar names beside ``NAME.mcap``, in the order they are looked for (the first that exists is read).
SIDECAR_SUFFIXES = (".meta.json", ".meta.yaml", ".meta.yml")


def _sidecar_path(path: str | Path) -> Path:
    """The metadata sidecar of ``NAME.mcap``: the first of ``NAME.meta.json``, ``.meta.yaml``,
    ``.meta.yml`` that exists (``NAME.meta.json`` when none does)."""
    path = Path(path)
    candidates = [path.with_name(path.stem + suffix) for suffix in SIDECAR_SUFFIXES]
    return next((c for c in candidates if c.is_file()), candidates[0])


def _read_sidecar(side: Path) -> dict:
    """One sidecar's mapping; anything else is one clear :class:`FormatError`."""
    from synergrasp.atomic import read_json
    from synergrasp.errors import FormatError

    if side.suffix == ".json":
        extra = read_json(side)
    else:
        import yaml

        try:
            extra = yaml.safe_load(side.read_text())
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise FormatError(f"{side}: not YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(extra, dict):
        raise FormatError(f"{side}: a metadata sidecar must be one mapping (subject, object, grasp_type, trial)")
    return extra


def _session_metadata(path: str | Path, recorded: dict, given: dict) -> dict:
    """The recording's own metadata, overridden by a sidecar (``NAME.meta.json`` or ``NAME.meta.yaml``)
    beside it, overridden by what the command line gives (values as strings, like MCAP metadata)."""
    merged = dict(recorded or {})
    side = _sidecar_path(path)
    if side.is_file():
        merged.update({k: str(v) for k, v in _read_sidecar(side).items() if v is not None})
    merged.update({k: str(v) for k, v in (given or {}).items() if v is not None})
    return merged


@dataclass
class SessionOutcome:
    """What happened to one session path: status is done, skipped, busy (another ingest has it) or failed."""

    path: str
    status: str
    session_id: int | None = None
    message: str = ""
    frames: int = 0
    grasps: int = 0


@dataclass
class IngestReport:
    outcomes: list[SessionOutcome]
    elapsed_s: float
    start_s: float = 0.0   # of that, starting or joining the executor (a Ray cluster)

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes)

    def summary(self) -> dict:
        return {
            "done": self.count("done"),
            "skipped": self.count("skipped"),
            "busy": self.count("busy"),
            "failed": self.count("failed"),
            "grasps": sum(o.grasps for o in self.outcomes),
            "elapsed_s": self.elapsed_s,
            "sessions": [o.__dict__ for o in self.outcomes],
        }


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


DEFAULT_PROCESSOR = "synergrasp.estimation.pipeline:process_session"


@dataclass(frozen=True)
class NamedProcessor:
    """A processor named ``module:function``, imported where it first runs (so a parent process
    that only commits never imports the heavy estimation stack)."""

    name: str

    @property
    def module(self) -> str:
        return self.name.partition(":")[0]

    def __call__(self, path: Path) -> Any:
        import importlib

        module, _, function = self.name.partition(":")
        return getattr(importlib.import_module(module), function)(path)


def _owner_alive(owner: str | None) -> bool:
    """Whether the ingest run that claimed a session (``host:pid:run``) may still be working on it."""
    parts = (owner or "").rsplit(":", 2)
    if len(parts) != 3:
        return False
    host, pid, _ = parts
    if host != socket.gethostname():
        return True  # cannot see another machine's processes: assume it is alive
    if pid == str(os.getpid()):
        return False  # an earlier run in this very process that did not finish
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError):
        return True
    return True


class _Ingester:
    def __init__(self, db: GraspDatabase, mapping: str = "kinematic", metadata: dict | None = None):
        self.db = db
        self.mapping = mapping
        self.metadata = metadata or {}
        self.owner = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:12]}"

    def claim(self, path: str, hashing: Future) -> tuple[int | None, SessionOutcome | None]:
        """(session id, None) when this process should process ``path``, else (None, outcome).

        hashing: the future of the file's sha256 (computed ahead in a thread)."""
        try:
            content_hash = hashing.result()
        except OSError as exc:
            return None, SessionOutcome(path, "failed", message=f"cannot read: {exc.strerror or exc}")
        now = utc_now()
        with self.db.transaction() as cur:
            row = cur.execute(
                "SELECT id, status, claimed_by, source_path FROM sessions WHERE content_hash = ?", (content_hash,)
            ).fetchone()
            if row is None:
                cur.execute(
                    "INSERT INTO sessions(content_hash, source_path, status, claimed_by, created_at, started_at) "
                    "VALUES (?, ?, 'processing', ?, ?, ?)",
                    (content_hash, str(path), self.owner, now, now),
                )
                return int(cur.lastrowid), None
            sid, status, owner, source = row
            if status == "done":
                same = "" if source == str(path) else f" (same content as {source})"
                return None, SessionOutcome(path, "skipped", sid, f"already in the database{same}")
            if status == "processing" and owner == self.owner:
                return None, SessionOutcome(path, "skipped", sid, "given twice in this batch")
            if status == "processing" and _owner_alive(owner):
                return None, SessionOutcome(path, "busy", sid, f"being ingested by another process ({owner})")
            cur.execute(
                "UPDATE sessions SET status = 'processing', claimed_by = ?, source_path = ?, error = NULL, "
                "started_at = ?, finished_at = NULL WHERE id = ?",
                (self.owner, str(path), now, sid),
            )
            return sid, None

    def commit(self, path: str, sid: int, kind: str, payload: Any) -> SessionOutcome:
        with self.db.transaction() as cur:
            row = cur.execute("SELECT status, claimed_by FROM sessions WHERE id = ?", (sid,)).fetchone()
            if row is None or row[1] != self.owner or row[0] != "processing":
                return SessionOutcome(path, "skipped", sid, "finished by another process meanwhile")
            if kind == "ok":
                cur.execute("SAVEPOINT result")
                try:
                    outcome = self._write(cur, path, sid, payload)
                    cur.execute("RELEASE result")
                    return outcome
                except (SynergraspError, ValueError, TypeError, KeyError, AttributeError) as exc:
                    # a malformed result fails this session only; its partial rows are undone
                    cur.execute("ROLLBACK TO result")
                    cur.execute("RELEASE result")
                    kind, payload = "error", f"bad processing result: {exc}"
            cur.execute(
                "UPDATE sessions SET status = 'failed', error = ?, finished_at = ? WHERE id = ?",
                (str(payload), utc_now(), sid),
            )
            return SessionOutcome(path, "failed", sid, str(payload))

    def _write(self, cur, path: str, sid: int, result: Any) -> SessionOutcome:
        metadata = _session_metadata(path, getattr(result, "metadata", {}) or {}, self.metadata)
        subject_id = self.db.ensure(cur, "subjects", metadata.get("subject"))
        description = metadata.get("object_description")
        if isinstance(description, str):  # MCAP metadata values are strings: a JSON object here
            try:
                description = json.loads(description)
            except json.JSONDecodeError:
                description = {"text": description}
        object_id = self.db.ensure(
            cur, "objects", metadata.get("object"),
            kind=(description or {}).get("kind"), description=description or {},
        )
        grasp_type_id = self.db.ensure(cur, "grasp_types", metadata.get("grasp_type"))
        trial = metadata.get("trial")
        cur.execute("DELETE FROM trajectories WHERE session_id = ?", (sid,))
        cur.execute("DELETE FROM grasps WHERE session_id = ?", (sid,))
        frames = self._write_trajectory(cur, sid, result.trajectory)
        grasps = 0
        calibration = getattr(result, "calibration", None)
        geometry = getattr(calibration, "geometry", None)
        # how the robot columns were made, and the subject's hand (synergies re-map other grasps with it)
        metadata["mapping"] = self.mapping
        if geometry is not None:
            metadata["hand_length"] = geometry.hand_length
        if result.grasp is not None:
            self.db.insert(cur, "grasps", _grasp_row(
                result.grasp, self.mapping, geometry, source="session", session_id=sid, subject_id=subject_id, object_id=object_id,
                grasp_type_id=grasp_type_id, trial=trial,
            ))
            grasps = 1
        task = np.asarray(result.task_frame, dtype=float).tolist() if result.task_frame is not None else None
        cur.execute(
            "UPDATE sessions SET status = 'done', error = ?, metadata = ?, subject_id = ?, object_id = ?, "
            "grasp_type_id = ?, trial = ?, frames = ?, task_frame = ?, finished_at = ? WHERE id = ?",
            (None if grasps else "no grasp instant found", json.dumps(metadata, default=str), subject_id, object_id,
             grasp_type_id, None if trial is None else str(trial), int(getattr(result, "frames", frames)),
             json.dumps(task), utc_now(), sid),
        )
        notes = [] if grasps else ["no grasp instant found"]
        if not any(metadata.get(k) for k in METADATA_KEYS):
            notes.append(f"warning: no metadata ({', '.join(METADATA_KEYS)}): give --subject/--object/--grasp-type/"
                         f"--trial or {_sidecar_path(path).name}, or fix it with synergrasp db set-meta")
        return SessionOutcome(path, "done", sid, "; ".join(notes), frames=frames, grasps=grasps)

    @staticmethod
    def _write_trajectory(cur, sid: int, trajectory: pd.DataFrame) -> int:
        missing = [c for c in ("frame", "t", *JOINT_NAMES) if c not in trajectory.columns]
        if missing:
            raise SynergraspError(f"trajectory lacks the columns {', '.join(missing)}")
        table = trajectory.reindex(columns=TRAJECTORY_COLUMNS)
        table = table.astype(object).where(pd.notna(table), None)
        rows = [(sid, *r) for r in table.itertuples(index=False, name=None)]
        cur.executemany(
            f"INSERT INTO trajectories(session_id, {', '.join(TRAJECTORY_COLUMNS)}) "
            f"VALUES ({', '.join('?' * (len(TRAJECTORY_COLUMNS) + 1))})",
            rows,
        )
        return len(rows)


def _grasp_row(grasp: Any, mapping: str = "kinematic", geometry: Any = None, **columns) -> dict:
    """A grasps-table row from a GraspInstant-like object (joints (17,), wrist_camera/wrist_task (6,)); its robot
    columns by ``mapping`` (retarget.py) with the subject's calibrated hand ``geometry`` (None: the default hand)."""
    joints = np.asarray(grasp.joints, dtype=float).reshape(17)
    row = dict(columns)
    row.update(frame_start=int(grasp.frame_start), frame_end=int(grasp.frame_end))
    row.update(zip(JOINT_NAMES, joints.tolist()))
    row.update(zip(ROBOT_COLUMNS, map_human(joints, mapping, geometry).tolist()))
    for names, values in ((WRIST_CAMERA_COLUMNS, grasp.wrist_camera), (WRIST_TASK_COLUMNS, grasp.wrist_task)):
        if values is not None:
            row.update(zip(names, np.asarray(values, dtype=float).reshape(6).tolist()))
    row.update(stability=float(grasp.stability), created_at=utc_now())
    return row


def iter_ingest(
    paths: Iterable[str | Path],
    db_path: str | Path,
    processor: Processor | None = None,
    settings: IngestSettings | None = None,
    on_start: Callable[[Any], None] | None = None,
) -> Iterator[SessionOutcome]:
    """Ingest sessions, yielding each one's outcome as it is committed (or skipped).

    on_start(executor): called once the executor runs (a Ray cluster started or joined)."""
    settings = settings or IngestSettings()
    processor = processor or NamedProcessor(DEFAULT_PROCESSOR)
    paths = [str(p) for p in paths]
    module = processor.module if isinstance(processor, NamedProcessor) else getattr(processor, "__module__", None)
    compute = ExecutorSettings(workers=settings.workers, ray=settings.ray, max_retries=settings.max_retries,
                               start_method=settings.start_method, preload=(module,) if module else ())
    hasher = ThreadPoolExecutor(1)
    # the executor first: a cluster that cannot be reached is an error before the database is touched
    with executor(compute) as pool, GraspDatabase(db_path, settings=settings.store) as db, contextlib.ExitStack() as cleanup:
        cleanup.callback(hasher.shutdown, wait=True, cancel_futures=True)
        # Hash ahead in a thread (hashlib releases the GIL) so claiming never waits on reading a file.
        pending = [(p, hasher.submit(file_sha256, p)) for p in paths]
        ingester = _Ingester(db, settings.mapping, settings.metadata)
        if on_start:
            on_start(pool)

        def start(item):
            path, hashing = item
            sid, outcome = ingester.claim(path, hashing)
            return outcome or Task((path, sid), processor, (path,))

        yield from drive(pool, pending, start, lambda token, kind, payload: ingester.commit(*token, kind, payload))


def ingest(
    paths: Iterable[str | Path],
    db_path: str | Path,
    processor: Processor | None = None,
    settings: IngestSettings | None = None,
    on_outcome: Callable[[SessionOutcome], None] | None = None,
) -> IngestReport:
    """Ingest sessions into the database at ``db_path`` (created when missing); see the module doc."""
    start = time.perf_counter()
    outcomes = []
    started: dict = {}
    for outcome in iter_ingest(paths, db_path, processor, settings, on_start=lambda pool: started.update(s=pool.start_s)):
        outcomes.append(outcome)
        if on_outcome:
            on_outcome(outcome)
    return IngestReport(outcomes, time.perf_counter() - start, started.get("s", 0.0))
