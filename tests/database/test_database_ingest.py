"""Ingest mechanics: idempotence, failures, kill-and-resume, concurrent writers, one real session."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from synergrasp.cli import main
from synergrasp.database.ingest import IngestSettings, ingest
from synergrasp.database.mapping import ROBOT_LIMITS
from synergrasp.database.schema import ROBOT_COLUMNS, TRAJECTORY_COLUMNS
from synergrasp.database.store import GraspDatabase
from synergrasp.estimation.grasp import GraspInstant
from synergrasp.estimation.handmodel import JOINT_NAMES, WRIST_NAMES

TESTS = Path(__file__).resolve().parent


@dataclass
class FakeProcessed:
    metadata: dict
    frames: int
    trajectory: pd.DataFrame
    grasp: GraspInstant | None
    task_frame: np.ndarray


def fake_processor(path: Path) -> FakeProcessed:
    """A session processor built from arrays: the 'session' is a JSON file of its truth."""
    spec = json.loads(Path(path).read_text())
    time.sleep(spec.get("sleep", 0.0))
    if spec.get("fail"):
        raise ValueError(spec["fail"])
    n = spec["frames"]
    joints = np.asarray(spec["joints"], dtype=float)
    ramp = np.linspace(0.0, 1.0, n)[:, None]
    table = pd.DataFrame(ramp * joints, columns=JOINT_NAMES)
    table.insert(0, "t", np.arange(n) / 30.0)
    table.insert(0, "frame", np.arange(n))
    for i, name in enumerate(WRIST_NAMES):
        table[name] = 0.1 * i
    table["markers_detected"] = 21
    table["residual_m"] = 0.001
    table["status"] = ["calibrating"] * 3 + ["tracking"] * (n - 3)
    wrist = np.array([0.0, 0.1, 0.5, *spec.get("rpy", [-1.5708, 0.0, 0.0])])
    grasp = GraspInstant(n - 10, n - 1, joints, wrist, wrist, 0.01)
    return FakeProcessed(spec["metadata"], n, table[TRAJECTORY_COLUMNS], grasp, np.eye(4))


def make_sessions(folder: Path, count: int, *, fail: set[int] = frozenset(), sleep: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(count):
        spec = {
            "metadata": {"subject": str(i % 2), "object": ["ball", "cylinder"][i % 2], "grasp_type": "power", "trial": str(i)},
            "frames": 20,
            "joints": rng.uniform(0.0, 1.0, 17).tolist(),
            "sleep": sleep,
            "fail": "synthetic failure" if i in fail else None,
        }
        path = folder / f"s{i:02d}.json"
        path.write_text(json.dumps(spec))
        paths.append(path)
    return paths


def statuses(db_path) -> dict:
    """source path → status, read with plain sqlite3 ({} while another process is still creating the file)."""
    with sqlite3.connect(db_path, timeout=30) as conn:
        try:
            return dict(conn.execute("SELECT source_path, status FROM sessions").fetchall())
        except sqlite3.OperationalError as exc:
            if "no such table" in str(exc):
                return {}
            raise


def test_ingest_stores_everything_and_is_idempotent(tmp_path):
    paths = make_sessions(tmp_path, 4)
    db = tmp_path / "g.sqlite"
    report = ingest(paths, db, processor=fake_processor)
    assert report.count("done") == 4 and report.count("failed") == 0
    again = ingest(paths, db, processor=fake_processor)
    assert again.count("skipped") == 4 and again.count("done") == 0
    with GraspDatabase(db, create=False) as store:
        counts = store.counts()
        grasps = store.grasps()
        traj = store.read_sql("SELECT * FROM trajectories WHERE session_id = 1 ORDER BY frame")
        journal = store.conn.execute("PRAGMA journal_mode").fetchone()[0]
    assert counts["sessions"] == 4 and counts["grasps"] == 4 and counts["trajectory_frames"] == 80
    assert journal == "wal"
    expected = json.loads(paths[0].read_text())["joints"]
    np.testing.assert_allclose(grasps.loc[0, JOINT_NAMES].to_numpy(float), expected)
    robot = grasps[ROBOT_COLUMNS].to_numpy(float)
    assert np.all(robot >= ROBOT_LIMITS[:, 0] - 1e-12) and np.all(robot <= ROBOT_LIMITS[:, 1] + 1e-12)
    assert list(traj["frame"]) == list(range(20)) and traj["status"].iloc[0] == "calibrating"
    assert set(grasps["object"]) == {"ball", "cylinder"}
    # The same content under another name is recognised by its hash.
    copy = tmp_path / "copy.json"
    copy.write_bytes(paths[0].read_bytes())
    third = ingest([copy], db, processor=fake_processor)
    assert third.outcomes[0].status == "skipped" and "same content" in third.outcomes[0].message


@pytest.mark.slow
def test_failing_session_does_not_stop_the_batch(tmp_path):
    paths = make_sessions(tmp_path, 5, fail={1, 3})
    db = tmp_path / "g.sqlite"
    report = ingest([*paths, tmp_path / "missing.mcap"], db, processor=fake_processor,
                    settings=IngestSettings(workers=2))
    assert report.count("done") == 3 and report.count("failed") == 3
    with GraspDatabase(db, create=False) as store:
        failed = store.sessions("failed")
    assert len(failed) == 2 and all("synthetic failure" in e for e in failed["error"])
    assert any("cannot read" in o.message for o in report.outcomes)
    # Failed sessions are not finished: a rerun retries them (here the cause has gone away).
    rerun = ingest(paths, db, processor=lenient_processor)
    assert rerun.count("done") == 2 and rerun.count("skipped") == 3
    assert set(statuses(db).values()) == {"done"}


def lenient_processor(path: Path) -> FakeProcessed:
    spec = json.loads(Path(path).read_text())
    spec["fail"] = None
    copy = Path(path).with_suffix(".lenient")
    copy.write_text(json.dumps(spec))
    return fake_processor(copy)


def _ingest_script(db: Path, paths: list[Path], workers: int) -> list[str]:
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]);"
        "from test_database_ingest import fake_processor;"
        "from synergrasp.database.ingest import IngestSettings, ingest;"
        "r = ingest(sys.argv[4:], sys.argv[2], processor=fake_processor,"
        " settings=IngestSettings(workers=int(sys.argv[3])));"
        "print(r.count('done'), r.count('busy'), r.count('skipped'))"
    )
    return [sys.executable, "-c", code, str(TESTS), str(db), str(workers), *map(str, paths)]


@pytest.mark.slow
def test_kill_and_resume(tmp_path):
    paths = make_sessions(tmp_path, 8, sleep=0.25)
    db = tmp_path / "g.sqlite"
    proc = subprocess.Popen(_ingest_script(db, paths, 2), start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        time.sleep(0.05)
        if db.exists() and "done" in statuses(db).values():
            break
    os.killpg(proc.pid, signal.SIGKILL)  # the ingest and its workers, mid-batch
    proc.wait()
    before = statuses(db)
    assert "processing" in before.values() and sum(v == "done" for v in before.values()) < 8
    report = ingest(paths, db, processor=fake_processor)
    after = statuses(db)
    assert set(after.values()) == {"done"} and len(after) == 8
    assert report.count("skipped") == sum(s == "done" for s in before.values())
    with GraspDatabase(db, create=False) as store:
        counts = store.counts()
        frames = store.read_sql("SELECT session_id, count(*) AS n FROM trajectories GROUP BY session_id")
    assert counts["grasps"] == 8 and set(frames["n"]) == {20}


@pytest.mark.slow
def test_two_concurrent_writers_lose_nothing(tmp_path):
    paths = make_sessions(tmp_path, 10, sleep=0.05)
    db = tmp_path / "g.sqlite"
    procs = [subprocess.Popen(_ingest_script(db, paths, 1), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    results = [p.communicate(timeout=120) for p in procs]
    for (out, err), p in zip(results, procs):
        assert p.returncode == 0, err
        assert "locked" not in err
    done = sum(int(out.split()[0]) for out, _ in results)
    assert done == 10  # each session was processed by exactly one of the two
    after = statuses(db)
    assert len(after) == 10 and set(after.values()) == {"done"}
    with GraspDatabase(db, create=False) as store:
        assert store.counts()["grasps"] == 10


def test_ingest_cli_summary(tmp_path, capsys):
    paths = make_sessions(tmp_path, 2)
    db = tmp_path / "g.sqlite"
    ingest(paths, db, processor=fake_processor)
    assert main(["db", "info", "--db", str(db), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["sessions"] == 2 and info["grasps"] == 2 and info["synergy_sets"] == 0
    assert main(["db", "list", "--db", str(db), "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [row["status"] for row in listed["rows"]] == ["done", "done"]
    assert main(["db", "list", "grasps", "--db", str(db), "--where", "object=ball", "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["rows"]) == 1
    out = tmp_path / "export"
    assert main(["db", "export", "--db", str(db), "-o", str(out), "--json"]) == 0
    capsys.readouterr()
    assert len(pd.read_parquet(out / "grasps.parquet")) == 2
    assert len(pd.read_csv(out / "trajectories.csv")) == 40


def test_ingest_cli_records_a_bad_session_and_exits_1(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    db = tmp_path / "g.sqlite"
    assert main(["ingest", str(junk), "--db", str(db), "--json"]) == 1
    captured = capsys.readouterr()
    assert json.loads(captured.out)["failed"] == 1 and "1 of 1 sessions failed" in captured.err
    with GraspDatabase(db, create=False) as store:
        failed = store.sessions("failed")
    assert len(failed) == 1 and failed.loc[0, "error"]


@pytest.mark.slow
def test_end_to_end_ingest_of_a_generated_session(tmp_path):
    try:
        from synergrasp.datasets.generator import SessionSpec, generate_session
        from synergrasp.estimation.pipeline import process_session  # noqa: F401
    except ImportError as exc:
        pytest.skip(f"the generator or the estimation pipeline is not available yet ({exc})")
    session = generate_session(SessionSpec(subject=1, object="ball", grasp_type="power", trial=1, seed=3), tmp_path)
    db = tmp_path / "g.sqlite"
    assert main(["ingest", str(session.mcap), "--db", str(db)]) == 0
    with GraspDatabase(db, create=False) as store:
        sessions = store.sessions()
        grasps = store.grasps()
    assert list(sessions["status"]) == ["done"], sessions["error"].tolist()
    assert len(grasps) == 1 and grasps.loc[0, "object"] == "ball"
    assert grasps.loc[0, "subject"] == "1" and grasps.loc[0, "grasp_type"] == "power"
    joints = grasps.loc[0, JOINT_NAMES].to_numpy(float)
    assert np.all(np.isfinite(joints))
    robot = grasps.loc[0, ROBOT_COLUMNS].to_numpy(float)
    assert np.all(robot >= ROBOT_LIMITS[:, 0] - 1e-12) and np.all(robot <= ROBOT_LIMITS[:, 1] + 1e-12)
    assert np.all(np.isfinite(grasps.loc[0, ["wrist_task_roll", "wrist_task_pitch", "wrist_task_yaw"]].to_numpy(float)))
    assert sessions.loc[0, "frames"] == len(pd.read_parquet(session.truth))
    assert main(["ingest", str(session.mcap), "--db", str(db)]) == 0
    with GraspDatabase(db, create=False) as store:
        assert store.counts()["sessions"] == 1


def interrupting_processor(path: Path) -> FakeProcessed:
    if Path(path).name == "s01.json":
        raise KeyboardInterrupt  # as a user's Ctrl-C mid-session
    return fake_processor(path)


def test_an_interrupted_run_in_the_same_process_is_redone(tmp_path):
    paths = make_sessions(tmp_path, 3)
    db = tmp_path / "g.sqlite"
    with pytest.raises(KeyboardInterrupt):
        ingest(paths, db, processor=interrupting_processor)
    assert sorted(statuses(db).values()) == ["done", "processing"]
    report = ingest(paths, db, processor=fake_processor)
    assert report.count("done") == 2 and report.count("skipped") == 1
    assert set(statuses(db).values()) == {"done"}
