"""``synergrasp bench faults``: a campaign of bad inputs and faults, per input class, on the real code paths.

Per class: ``tries``; ``clean`` (a typed error or a named warning/problem: one clear line);
``recovered`` (tries that still gave a usable result: frames read, the rest of a file);
``tracebacks`` (an exception that is not the library's typed error: target 0); ``silent_losses``
(frames lost, damaged data or bad input accepted, with nothing said: target 0). Classes:

- sessions (a 90-frame 64×48 session, uncompressed and zstd): ``crc`` (16 flipped bytes at a random
  place of a random chunk), ``truncation`` (a cut at a random byte), ``record_length`` (a random
  message's length set to 2^40, chunk CRCs cleared as a writer without them leaves them),
  ``channel_id`` (a random message's channel id changed, CRCs cleared), ``chunk_length`` (a chunk's
  top-level length corrupted);
- ``plan``: a valid plan with one field replaced by a wrong type or an impossible value;
- ``request``: impossible synthesize requests at the CLI;
- ``database``: unopenable files, a held lock, a size limit reached.

Then ``orphans_after_kill``, ``leftovers``, ``rows_lost``, ``rows_duplicated``: 20 ``ingest
--workers 2`` runs (the real ingest: claims, forkserver workers, commits; the session processor is
this module's :func:`spec_processor`, which builds the trajectory and grasp from a small JSON file so
that 20 runs take seconds, not the tracker's minutes) SIGKILLed at a random moment, each followed by
counting the processes of its session 5 s later; then one clean run, and the stored rows compared
with what the inputs hold. Leftovers: temporary files and new empty databases in the folder after it.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from synergrasp.errors import SynergraspError

FRAMES = 90


def _session(folder: Path, compression: str) -> Path:
    from synergrasp.capture.camera import Intrinsics
    from synergrasp.capture.writer import SessionWriter

    rng = np.random.default_rng(3)
    path = folder / f"clean_{compression}.mcap"
    with SessionWriter(path, Intrinsics(64, 48, 50.0, 50.0, 31.5, 23.5), compression=compression) as writer:
        for i in range(FRAMES):
            writer.write(i * 33_333_333, rng.integers(0, 256, (48, 64, 3), dtype=np.uint8),
                         rng.uniform(0.4, 1.6, (48, 64)).astype(np.float32))
    return path


def _chunks(data: bytes) -> list[int]:
    import io

    from mcap.reader import make_reader

    return sorted(c.chunk_start_offset for c in make_reader(io.BytesIO(data)).get_summary().chunk_indexes)


def _records(data, chunk: int) -> int:
    (n,) = struct.unpack_from("<I", data, chunk + 9 + 28)
    return chunk + 9 + 32 + n + 8


def _messages(data, chunk: int) -> list[int]:
    """Offsets of the message records of an uncompressed chunk."""
    pos = _records(data, chunk)
    end = chunk + 9 + struct.unpack_from("<Q", data, chunk + 1)[0]
    out = []
    while pos + 9 <= end:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x05:
            out.append(pos)
        pos += 9 + length
    return out


def _damage(kind: str, data: bytearray, rng: random.Random) -> None:
    chunks = _chunks(bytes(data))
    chunk = rng.choice(chunks)
    if kind == "crc":
        start = _records(data, chunk)
        end = chunk + 9 + struct.unpack_from("<Q", data, chunk + 1)[0]
        at = rng.randrange(start, end - 16)
        data[at:at + 16] = bytes(b ^ 0xFF for b in data[at:at + 16])
    elif kind == "truncation":
        del data[rng.randrange(len(data) // 10, len(data)):]
    elif kind in ("record_length", "channel_id"):
        for c in chunks:
            data[c + 9 + 24:c + 9 + 28] = b"\0\0\0\0"
        msg = rng.choice(_messages(data, chunk))
        if kind == "record_length":
            struct.pack_into("<Q", data, msg + 1, 1 << 40)
        else:
            struct.pack_into("<H", data, msg + 9, 900 + rng.randrange(100))
    elif kind == "chunk_length":
        struct.pack_into("<Q", data, chunk + 1, rng.randrange(len(data), 1 << 48))


def _tally() -> dict:
    return {"tries": 0, "clean": 0, "recovered": 0, "tracebacks": 0, "silent_losses": 0}


def _session_class(kind: str, sources: dict, folder: Path, tries: int, rng: random.Random) -> dict:
    from synergrasp.capture.session import open_session

    out = _tally()
    for i in range(tries):
        compression = "none" if kind in ("record_length", "channel_id") or i % 2 == 0 else "zstd"
        data = bytearray(sources[compression].read_bytes())
        _damage(kind, data, rng)
        path = folder / f"{kind}_{i}.mcap"
        path.write_bytes(bytes(data))
        out["tries"] += 1
        try:
            with open_session(path, log_problems=False) as s:
                frames = sum(1 for _ in s.frames())
                named = bool(s.problems)
            out["recovered"] += frames > 0
            out["clean"] += named
            # silent: frames lost, or damage (anything but a cut, which may miss the data) accepted unnamed
            out["silent_losses"] += not named and (frames < FRAMES or kind != "truncation")
        except SynergraspError:
            out["clean"] += 1
        except Exception:  # noqa: BLE001 - counting exactly these is the point
            out["tracebacks"] += 1
        path.unlink()
    return out


def _cli(argv: list[str]) -> tuple[int, str]:
    """Run the CLI in this process; (exit code, stderr); an escaping exception is a traceback (-1)."""
    import contextlib
    import io

    from synergrasp.cli import main

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(argv)
    except Exception:  # noqa: BLE001
        return -1, err.getvalue()
    return code, err.getvalue()


def _judge(out: dict, code: int, err: str) -> None:
    out["tries"] += 1
    lines = [line for line in err.splitlines() if line.strip()]
    if code == -1 or "Traceback" in err:
        out["tracebacks"] += 1
    elif code != 0 and len(lines) == 1:
        out["clean"] += 1
    elif code == 0:
        out["silent_losses"] += 1  # an impossible or broken input accepted


def _plan_class(folder: Path, rng: random.Random) -> dict:
    from synergrasp.synthesis.plan import FORMAT

    base = {"format": FORMAT, "object": {"kind": "sphere", "radius": 0.03, "centre": [0.0, 0.0, 0.13]},
            "amplitudes": [0.1, 0.2], "wrist_world": {"xyz": [0, 0, 0], "rpy": [0, 0, 0]},
            "wrist_robot_base": {"xyz": [0, 0, 0], "rpy": [0, 0, 0]}, "preshape": {"thumb_abd": 0.0},
            "closed": {"thumb_abd": 0.0}, "quality": 1.0, "alpha": 0.05, "trace": [], "collision_free": True,
            "preshape_contacts": [], "closed_contacts": [], "epsilon": 0.0, "settings": {}, "seed": 0}
    bad_values = ["abc", {"a": 1}, True]  # wrong for every field's type (a bool only where none is one)
    out = _tally()
    for i, field_name in enumerate([k for k in base if k not in ("format", "settings", "seed")] + ["object.radius"] * 3):
        plan = json.loads(json.dumps(base))
        value = bad_values[(i + rng.randrange(len(bad_values))) % len(bad_values)]
        if field_name == "object.radius":
            plan["object"]["radius"] = rng.choice([0, -0.01, "abc"])
        else:
            plan[field_name] = "yes" if field_name == "collision_free" else value
        path = folder / "plan.json"
        path.write_text(json.dumps(plan, allow_nan=True))
        _judge(out, *_cli(["execute", str(path), "--sim", "kinematic"]))
    return out


def _request_class(folder: Path) -> dict:
    out = _tally()
    target = folder / "p.json"
    for extra in (["--fixed-wrist", "3,0,0.1,0,0,0"], ["--distance", "10"], ["--at", "3,0,0.13"], ["--iterations", "0"],
                  ["--at", "a,b,c"], ["--fixed-wrist", "1,2"], ["--bounds", "nope"], ["--object", "nosuch"]):
        _judge(out, *_cli(["synthesize", "--object", "ball", "-o", str(target), *extra]))
    return out


def _database_class(folder: Path) -> dict:
    from synergrasp.database.store import GraspDatabase, StoreSettings

    out = _tally()
    junk = folder / "junk.sqlite"
    junk.write_bytes(b"not sqlite" * 100)
    _judge(out, *_cli(["db", "info", "--db", str(junk)]))
    _judge(out, *_cli(["db", "info", "--db", str(folder)]))
    _judge(out, *_cli(["db", "info", "--db", str(folder / "missing.sqlite")]))
    _judge(out, *_cli(["ingest", str(folder / "x.mcap"), "--db", str(folder / "nofile" / "\0bad.sqlite")]))
    db = folder / "locked.sqlite"
    GraspDatabase(db).close()
    holder = sqlite3.connect(db, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    for case in ("lock", "full"):
        out["tries"] += 1
        try:
            settings = StoreSettings(busy_timeout_s=0.05, retry_s=0.2)
            with GraspDatabase(folder / "full.sqlite" if case == "full" else db, settings=settings) as store:
                if case == "full":
                    store.conn.execute("PRAGMA max_page_count = 30")
                with store.transaction() as cur:
                    cur.executemany("INSERT INTO meta(key, value) VALUES (?, ?)", ((f"k{i}", "x" * 500) for i in range(500)))
            out["silent_losses"] += 1
        except SynergraspError as exc:
            out["clean"] += ("locked" in str(exc)) if case == "lock" else ("no space" in str(exc))
        except Exception:  # noqa: BLE001
            out["tracebacks"] += 1
    holder.close()
    return out


@dataclass
class SpecResult:
    """What :func:`spec_processor` hands ingest (the fields of the estimation pipeline's result)."""

    metadata: dict
    frames: int
    trajectory: Any
    grasp: Any
    task_frame: np.ndarray


def spec_processor(path: Path) -> SpecResult:
    """A session processor for the kill campaign: the trajectory and grasp from a JSON spec (fast)."""
    import pandas as pd

    from synergrasp.database.schema import TRAJECTORY_COLUMNS
    from synergrasp.estimation.grasp import GraspInstant
    from synergrasp.estimation.handmodel import JOINT_NAMES, WRIST_NAMES

    spec = json.loads(Path(path).read_text())
    time.sleep(spec["sleep"])
    n, joints = spec["frames"], np.asarray(spec["joints"], float)
    table = pd.DataFrame(np.linspace(0, 1, n)[:, None] * joints, columns=JOINT_NAMES)
    table.insert(0, "t", np.arange(n) / 30.0)
    table.insert(0, "frame", np.arange(n))
    for name in WRIST_NAMES:
        table[name] = 0.0
    table["markers_detected"], table["residual_m"], table["status"] = 21, 0.001, "tracking"

    return SpecResult({"subject": "1", "object": "ball", "grasp_type": "power", "trial": spec["trial"]}, n,
                      table[TRAJECTORY_COLUMNS], GraspInstant(n - 5, n - 1, joints, np.zeros(6), np.zeros(6), 0.01),
                      np.eye(4))


def _members(sid: int) -> int:
    count = 0
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rpartition(")")[2].split()
            except OSError:
                continue
            count += fields[0] != "Z" and int(fields[3]) == sid
    return count


def _kill_campaign(folder: Path, kills: int, rng: random.Random) -> dict:
    from synergrasp.database.ingest import IngestSettings, NamedProcessor, ingest

    sessions = []
    for i in range(12):
        path = folder / f"k{i:02d}.json"
        path.write_text(json.dumps({"frames": 30, "joints": np.random.default_rng(i).uniform(0, 1, 17).tolist(),
                                    "sleep": 0.15, "trial": str(i)}))
        sessions.append(path)
    db = folder / "kills.sqlite"
    code = ("import sys; from synergrasp.database.ingest import IngestSettings, NamedProcessor, ingest;"
            "ingest(sys.argv[2:], sys.argv[1], NamedProcessor('synergrasp.bench.faults:spec_processor'),"
            " IngestSettings(workers=2))")
    orphans = 0
    for _ in range(kills):
        proc = subprocess.Popen([sys.executable, "-c", code, str(db), *map(str, sessions)], start_new_session=True,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.3, 3.0))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5.0
        while _members(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = _members(proc.pid)
        orphans += left
        if left:
            os.killpg(proc.pid, signal.SIGKILL)
    ingest(sessions, db, NamedProcessor("synergrasp.bench.faults:spec_processor"), IngestSettings(workers=2))
    with sqlite3.connect(db) as conn:
        per_session = dict(conn.execute("SELECT session_id, count(*) FROM grasps GROUP BY session_id").fetchall())
        frames = dict(conn.execute("SELECT session_id, count(*) FROM trajectories GROUP BY session_id").fetchall())
        done = conn.execute("SELECT count(*) FROM sessions WHERE status = 'done'").fetchone()[0]
    lost = (len(sessions) - done) + sum(30 - frames.get(sid, 0) for sid in per_session if frames.get(sid, 0) < 30)
    duplicated = sum(n - 1 for n in per_session.values() if n > 1) + sum(n - 30 for n in frames.values() if n > 30)
    leftovers = [p for p in folder.iterdir() if p.name.endswith(".tmp")]
    return {"kills": kills, "orphans_after_kill": orphans, "rows_lost": int(lost), "rows_duplicated": int(duplicated),
            "leftover_files": [p.name for p in leftovers]}


def _leftovers(folder: Path, kills: list[str]) -> int:
    """Kill a writer mid-file, write the same target again: temporary files left afterwards."""
    target = folder / "out.json"
    code = ("import os, sys; from synergrasp.atomic import atomic_path\n"
            "with atomic_path(sys.argv[1]) as tmp:\n    tmp.write_text('half'); os.kill(os.getpid(), 9)")
    subprocess.run([sys.executable, "-c", code, str(target)])
    from synergrasp.atomic import write_json

    write_json(target, {"whole": True})
    stray = [p.name for p in folder.iterdir() if p.name.endswith(".tmp")] + kills
    empty = [p.name for p in folder.glob("*.sqlite") if p.stat().st_size == 0]
    return len(stray) + len(empty)


def run(quick: bool = False) -> dict:
    rng = random.Random(16)
    tries = 6 if quick else 20
    figures: dict = {}
    with tempfile.TemporaryDirectory(prefix="synergrasp-faults-") as tmp:
        folder = Path(tmp)
        sources = {c: _session(folder, c) for c in ("none", "zstd")}
        for kind in ("crc", "truncation", "record_length", "channel_id", "chunk_length"):
            figures[kind] = _session_class(kind, sources, folder, tries, rng)
        figures["plan"] = _plan_class(folder, rng)
        figures["request"] = _request_class(folder)
        figures["database"] = _database_class(folder)
        kills = _kill_campaign(folder, 5 if quick else 20, rng)
        figures.update({k: kills[k] for k in ("orphans_after_kill", "rows_lost", "rows_duplicated")})
        figures["kills"] = kills["kills"]
        figures["leftovers"] = _leftovers(folder, kills["leftover_files"])
    classes = [v for v in figures.values() if isinstance(v, dict)]
    figures["tracebacks"] = sum(c["tracebacks"] for c in classes)
    figures["silent_losses"] = sum(c["silent_losses"] for c in classes)
    return figures
