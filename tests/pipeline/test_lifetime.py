"""Workers die with their parent: SIGKILL the parent, and no process of its run is left after 5 s."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def session_members(sid: int) -> list[int]:
    """Pids of the live (not zombie) processes in the session ``sid``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rpartition(")")[2].split()
        if fields[0] != "Z" and int(fields[3]) == sid:
            pids.append(int(entry.name))
    return pids


def kill_and_count(proc: subprocess.Popen, ready, timeout_s: float = 120.0) -> tuple[int, list[int]]:
    """Wait until ``ready()``, SIGKILL ``proc`` (the parent only), and return (members before, left after 5 s)."""
    deadline = time.monotonic() + timeout_s
    while not ready() and time.monotonic() < deadline:
        assert proc.poll() is None, "the run ended before it could be killed"
        time.sleep(0.05)
    before = len(session_members(proc.pid))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(5.0)
    left = session_members(proc.pid)
    for pid in left:  # do not leave them to the rest of the suite
        os.kill(pid, signal.SIGKILL)
    return before, left


POOL_SCRIPT = (
    "import sys, time; from synergrasp.lifetime import process_pool;"
    "pool = process_pool(2, sys.argv[1]);"
    "futures = [pool.submit(time.sleep, 60) for _ in range(4)]; time.sleep(0.5);"
    "print('ready', flush=True); time.sleep(60)"
)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["forkserver", "spawn"])
def test_pool_workers_die_with_a_killed_parent(method):
    proc = subprocess.Popen([sys.executable, "-c", POOL_SCRIPT, method], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    assert proc.stdout.readline().strip() == "ready"
    before, left = kill_and_count(proc, lambda: True)
    assert before >= 3  # the parent, its workers (and forkserver, resource tracker)
    assert left == []


@pytest.mark.slow
def test_killed_cli_ingest_leaves_no_process(tmp_path):
    from synergrasp.datasets.generator import GeneratorSettings, SessionSpec, generate_session

    settings = GeneratorSettings(calibration_s=1.0, reach_s=0.7, close_s=0.3, hold_s=0.6, compression="lz4")
    sessions = [generate_session(SessionSpec(1, "ball", "power", t, seed=t), tmp_path, settings).mcap for t in (1, 2, 3)]
    db = tmp_path / "g.sqlite"
    proc = subprocess.Popen([sys.executable, "-m", "synergrasp", "ingest", *map(str, sessions), "--db", str(db),
                             "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    # mid-way: the parent, the forkserver, the resource tracker and both workers are up
    before, left = kill_and_count(proc, lambda: len(session_members(proc.pid)) >= 5)
    assert before >= 5
    assert left == []
