"""Worker processes die with the process that started them, even when it is killed with SIGKILL.

A ``kill -9`` of a command gives it no chance to stop its pool, and a forkserver pool keeps itself
alive: every worker holds the forkserver's "alive" pipe and the resource tracker's pipe, so neither
ever sees EOF. Two mechanisms, both armed in every worker:

- the kernel's parent-death signal (``prctl(PR_SET_PDEATHSIG, SIGKILL)`` through ctypes, Linux only):
  immediate, even while the worker is busy in compiled code. It names the *direct* parent, so it is
  also armed in the forkserver itself (through its preload and :data:`OWNER_ENV`); killing the
  owner then kills the forkserver, whose death kills the workers, after which the resource tracker
  sees EOF and exits;
- a watchdog thread that waits on the owner's pid (a pidfd where the kernel has them, else polling
  ``os.kill(pid, 0)`` and ``os.getppid``) and kills its own process when the owner is gone: the
  fallback off Linux and when the owner forked from a thread that has since ended.

Use :func:`process_pool` for a ``ProcessPoolExecutor`` whose workers die with this process, or call
:func:`_die_with` at the start of any worker (a Ray actor, a hand-made ``multiprocessing.Process``).
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import select
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Iterable

#: Environment variable naming the pid a forkserver started by :func:`process_pool` must die with.
OWNER_ENV = "SYNERGRASP_LIFETIME_OWNER"
_PR_SET_PDEATHSIG = 1
_POLL_S = 0.5
_armed: set[int] = set()


def _parent_death_signal(sig: int = signal.SIGKILL) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies (Linux); False elsewhere."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists (another user's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _watch(owner: int, parent: int) -> None:
    """Block until ``owner`` has exited (or this process was re-parented), then kill this process."""
    pidfd = None
    if hasattr(os, "pidfd_open"):
        try:
            pidfd = os.pidfd_open(owner)
        except OSError:
            pidfd = None if pid_alive(owner) else -1
    if pidfd is not None and pidfd >= 0:
        while select.select([pidfd], [], [], _POLL_S)[0] == [] and os.getppid() == parent:
            pass
    elif pidfd is None:
        while pid_alive(owner) and os.getppid() == parent:
            time.sleep(_POLL_S)
    os.kill(os.getpid(), signal.SIGKILL)


def _die_with(owner: int | None = None) -> None:
    """Arm both mechanisms in this process for ``owner`` (default: the parent). Idempotent.

    The parent-death signal covers the direct parent; the watchdog covers ``owner``, which may be a
    grandparent (a forkserver's client)."""
    parent = os.getppid()
    owner = parent if owner is None else int(owner)
    if os.getpid() in _armed:
        return
    _armed.add(os.getpid())
    _parent_death_signal()
    if os.getppid() != parent or not pid_alive(owner):  # died while we were arming
        os.kill(os.getpid(), signal.SIGKILL)
    threading.Thread(target=_watch, args=(owner, parent), name="die-with-owner", daemon=True).start()


def _arm_forkserver() -> None:
    """Run on import in a forkserver started by :func:`process_pool`: its parent is the owner."""
    owner = os.environ.get(OWNER_ENV)
    if owner and owner == str(os.getppid()):
        _die_with(int(owner))


_arm_forkserver()


def process_pool(workers: int, start_method: str, preload: Iterable[str] = ()) -> ProcessPoolExecutor:
    """A ProcessPoolExecutor whose workers (and forkserver) die with this process.

    preload: modules the forkserver imports once, so forked workers start warm (forkserver only)."""
    context = multiprocessing.get_context(start_method)
    if start_method == "forkserver":
        os.environ[OWNER_ENV] = str(os.getpid())  # read by the forkserver when it imports this module
        context.set_forkserver_preload([__name__, *(m for m in preload if m and m != "__main__")])
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_die_with, initargs=(os.getpid(),))
