"""Ingest and generate on an embedded Ray (num_cpus=2): the same rows as the local path, retried
tasks, and no Ray process left behind by a driver killed with SIGKILL. Loopback only."""

from __future__ import annotations

import contextlib
import functools
import json
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest

from synergrasp.cli import main
from synergrasp.database.ingest import IngestSettings, ingest
from synergrasp.executors import ExecutorSettings
from synergrasp.generate import GenerateSettings, generate, resolve_objects, resolve_synergies
from synergrasp.raycluster import RaySettings
from synergrasp.reaper import _descendants, _processes

pytest.importorskip("ray")

TESTS = Path(__file__).resolve().parent
RAY = RaySettings("local", num_cpus=2)


def _sessions(folder: Path) -> list[Path]:
    from synergrasp.datasets.generator import GeneratorSettings, SessionSpec, generate_session

    small = GeneratorSettings(width=320, height=240, calibration_s=1.0, reach_s=0.7, close_s=0.3, hold_s=0.6)
    return [generate_session(SessionSpec(subject=1, object=o, grasp_type="power", trial=i, seed=10 + i), folder, small).mcap
            for i, o in enumerate(["ball", "cylinder", "ball"])]


def _table(db: Path, query: str) -> pd.DataFrame:
    with sqlite3.connect(db) as conn:
        return pd.read_sql_query(query, conn)


def _plans(db: Path) -> list[tuple]:
    out = []
    for r in _table(db, "SELECT object, seed, status, quality, plan FROM plans ORDER BY object, seed").itertuples():
        plan = json.loads(r.plan)
        plan.pop("timings")  # wall clock
        out.append((r.object, r.seed, r.status, r.quality, json.dumps(plan, sort_keys=True)))
    return out


@pytest.mark.slow
def test_ray_ingests_and_generates_the_same_rows_as_the_local_path(tmp_path, monkeypatch):
    # the Ray workers import the test's task (dying_task) from here
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    sys.path.insert(0, str(TESTS))
    from test_generate import FAST, dying_task

    paths = _sessions(tmp_path)
    local, ray = tmp_path / "local.sqlite", tmp_path / "ray.sqlite"
    assert ingest(paths, local).count("done") == 3
    assert ingest(paths, ray, settings=IngestSettings(ray=RAY)).count("done") == 3
    sessions = "SELECT content_hash, status, error, metadata, frames, task_frame FROM sessions ORDER BY content_hash"
    pd.testing.assert_frame_equal(_table(local, sessions), _table(ray, sessions))
    grasps = ("SELECT g.*, o.name AS object, sub.name AS subject FROM grasps g JOIN sessions s ON s.id = g.session_id "
              "JOIN objects o ON o.id = g.object_id JOIN subjects sub ON sub.id = g.subject_id ORDER BY s.content_hash")
    ids = ["id", "session_id", "subject_id", "object_id", "grasp_type_id", "created_at"]  # in the order of commits
    pd.testing.assert_frame_equal(_table(local, grasps).drop(columns=ids), _table(ray, grasps).drop(columns=ids))
    frames = "SELECT s.content_hash, t.* FROM trajectories t JOIN sessions s ON s.id = t.session_id ORDER BY s.content_hash, frame"
    pd.testing.assert_frame_equal(_table(local, frames).drop(columns=["session_id"]),
                                  _table(ray, frames).drop(columns=["session_id"]))

    objects, sets = resolve_objects(["ball", "cylinder"]), resolve_synergies(None, local)
    assert generate(objects, sets, local, GenerateSettings(seeds=3, **FAST)).count("done") == 6
    # on Ray, the worker running seed 1 of each object dies once: Ray runs the task again
    report = generate(objects, sets, ray, GenerateSettings(seeds=3, compute=ExecutorSettings(ray=RAY), **FAST),
                      task=functools.partial(dying_task, str(tmp_path)))
    assert report.count("done") == 6 and len(report.outcomes) == 6 and report.start_s > 0
    assert (tmp_path / "died-ball-1").exists() and (tmp_path / "died-cylinder-1").exists()
    assert _plans(local) == _plans(ray)  # bit for bit, but the wall-clock timings
    provenance = json.loads(_table(ray, "SELECT provenance FROM plans LIMIT 1")["provenance"][0])
    assert provenance["executor"] == "ray"


def _alive(seen: dict[int, str]) -> list[int]:
    table = _processes()
    return [pid for pid, start in seen.items() if table.get(pid, (0, None))[1] == start]


@pytest.mark.slow
def test_a_killed_driver_leaves_no_ray_process(tmp_path):
    db = tmp_path / "g.sqlite"
    command = [sys.executable, "-m", "synergrasp", "generate", "--objects", "ball,cylinder", "--seeds", "40", "--db",
               str(db), "--no-execute", "--iterations", "200", "--ray", "local", "--workers", "2"]
    proc = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 180
    done = 0
    while time.monotonic() < deadline and proc.poll() is None and done < 2:
        time.sleep(0.2)
        if db.exists():
            try:
                done = int(_table(db, "SELECT count(*) AS n FROM plans WHERE status = 'done'")["n"][0])
            except (pd.errors.DatabaseError, sqlite3.OperationalError):
                done = 0
    assert proc.poll() is None, "generate ended before it could be killed"
    seen = _descendants(proc.pid, _processes())
    names = {Path(f"/proc/{pid}/comm").read_text().strip() for pid in seen if Path(f"/proc/{pid}/comm").exists()}
    assert any("raylet" in n or "gcs" in n for n in names), names  # Ray runs under the driver
    os.kill(proc.pid, signal.SIGKILL)  # the driver alone: its finally never runs
    proc.wait()
    deadline = time.monotonic() + 30
    while _alive(seen) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = _alive(seen)
    for pid in left:  # do not leave them to the next test
        os.kill(pid, signal.SIGKILL)
    assert not left, f"left behind: {left}"


def _started_by(folder: Path) -> list[int]:
    """Processes whose command line or open files name ``folder`` (a cluster's own temp dir): its
    nodes'. Ray's agents retitle themselves (``ray::DashboardAgent``), so their command line no
    longer names it; their log files, open in the folder, still do. Not this process (the driver)."""
    found = []
    for pid in set(_processes()) - {os.getpid()}:
        try:
            names = [Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")]
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                with contextlib.suppress(OSError):
                    names.append(os.readlink(fd))
        except OSError:
            continue
        if any(str(folder) in n for n in names):
            found.append(pid)
    return found


@pytest.mark.slow
def test_generate_joins_a_cluster_started_with_ray_start(tmp_path, monkeypatch):
    """The README's cluster lines on loopback: a head from ``ray start --head`` and one more node
    from ``ray start --address``; ``generate --ray HOST:PORT`` and ``--ray auto`` (RAY_ADDRESS) use them."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    temp = Path(tempfile.mkdtemp(prefix="sgray", dir="/tmp"))  # short: Ray's socket paths must stay < 108 chars
    ray_cli = str(Path(sys.executable).with_name("ray"))
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    try:
        subprocess.run([ray_cli, "start", "--head", f"--port={port}", "--num-cpus=1", "--disable-usage-stats",
                        "--include-dashboard=false", f"--temp-dir={temp}"], env=env, check=True, timeout=120, capture_output=True)
        address = (temp / "ray_current_cluster").read_text().strip()
        subprocess.run([ray_cli, "start", f"--address={address}", "--num-cpus=1", "--disable-usage-stats"],
                       env=env, check=True, timeout=120, capture_output=True)
        db = tmp_path / "g.sqlite"
        # a loaded machine (this suite on 2 cores) may take longer than the default 10 s to join
        flags = ["--db", str(db), "--no-execute", "--iterations", "200", "--json", "--connect-timeout", "90"]
        assert main(["generate", "--objects", "ball", "--seeds", "2", "--ray", address, *flags]) == 0
        monkeypatch.setenv("RAY_ADDRESS", address)
        assert main(["generate", "--objects", "ball,cylinder", "--seeds", "2", "--ray", "auto", *flags]) == 0
        table = _table(db, "SELECT object, seed, status, provenance FROM plans ORDER BY object, seed")
        assert list(zip(table["object"], table["seed"], table["status"])) == [
            ("ball", 0, "done"), ("ball", 1, "done"), ("cylinder", 0, "done"), ("cylinder", 1, "done")]
        assert {json.loads(p)["executor"] for p in table["provenance"]} == {"ray"}
    finally:
        for sig in (signal.SIGTERM, signal.SIGKILL):  # this cluster's processes only, never `ray stop`
            for pid in _started_by(temp):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, sig)
            time.sleep(2)
        shutil.rmtree(temp, ignore_errors=True)
    assert not _started_by(temp)
