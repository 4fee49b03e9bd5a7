"""The grasp set: objects × synergy sets × seeds → plans, executed on the simulated robot, in the database.

Every (object, synergy set, seed, settings) is one row of the ``plans`` table (database/schema.py)
and one task. Its life follows ingest's sessions (database/ingest.py):

1. *claim* (one short transaction, in the driver): a new key is inserted as ``processing`` and
   owned by this run; ``done`` is skipped; ``failed`` is skipped unless ``retry_failed``;
   ``processing`` by a live run (a concurrent generate) is left to it, by a dead one (a run killed
   with ``kill -9``) claimed again;
2. *compute* (a worker: :func:`plan_task`): synthesis.plan, then robot.execute unless
   ``execute=False``; the worker never touches the database;
3. *commit* (one transaction, in the driver): the plan and its report with status ``done``, or
   ``failed`` with the one-line reason (a mesh that does not load, an unreachable pose).

So a run is idempotent and resumable, and two runs on one database share the work.

Objects are catalogue names, mesh files (identified by the sha256 of their content, read by
each worker from their path: a path every node of a cluster sees) or folders of meshes. Synergy
sets are files or the ids of the database's ``synergy_sets`` (identified by the sha256 of their
canonical JSON, sent to the workers once). ``held`` is the report's own: lifted and passed the
disturbance test (docs/conventions.md); it stays null for a report without a ``disturbance`` record
(a kinematic execution runs no such test).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import socket
import time
import uuid
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterator

import synergrasp
from synergrasp.atomic import json_default
from synergrasp.database.ingest import _owner_alive, file_sha256
from synergrasp.database.store import GraspDatabase, StoreSettings, utc_now
from synergrasp.errors import SynergraspError, SynthesisError
from synergrasp.executors import ExecutorSettings, Task, drive, executor
from synergrasp.synergies import Synergies
from synergrasp.synthesis.objects import CATALOGUE, MESH_SUFFIXES


#: What a forkserver imports once for the workers it forks.
PRELOAD = ("synergrasp.generate", "synergrasp.synthesis.planner", "synergrasp.robot.execute")


@dataclass(frozen=True)
class ObjectSpec:
    """An object of the grasp set: a catalogue name, or a mesh file and the sha256 of its content."""

    name: str
    kind: str                   # catalogue | mesh
    path: str | None = None
    sha256: str | None = None

    @property
    def key(self) -> str:
        return self.name if self.kind == "catalogue" else f"sha256:{self.sha256}"


@dataclass(frozen=True)
class SynergySpec:
    """A synergy set of the grasp set: its key (sha256 of its canonical JSON), where it came from
    (a file, ``db:ID`` or ``default``), its database id when it has one, and its data."""

    key: str
    source: str
    set_id: int | None
    data: dict = field(hash=False, compare=False)


@dataclass(frozen=True)
class GenerateSettings:
    """seeds: seeds 0 … seeds − 1 of every (object, synergy set); iterations: annealing iterations;
    execute: run each plan on the simulated robot; retry_failed: claim failed rows again."""

    seeds: int = 10
    iterations: int = 1000
    execute: bool = True
    retry_failed: bool = False
    compute: ExecutorSettings = field(default_factory=lambda: ExecutorSettings(preload=PRELOAD))
    store: StoreSettings = field(default_factory=StoreSettings)

    def __post_init__(self):
        if self.seeds < 1:
            raise SynergraspError("--seeds must be at least 1")
        if self.iterations < 1:
            raise SynergraspError("--iterations must be at least 1")


@dataclass
class PlanOutcome:
    """What happened to one (object, synergy set, seed): done, skipped, busy or failed."""

    object: str
    synergies: str
    seed: int
    status: str
    plan_id: int | None = None
    message: str = ""
    quality: float | None = None
    lifted: bool | None = None
    held: bool | None = None


def resolve_objects(items: list[str]) -> list[ObjectSpec]:
    """Catalogue names, mesh files and folders of meshes → object specs (a mesh's file is hashed,
    not loaded: a mesh that does not load fails its own tasks, not the run)."""
    specs: dict[str, ObjectSpec] = {}

    def mesh(path: Path) -> ObjectSpec:
        return ObjectSpec(path.stem, "mesh", str(path.resolve()), file_sha256(path))

    for item in (i.strip() for i in items):
        if not item:
            continue
        path = Path(item)
        if item in CATALOGUE:
            found = [ObjectSpec(item, "catalogue")]
        elif path.is_dir():
            found = [mesh(p) for p in sorted(path.iterdir()) if p.is_file() and p.suffix.lower() in MESH_SUFFIXES]
            if not found:
                raise SynthesisError(f"{item}: a folder without meshes ({', '.join(MESH_SUFFIXES)})")
        elif path.suffix.lower() in MESH_SUFFIXES:
            if not path.is_file():
                raise SynthesisError(f"{item}: no such mesh file")
            found = [mesh(path)]
        else:
            raise SynthesisError(f"unknown object {item!r}: not in the catalogue ({', '.join(CATALOGUE)}), "
                                 f"not a mesh file ({', '.join(MESH_SUFFIXES)}) nor a folder of meshes")
        for spec in found:
            specs.setdefault(spec.key, spec)
    if not specs:
        raise SynthesisError("--objects names no object")
    return list(specs.values())


def synergy_key(data: dict) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=json_default).encode()).hexdigest()


def resolve_synergies(items: list[str] | None, db_path: str | Path) -> list[SynergySpec]:
    """Synergies files and database set ids (checked for this hand) → synergy specs; none given:
    the package's default set, as ``synthesize`` uses."""
    from synergrasp.synthesis.planner import DEFAULT_SYNERGIES, load_synergies, usable_synergies

    items = [i.strip() for i in (items or []) if i.strip()] or [None]
    specs: dict[str, SynergySpec] = {}
    for item in items:
        if item is not None and item.isdigit() and not Path(item).is_file():
            if not Path(db_path).is_file():
                raise SynergraspError(f"synergy set {item}: the database {db_path} does not exist yet")
            with GraspDatabase(db_path, create=False) as db:
                syn = usable_synergies(Synergies.from_dict(db.synergy_set(int(item))))
            source, set_id = f"db:{item}", int(item)
        else:
            syn = load_synergies(item)
            source = "default" if item is None else str(Path(item).resolve())
            set_id = None
            if item is None:
                source = f"default ({DEFAULT_SYNERGIES.name})"
        data = syn.to_dict()
        key = synergy_key(data)
        specs.setdefault(key, SynergySpec(key, source, set_id, data))
    return list(specs.values())


def _task_settings(settings: GenerateSettings) -> dict:
    """Every setting that shapes a row, but the random seed (what the settings hash covers)."""
    from synergrasp.robot.execute import ExecuteSettings
    from synergrasp.synthesis.planner import PlannerSettings

    planner = {k: v for k, v in PlannerSettings.flat(iterations=settings.iterations).record().items() if k != "seed"}
    return {"planner": planner, "execute": asdict(ExecuteSettings()) if settings.execute else None}


def settings_hash(record: dict) -> str:
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=json_default).encode()).hexdigest()[:16]


# -- worker side -------------------------------------------------------------------------------

@functools.lru_cache(maxsize=8)
def _scene(obj: ObjectSpec):
    """The object's scene, loaded once per worker process (a mesh read from its path and checked
    against the hash the driver took)."""
    from synergrasp.synthesis.objects import catalogue_scene, mesh_scene

    if obj.kind == "catalogue":
        return catalogue_scene(obj.name)
    if file_sha256(obj.path) != obj.sha256:
        raise SynthesisError(f"{obj.path}: the mesh changed since the run started (its sha256 differs)")
    return mesh_scene(obj.path)


def plan_task(obj: ObjectSpec, synergies: dict, seed: int, iterations: int, execute: bool) -> dict:
    """One plan (a GraspPlan) and its execution (an ExecutionReport without the simulation's log):
    what a worker computes for one row. Single-threaded BLAS, so that the plans are the same bit for
    bit whatever executor and worker computes them."""
    from threadpoolctl import threadpool_limits

    from synergrasp.synthesis.planner import PlannerSettings, plan, usable_synergies

    t0 = time.perf_counter()
    with threadpool_limits(limits=1, user_api="blas"):   # the plan carries its warnings
        scene = _scene(obj)
        result = plan(scene, usable_synergies(Synergies.from_dict(synergies)), PlannerSettings.flat(iterations=iterations, seed=seed))
        t1 = time.perf_counter()
        report = None
        if execute:
            from synergrasp.robot.execute import execute as run

            report = replace(run(result), motion=None, log=None)  # the arrays stay in the worker
    return {"plan": result, "execution": report, "plan_s": t1 - t0,
            "execute_s": time.perf_counter() - t1 if execute else None,
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


# -- driver side -------------------------------------------------------------------------------

def _held(report) -> tuple[bool | None, dict | None, bool | None]:
    """(lifted, disturbance record, held) of an ExecutionReport (None: not executed)."""
    if report is None:
        return None, None, None
    held = None if report.disturbance is None else bool(report.held)
    return bool(report.lifted), report.disturbance, held


class _Generator:
    def __init__(self, db: GraspDatabase, settings: GenerateSettings, executor_name: str):
        self.db, self.settings = db, settings
        self.owner = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:12]}"
        self.record = _task_settings(settings)
        self.hash = settings_hash(self.record)
        self.provenance = {"synergrasp": synergrasp.__version__, "python": platform.python_version(),
                           "executor": executor_name, "driver": self.owner}

    def claim(self, obj: ObjectSpec, syn: SynergySpec, seed: int) -> tuple[int | None, PlanOutcome | None]:
        """(row id, None) when this run should compute the row, else (None, its outcome)."""
        now = utc_now()
        label = (obj.name, syn.source, seed)
        with self.db.transaction() as cur:
            row = cur.execute(
                "SELECT id, status, claimed_by, error FROM plans WHERE object_key = ? AND synergy_key = ? AND seed = ? "
                "AND settings_hash = ?", (obj.key, syn.key, seed, self.hash)).fetchone()
            if row is None:
                set_id = syn.set_id
                if set_id is not None and cur.execute("SELECT 1 FROM synergy_sets WHERE id = ?", (set_id,)).fetchone() is None:
                    set_id = None  # a set of another database given by id: its key still names it
                cur.execute(
                    "INSERT INTO plans(object_key, object, object_kind, object_path, object_sha256, synergy_key, "
                    "synergy_source, synergy_set_id, seed, settings_hash, settings, status, claimed_by, attempts, "
                    "created_at, started_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'processing', ?, 1, ?, ?)",
                    (obj.key, obj.name, obj.kind, obj.path, obj.sha256, syn.key, syn.source, set_id, seed, self.hash,
                     json.dumps(self.record, default=json_default), self.owner, now, now))
                return int(cur.lastrowid), None
            pid, status, owner, error = row
            if status == "done":
                return None, PlanOutcome(*label, "skipped", pid, "already in the database")
            if status == "failed" and not self.settings.retry_failed:
                return None, PlanOutcome(*label, "skipped", pid, f"failed before ({error}); --retry-failed retries it")
            if status == "processing" and owner == self.owner:
                return None, PlanOutcome(*label, "skipped", pid, "given twice in this run")
            if status == "processing" and _owner_alive(owner):
                return None, PlanOutcome(*label, "busy", pid, f"being computed by another run ({owner})")
            cur.execute("UPDATE plans SET status = 'processing', claimed_by = ?, error = NULL, attempts = attempts + 1, "
                        "started_at = ?, finished_at = NULL WHERE id = ?", (self.owner, now, pid))
            return pid, None

    def commit(self, token: tuple, kind: str, payload: Any) -> PlanOutcome:
        pid, obj, syn, seed = token
        label = (obj.name, syn.source, seed)
        with self.db.transaction() as cur:
            row = cur.execute("SELECT status, claimed_by FROM plans WHERE id = ?", (pid,)).fetchone()
            if row is None or row[0] != "processing" or row[1] != self.owner:
                return PlanOutcome(*label, "skipped", pid, "finished by another run meanwhile")
            if kind == "ok":
                try:
                    return self._write(cur, pid, label, payload)
                except (AttributeError, KeyError, TypeError, ValueError) as exc:  # a malformed result fails this row only
                    payload = f"bad result: {type(exc).__name__}: {exc}"
            message = str(payload).strip().splitlines()[0] if str(payload).strip() else "failed"
            cur.execute("UPDATE plans SET status = 'failed', error = ?, finished_at = ? WHERE id = ?",
                        (message, utc_now(), pid))
            return PlanOutcome(*label, "failed", pid, message)

    def _write(self, cur, pid: int, label: tuple, result: dict) -> PlanOutcome:
        plan, report = result["plan"], result["execution"]
        lifted, disturbance, held = _held(report)
        timings = {"plan_s": result["plan_s"], "execute_s": result["execute_s"], "plan": plan.timings or {},
                   "execution": None if report is None else report.timings}
        provenance = {**self.provenance, "worker": result.get("worker")}
        cur.execute(
            "UPDATE plans SET status = 'done', error = NULL, plan = ?, execution = ?, quality = ?, epsilon = ?, "
            "collision_free = ?, contacts = ?, grasp_type = ?, holds = ?, executed = ?, lifted = ?, held = ?, "
            "disturbance = ?, plan_s = ?, execute_s = ?, timings = ?, provenance = ?, finished_at = ? WHERE id = ?",
            (json.dumps(plan.to_dict(), default=json_default),
             None if report is None else json.dumps(report.to_dict(), default=json_default),
             plan.quality, plan.epsilon, int(bool(plan.collision_free)), plan.contacts, plan.grasp_type,
             int(bool(plan.selection.get("holds"))), int(report is not None),
             None if lifted is None else int(lifted), None if held is None else int(held),
             None if disturbance is None else json.dumps(disturbance, default=json_default),
             float(result["plan_s"]), result["execute_s"], json.dumps(timings, default=json_default),
             json.dumps(provenance), utc_now(), pid))
        return PlanOutcome(*label, "done", pid, "", plan.quality, lifted, held)


def iter_generate(objects: list[ObjectSpec], synergies: list[SynergySpec], db_path: str | Path,
                  settings: GenerateSettings | None = None, task: Callable = plan_task,
                  on_start: Callable[[Any], None] | None = None) -> Iterator[PlanOutcome]:
    """Generate the grasp set, yielding each row's outcome as it is committed (or skipped).

    task: the worker function (``plan_task``'s signature); on_start(executor): called once the
    executor runs (a cluster started or joined), before the first claim."""
    settings = settings or GenerateSettings()
    keys = [(o, s, seed) for o in objects for s in synergies for seed in range(settings.seeds)]
    # the executor first: a cluster that cannot be reached is an error before the database is touched
    with executor(settings.compute) as pool, GraspDatabase(db_path, settings=settings.store) as db:
        if on_start:
            on_start(pool)
        gen = _Generator(db, settings, pool.name)
        shared = {s.key: pool.share(s.data) for s in synergies}

        def start(key):
            obj, syn, seed = key
            pid, outcome = gen.claim(obj, syn, seed)
            return outcome or Task((pid, obj, syn, seed), task, (obj, shared[syn.key], seed, settings.iterations,
                                                                 settings.execute))

        yield from drive(pool, keys, start, gen.commit)


@dataclass
class GenerateReport:
    outcomes: list[PlanOutcome]
    elapsed_s: float
    start_s: float = 0.0

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes)

    def summary(self) -> dict:
        done = self.count("done")
        executed = [o for o in self.outcomes if o.status == "done" and o.lifted is not None]
        return {
            "done": done, "skipped": self.count("skipped"), "busy": self.count("busy"), "failed": self.count("failed"),
            "lifted": sum(bool(o.lifted) for o in executed) if executed else None,
            "held": sum(bool(o.held) for o in executed) if any(o.held is not None for o in executed) else None,
            "elapsed_s": self.elapsed_s, "executor_start_s": self.start_s,
            "plans_per_min": 60.0 * done / self.elapsed_s if self.elapsed_s > 0 else None,
            "plans": [o.__dict__ for o in self.outcomes],
        }


def generate(objects: list[ObjectSpec], synergies: list[SynergySpec], db_path: str | Path,
             settings: GenerateSettings | None = None, task: Callable = plan_task,
             on_outcome: Callable[[PlanOutcome], None] | None = None) -> GenerateReport:
    """Generate the grasp set into the database at ``db_path`` (created when missing); see the module doc."""
    start = time.perf_counter()
    started: dict = {}

    def on_start(pool):
        started["s"] = pool.start_s

    outcomes = []
    for outcome in iter_generate(objects, synergies, db_path, settings, task, on_start):
        outcomes.append(outcome)
        if on_outcome:
            on_outcome(outcome)
    return GenerateReport(outcomes, time.perf_counter() - start, started.get("s", 0.0))
