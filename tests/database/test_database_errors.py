"""Every SQLite failure at the CLI is one line naming the real cause; a failed command leaves no database file."""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import subprocess

import pytest

from synergrasp.cli import main
from synergrasp.database.store import GraspDatabase, StoreSettings
from synergrasp.errors import DatabaseError


@contextlib.contextmanager
def read_only(path):
    """Make ``path`` unwritable for this process (chmod, or the immutable flag for root); undone after."""
    if os.geteuid() == 0:
        if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode:
            pytest.skip("running as root without chattr +i: cannot make a path read-only")
        try:
            yield
        finally:
            subprocess.run(["chattr", "-i", str(path)], check=True)
    else:
        mode = path.stat().st_mode
        path.chmod(mode & 0o555)
        try:
            yield
        finally:
            path.chmod(mode)


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def test_read_only_folder_refuses_writes_in_one_line_and_still_reads(tmp_path, capsys):
    folder = tmp_path / "ro"
    folder.mkdir()
    GraspDatabase(folder / "g.sqlite").close()
    for extra in folder.glob("g.sqlite-*"):
        extra.unlink()
    with read_only(folder):
        assert main(["ingest", str(tmp_path / "missing.mcap"), "--db", str(folder / "g.sqlite")]) == 1
        err = one_line(capsys)
        assert "read-only" in err and "gave up" not in err
        assert main(["db", "info", "--db", str(folder / "g.sqlite"), "--json"]) == 0
        assert '"sessions": 0' in capsys.readouterr().out
        assert main(["ingest", str(tmp_path / "missing.mcap"), "--db", str(folder / "new.sqlite")]) == 1
        assert "folder" in one_line(capsys) and not (folder / "new.sqlite").exists()


def test_read_only_file_is_one_line(tmp_path, capsys):
    db = tmp_path / "g.sqlite"
    GraspDatabase(db).close()
    with read_only(db):
        assert main(["ingest", str(tmp_path / "missing.mcap"), "--db", str(db)]) == 1
        err = one_line(capsys)
        assert "read-only" in err and "gave up" not in err


def test_locked_database_names_the_lock(tmp_path):
    db = tmp_path / "g.sqlite"
    GraspDatabase(db).close()
    holder = sqlite3.connect(db, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    try:
        with GraspDatabase(db, settings=StoreSettings(busy_timeout_s=0.05, retry_s=0.2)) as store:
            with pytest.raises(DatabaseError, match="locked by another process .gave up after 0.2 s"):
                with store.transaction() as cur:
                    cur.execute("INSERT INTO meta(key, value) VALUES ('x', 'y')")
    finally:
        holder.close()


def test_full_database_says_no_space(tmp_path):
    with GraspDatabase(tmp_path / "g.sqlite") as store:
        store.conn.execute("PRAGMA max_page_count = 30")  # SQLite's own "disk is full" at 30 pages
        with pytest.raises(DatabaseError, match="no space left"):
            with store.transaction() as cur:
                cur.executemany("INSERT INTO meta(key, value) VALUES (?, ?)", ((str(i), "x" * 500) for i in range(500)))


def test_unopenable_file_and_no_leftover_database(tmp_path, capsys):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not a database at all" * 100)
    assert main(["db", "info", "--db", str(junk)]) == 1
    assert "not a usable SQLite database" in one_line(capsys)
    bad = tmp_path / "bad.csv"
    bad.write_text("no,such,layout\n1,2,3\n")
    target = tmp_path / "new.sqlite"
    assert main(["db", "import-glove", str(bad), "--format", "csv", "--db", str(target)]) == 1
    one_line(capsys)
    assert list(tmp_path.glob("new.sqlite*")) == []  # the failed command created no database file
