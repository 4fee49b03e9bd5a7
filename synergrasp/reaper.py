"""Orphan guard: a watcher process that ends what this process started once it is gone.

Ray's embedded cluster (``ray.init(address="local")``) starts a GCS server, a raylet, agents and
workers. ``ray.shutdown()`` stops them when the driver ends normally, but a driver killed with
SIGKILL runs no ``finally``: measured with Ray 2.61, its DashboardAgent and RuntimeEnvAgent then
live on, reparented to init. The guard is a separate process (its own session, so a terminal's
Ctrl-C does not reach it) that watches the driver through a pipe: the kernel closes the driver's
end when the driver dies, however it dies. Meanwhile the guard notes every process that descends
from the driver and was not there when the guard started (pid and start time, so a reused pid is
never hit); at the end it sends them SIGTERM, then SIGKILL to what is left after ``grace_s``.

Linux only (/proc); elsewhere :func:`start` returns a guard that does nothing.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

POLL_S = 0.25


def _processes() -> dict[int, tuple[int, str]]:
    """pid → (parent pid, start time in clock ticks) of every process, from /proc."""
    table = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            stat = Path(entry.path, "stat").read_text()
        except OSError:
            continue
        # the command name (field 2) is in parentheses and may hold spaces: split after it
        fields = stat[stat.rindex(")") + 2:].split()
        table[int(entry.name)] = (int(fields[1]), fields[19])
    return table


def _descendants(root: int, table: dict[int, tuple[int, str]]) -> dict[int, str]:
    """pid → start time of every descendant of ``root`` in ``table``."""
    children: dict[int, list[int]] = {}
    for pid, (ppid, _) in table.items():
        children.setdefault(ppid, []).append(pid)
    found, stack = {}, list(children.get(root, ()))
    while stack:
        pid = stack.pop()
        found[pid] = table[pid][1]
        stack.extend(children.get(pid, ()))
    return found


def _end(seen: dict[int, str], grace_s: float) -> None:
    """SIGTERM every still-running process of ``seen`` (same pid and start time), then SIGKILL."""
    def alive() -> list[int]:
        table = _processes()
        return [pid for pid, start in seen.items() if table.get(pid, (0, None))[1] == start]

    for sig, wait in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 0.0)):
        for pid in alive():
            try:
                os.kill(pid, sig)
            except OSError:
                pass
        deadline = time.monotonic() + wait
        while wait and alive() and time.monotonic() < deadline:
            time.sleep(0.05)


class Guard:
    """A running guard; :meth:`stop` ends what it saw and waits for it (the driver's normal exit)."""

    def __init__(self, proc: subprocess.Popen | None, fd: int | None):
        self.proc, self.fd = proc, fd

    def stop(self, timeout_s: float = 30.0) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        if self.proc is not None:
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            self.proc = None

    def __enter__(self) -> "Guard":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start(grace_s: float = 3.0) -> Guard:
    """Start a guard for this process; returns once it has taken its first look at the process tree."""
    if not Path("/proc/self/stat").exists():
        return Guard(None, None)
    read_end, write_end = os.pipe()
    ready_r, ready_w = os.pipe()
    proc = subprocess.Popen(
        [sys.executable, "-m", "synergrasp.reaper", str(os.getpid()), str(read_end), str(grace_s), str(ready_w)],
        pass_fds=(read_end, ready_w), start_new_session=True, stdin=subprocess.DEVNULL,
    )
    os.close(read_end)
    os.close(ready_w)
    os.read(ready_r, 1)  # the guard has its "before" snapshot: nothing started from now on escapes it
    os.close(ready_r)
    return Guard(proc, write_end)


def _main(argv: list[str]) -> None:
    parent, fd, grace_s, ready = int(argv[0]), int(argv[1]), float(argv[2]), int(argv[3])
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    me = os.getpid()
    before = set(_descendants(parent, _processes())) - {me}
    os.write(ready, b"1")
    os.close(ready)
    seen: dict[int, str] = {}
    while True:
        readable, _, _ = select.select([fd], [], [], POLL_S)
        if readable and not os.read(fd, 1):
            break
        seen.update({p: s for p, s in _descendants(parent, _processes()).items() if p not in before and p != me})
    _end(seen, grace_s)


if __name__ == "__main__":
    _main(sys.argv[1:])
