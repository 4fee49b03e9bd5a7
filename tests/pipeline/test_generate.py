"""generate: the plans table, idempotence and resumption, failures, concurrent runs, worker deaths."""

from __future__ import annotations

import functools
import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from synergrasp.cli import main
from synergrasp.database.plans_summary import _miss_reason
from synergrasp.database.schema import MIGRATIONS
from synergrasp.database.store import GraspDatabase
from synergrasp.errors import SynthesisError
from synergrasp.executors import ExecutorSettings
from synergrasp.generate import (GenerateSettings, generate, plan_task, resolve_objects, resolve_synergies)

TESTS = Path(__file__).resolve().parent
#: A small grasp set: a few hundred annealing iterations, plans only (tenths of a second each).
FAST = dict(iterations=200, execute=False)


def rows(db) -> pd.DataFrame:
    with sqlite3.connect(db, timeout=30) as conn:
        try:
            return pd.read_sql_query("SELECT * FROM plans ORDER BY object, seed", conn)
        except pd.errors.DatabaseError as exc:
            if "no such table" in str(exc):
                return pd.DataFrame(columns=["status", "seed", "object"])
            raise


def comparable(table: pd.DataFrame) -> list[tuple]:
    """(object, seed, status, plan without its wall-clock timings) of each row."""
    out = []
    for r in table.itertuples():
        plan = json.loads(r.plan) if isinstance(r.plan, str) else None
        if plan:
            plan.pop("timings")
        out.append((r.object, r.seed, r.status, json.dumps(plan, sort_keys=True)))
    return sorted(out)


# The flag folder is bound with functools.partial: workers forked by a forkserver that an earlier
# test started do not see this test's environment.
def flaky_task(flags, obj, synergies, seed, iterations, execute):
    """plan_task that fails with a recorded reason while the flag file of its seed exists."""
    flag = Path(flags) / f"fail-{obj.name}-{seed}"
    if flag.exists():
        raise SynthesisError(f"flag {flag.name} is set")
    return plan_task(obj, synergies, seed, iterations, execute)


def dying_task(flags, obj, synergies, seed, iterations, execute):
    """plan_task whose worker process dies (os._exit) the first time it runs seed 1."""
    mark = Path(flags) / f"died-{obj.name}-{seed}"
    if seed == 1 and not mark.exists():
        mark.write_text(str(os.getpid()))
        os._exit(9)
    return plan_task(obj, synergies, seed, iterations, execute)


def slow_task(obj, synergies, seed, iterations, execute):
    time.sleep(0.3)
    return plan_task(obj, synergies, seed, iterations, execute)


def test_generate_stores_each_plan_once_and_skips_it_after(tmp_path):
    db = tmp_path / "g.sqlite"
    objects, sets = resolve_objects(["ball", "cylinder", "ball"]), resolve_synergies(None, db)
    assert [o.name for o in objects] == ["ball", "cylinder"] and len(sets) == 1
    report = generate(objects, sets, db, GenerateSettings(seeds=2, **FAST))
    assert report.count("done") == 4 and report.count("failed") == 0
    table = rows(db)
    assert list(zip(table["object"], table["seed"])) == [("ball", 0), ("ball", 1), ("cylinder", 0), ("cylinder", 1)]
    plan = json.loads(table["plan"][0])
    assert plan["format"] == "synergrasp.plan/1" and plan["seed"] == 0
    assert table["quality"][0] == plan["quality"] and table["epsilon"][0] == plan["epsilon"]
    assert table["executed"].eq(0).all() and table["lifted"].isna().all() and table["held"].isna().all()
    assert table["settings_hash"].nunique() == 1 and (table["plan_s"] > 0).all()
    assert json.loads(table["provenance"][0])["executor"] == "in-process"
    again = generate(objects, sets, db, GenerateSettings(seeds=3, **FAST))
    assert again.count("skipped") == 4 and again.count("done") == 2  # only seed 2 of each
    assert len(rows(db)) == 6
    # other settings are other rows
    generate(objects[:1], sets, db, GenerateSettings(seeds=1, iterations=150, execute=False))
    assert len(rows(db)) == 7 and rows(db)["settings_hash"].nunique() == 2


def test_plans_export_is_one_flat_table(tmp_path):
    db, out = tmp_path / "g.sqlite", tmp_path / "plans.parquet"
    assert main(["generate", "--objects", "ball", "--seeds", "2", "--db", str(db), "--no-execute", "--iterations", "200"]) == 0
    assert main(["db", "export", "--db", str(db), "--plans", "-o", str(out)]) == 0
    table = pd.read_parquet(out)
    assert len(table) == 2 and list(table["seed"]) == [0, 1]
    stored = rows(db)
    plan = json.loads(stored["plan"][1])
    assert table["wrist_x"][1] == plan["wrist_world"]["xyz"][0] and table["amplitude_1"][1] == plan["amplitudes"][1]
    assert table["closed_index_mcp"][1] == plan["closed"]["index_mcp"]
    numeric = table.drop(columns=[c for c in table if table[c].dtype == object or str(table[c].dtype).startswith("str")])
    assert {"quality", "epsilon", "wrist_yaw", "preshape_thumb_abd", "lifted"} <= set(numeric.columns)


def test_a_failure_is_recorded_kept_and_retried_on_request(tmp_path):
    flaky = functools.partial(flaky_task, str(tmp_path))
    db = tmp_path / "g.sqlite"
    objects, sets = resolve_objects(["ball"]), resolve_synergies(None, db)
    (tmp_path / "fail-ball-1").write_text("")
    report = generate(objects, sets, db, GenerateSettings(seeds=3, **FAST), task=flaky)
    assert report.count("done") == 2 and report.count("failed") == 1
    failed = rows(db).query("status == 'failed'")
    assert list(failed["error"]) == ["flag fail-ball-1 is set"] and failed["plan"].isna().all()
    (tmp_path / "fail-ball-1").unlink()
    assert generate(objects, sets, db, GenerateSettings(seeds=3, **FAST), task=flaky).count("skipped") == 3
    retry = generate(objects, sets, db, GenerateSettings(seeds=3, retry_failed=True, **FAST), task=flaky)
    assert retry.count("done") == 1 and retry.count("skipped") == 2
    table = rows(db)
    assert set(table["status"]) == {"done"} and list(table["attempts"]) == [1, 2, 1]


def test_plans_summary_per_set_and_object(tmp_path, capsys):
    flaky = functools.partial(flaky_task, str(tmp_path))
    db = tmp_path / "g.sqlite"
    (tmp_path / "fail-ball-1").write_text("")
    generate(resolve_objects(["ball"]), resolve_synergies(None, db), db, GenerateSettings(seeds=3, **FAST), task=flaky)
    assert main(["db", "plans", "--db", str(db), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    (g,) = out["groups"]
    assert (g["object"], g["plans"], g["found"], g["executed"], g["held"], g["seeds"]) == ("ball", 3, 2, 0, None, [0, 1, 2])
    assert g["misses"] == {"no plan: flag fail-ball-1 is set": 1} and 0 < g["median_plan_s"] <= g["max_plan_s"]
    assert g["pending"] == 0
    assert out["sources"][0]["plans"] == 3 and out["sources"][0]["objects"] == ["ball"]
    # why an executed plan missed, from its report
    axis = lambda name, ok: {"axis": name, "passed": ok}  # noqa: E731
    assert _miss_reason("done", None, {"lifted": False, "sim_ok": True}, None) == "not lifted"
    assert _miss_reason("done", None, {"lifted": True}, {"passed": False, "per_axis": [axis("+x", True), axis("-x", False)]}) \
        == "disturbance failed at -x"
    assert _miss_reason("done", None, {"lifted": True}, {"passed": True, "per_axis": []}) is None
    assert _miss_reason("done", None, {"sim_ok": False, "sim_problem": "energy blow-up: 3 J"}, None) == "unphysical: energy blow-up"
    assert _miss_reason("done", None, {"sim_ok": False, "sim_problem": "the object is below the table top (z = -0.015 m)"},
                        None) == "unphysical: the object is below the table top"
    assert main(["db", "plans", "--db", str(tmp_path / "none.sqlite")]) == 1


def test_a_mesh_that_does_not_load_fails_alone(tmp_path, capsys):
    bad = tmp_path / "broken.obj"
    bad.write_text("this is not a mesh\n")
    db = tmp_path / "g.sqlite"
    code = main(["generate", "--objects", f"ball,{bad}", "--seeds", "1", "--db", str(db), "--no-execute",
                 "--iterations", "200", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["done"] == 1 and summary["failed"] == 1
    table = rows(db).set_index("object")
    assert table.loc["broken", "status"] == "failed" and "broken.obj" in table.loc["broken", "error"]
    assert table.loc["broken", "object_sha256"] and table.loc["ball", "status"] == "done"



def test_a_folder_of_meshes_gives_mesh_rows_keyed_by_content(tmp_path):
    import trimesh

    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.box(extents=(0.06, 0.06, 0.09)).export(folder / "block.stl")
    trimesh.creation.cylinder(radius=0.03, height=0.1, sections=24).export(folder / "can.obj")
    db = tmp_path / "g.sqlite"
    objects = resolve_objects([str(folder)])
    assert sorted(o.name for o in objects) == ["block", "can"]
    report = generate(objects, resolve_synergies(None, db), db, GenerateSettings(seeds=1, **FAST))
    assert report.count("done") == 2, [o.message for o in report.outcomes]
    table = rows(db).set_index("object")
    for name, file in (("block", "block.stl"), ("can", "can.obj")):
        plan = json.loads(table.loc[name, "plan"])
        assert plan["object"]["kind"] == "mesh" and plan["object"]["sha256"] == table.loc[name, "object_sha256"]
        assert Path(table.loc[name, "object_path"]).name == file and plan["collision_free"]
    # the same content under another name is the same object: nothing is computed again
    (folder / "block.stl").rename(folder / "copy.stl")
    again = generate(resolve_objects([str(folder / "copy.stl")]), resolve_synergies(None, db), db, GenerateSettings(seeds=1, **FAST))
    assert again.count("skipped") == 1 and len(rows(db)) == 2

def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("args, needle", [
    (["--objects", "ball,teapot"], "unknown object 'teapot'"),
    (["--objects", "ball", "--synergies", "missing.json"], "missing.json"),
    (["--objects", "ball", "--synergies", "3"], "does not exist"),
    (["--objects", "ball", "--ray", "127.0.0.1:{port}", "--connect-timeout", "1"], "cannot reach the Ray cluster"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, args, needle):
    db = tmp_path / "g.sqlite"
    args = [a.replace("{port}", str(_closed_port())) for a in args]
    start = time.monotonic()
    assert main(["generate", *args, "--db", str(db), "--no-execute"]) == 1
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert time.monotonic() - start < 30
    assert not db.exists()


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_nothing_is_lost_or_doubled(tmp_path):
    db = tmp_path / "g.sqlite"
    settings = GenerateSettings(seeds=3, compute=ExecutorSettings(workers=2), **FAST)
    report = generate(resolve_objects(["ball"]), resolve_synergies(None, db), db, settings,
                      task=functools.partial(dying_task, str(tmp_path)))
    assert (tmp_path / "died-ball-1").exists()  # the worker did die once
    assert report.count("done") == 3 and len(report.outcomes) == 3
    table = rows(db)
    assert list(table["seed"]) == [0, 1, 2] and set(table["status"]) == {"done"}


def _generate_script(db: Path, seeds: int) -> list[str]:
    code = ("import sys; sys.path.insert(0, sys.argv[1]);"
            "from test_generate import slow_task, FAST;"
            "from synergrasp.generate import GenerateSettings, generate, resolve_objects, resolve_synergies;"
            "r = generate(resolve_objects(['ball', 'cylinder']), resolve_synergies(None, sys.argv[2]), sys.argv[2],"
            " GenerateSettings(seeds=int(sys.argv[3]), **FAST), task=slow_task);"
            "print(r.count('done'), r.count('busy'), r.count('skipped'))")
    return [sys.executable, "-c", code, str(TESTS), str(db), str(seeds)]


def test_generate_killed_and_rerun_finishes_the_rest_only(tmp_path):
    db = tmp_path / "g.sqlite"
    proc = subprocess.Popen(_generate_script(db, 4), start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (rows(db)["status"] == "done").sum() < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = rows(db)
    done_before = before.query("status == 'done'")
    # a claimed row may or may not be left "processing": the kill can fall between a commit and a claim
    assert 2 <= len(done_before) < 8
    report = generate(resolve_objects(["ball", "cylinder"]), resolve_synergies(None, db), db, GenerateSettings(seeds=4, **FAST))
    assert report.count("skipped") == len(done_before) and report.count("done") == 8 - len(done_before)
    after = rows(db)
    assert len(after) == 8 and set(after["status"]) == {"done"}
    kept = after.set_index("id").loc[done_before["id"]]
    assert list(kept["finished_at"]) == list(done_before["finished_at"])  # not computed again


@pytest.mark.slow
def test_two_generate_runs_on_one_database_share_the_work(tmp_path):
    db = tmp_path / "g.sqlite"
    GraspDatabase(db).close()  # both runs open an existing file
    procs = [subprocess.Popen(_generate_script(db, 3), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    results = [p.communicate(timeout=300) for p in procs]
    for (out, err), p in zip(results, procs):
        assert p.returncode == 0, err
        assert "locked" not in err
    assert sum(int(out.split()[0]) for out, _ in results) == 6  # each plan computed by one of the two
    table = rows(db)
    assert len(table) == 6 and set(table["status"]) == {"done"} and set(table["attempts"]) == {1}


def test_a_version_1_database_is_migrated_intact(tmp_path):
    db = tmp_path / "v1.sqlite"
    conn = sqlite3.connect(db)
    conn.executescript(MIGRATIONS[0] + ";\nPRAGMA user_version = 1; PRAGMA application_id = 1398361671;")
    conn.execute("INSERT INTO subjects(name) VALUES ('s1')")
    conn.execute("INSERT INTO sessions(content_hash, source_path, status, created_at) VALUES ('abc', 'x.mcap', 'done', 'now')")
    conn.commit()
    conn.close()
    with GraspDatabase(db) as store:
        assert store.schema_version == 2
        counts = store.counts()
    assert counts["sessions"] == 1 and counts["subjects"] == 1 and counts["plans"] == 0
    report = generate(resolve_objects(["ball"]), resolve_synergies(None, db), db, GenerateSettings(seeds=1, **FAST))
    assert report.count("done") == 1


@pytest.mark.slow
def test_an_executed_row_stores_the_disturbance_test_and_held(tmp_path):
    db = tmp_path / "g.sqlite"
    report = generate(resolve_objects(["cylinder"]), resolve_synergies(None, db), db,
                      GenerateSettings(seeds=1, iterations=300))
    assert report.count("done") == 1
    row = rows(db).iloc[0]
    execution, disturbance = json.loads(row["execution"]), json.loads(row["disturbance"])
    assert row["executed"] == 1 and execution["sim"] == "mujoco"
    assert disturbance == execution["disturbance"] and {"passed", "per_axis", "max_penetration_mm", "contacts"} <= set(disturbance)
    # held is the report's own: lifted and passed the test, never passed without a lift
    assert row["held"] == int(execution["held"]) == int(bool(row["lifted"]) and disturbance["passed"])
    assert report.summary()["held"] == row["held"]
