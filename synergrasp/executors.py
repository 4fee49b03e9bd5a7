"""Where the tasks of ingest and generate run: this process, local worker processes, or a Ray cluster.

One small interface for the three, so the driver's loop (claim a task in the database, submit it,
commit each result in its own transaction) is the same whatever computes:

- :meth:`Executor.submit` ``(token, fn, *args)`` starts ``fn(*args)`` somewhere; ``fn`` must be a
  module-level function (workers import it by name) and its arguments small: large inputs (meshes,
  sessions) travel as paths the workers read, or once through :meth:`Executor.share`;
- :meth:`Executor.next_done` blocks until a task ends and returns ``(token, kind, payload)``:
  ``("ok", result)`` or ``("error", one-line message)``; a task never raises into the driver;
- a task whose worker dies (killed, out of memory) is run again, ``max_retries`` times at most,
  then reported as an error. The local pool resubmits every task of a broken pool (which of them
  killed it cannot be told); Ray retries the task itself (``max_retries`` of ``ray.remote``).

``slots`` is how many tasks the driver keeps in flight: twice the workers, so a worker finds its
next task waiting while the driver commits the last result. Opening an executor starts its workers
and imports the modules its tasks need in each (``preload``), so that the time to start (a Ray
cluster, fresh worker processes) is ``start_s``, apart from the tasks' time.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator, Literal

from synergrasp.checks import check_fields
from synergrasp.errors import SynergraspError
from synergrasp.lifetime import process_pool
from synergrasp.raycluster import RaySettings

DIED = "the worker process died while running this task"


@dataclass(frozen=True)
class ExecutorSettings:
    """workers: local processes (1 = in this process); ray: run on a Ray cluster instead (its
    settings); max_retries: re-runs of a task whose worker died; start_method: forkserver (the
    server imports ``preload`` once and forks ready workers) or spawn."""

    workers: int = 1
    ray: RaySettings | None = None
    max_retries: int = 2
    start_method: Literal["fork", "forkserver", "spawn"] = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    preload: tuple[str, ...] = field(default=())

    def __post_init__(self):
        check_fields(self, SynergraspError, at_least={"workers": 1, "max_retries": 0})


def _import_modules(modules: tuple[str, ...]) -> None:
    """Worker side: import ``modules`` (a worker's warm-up, so its first task does not pay for it)."""
    import importlib

    for module in modules:
        importlib.import_module(module)


def _run_task(fn: Callable, *args) -> tuple[str, Any]:
    """Worker side: ``fn(*args)``; every failure comes back as a one-line message, never raised."""
    try:
        return "ok", fn(*args)
    except SynergraspError as exc:
        return "error", str(exc)
    except Exception as exc:  # a bug in a stage must not stop the batch; the message is recorded
        return "error", f"{type(exc).__name__}: {exc}"


class Executor:
    """The interface (and the in-process executor: each task runs when the driver asks for it)."""

    name = "in-process"
    slots = 1
    start_s = 0.0

    def __init__(self):
        self._queue: deque = deque()

    def share(self, value: Any) -> Any:
        """A handle to pass ``value`` to many tasks (sent to the workers once where that matters)."""
        return value

    def warm(self, modules: tuple[str, ...]) -> None:
        """Start the workers and import ``modules`` in each (this process has them already)."""
        _import_modules(modules)

    def submit(self, token: Any, fn: Callable, *args) -> None:
        self._queue.append((token, fn, args))

    def next_done(self) -> tuple[Any, str, Any]:
        token, fn, args = self._queue.popleft()
        return (token, *_run_task(fn, *args))

    def __len__(self) -> int:
        return len(self._queue)

    def close(self) -> None:
        self._queue.clear()


class LocalPool(Executor):
    """Tasks in local worker processes (concurrent.futures), resubmitted when a worker dies."""

    name = "local processes"

    def __init__(self, settings: ExecutorSettings):
        super().__init__()
        self.settings = settings
        self.slots = 2 * settings.workers
        self._pool = self._new_pool()
        self._inflight: dict = {}  # future → (token, fn, args, tries)
        self._done: deque = deque()

    def warm(self, modules):
        wait([self._pool.submit(_import_modules, modules) for _ in range(self.settings.workers)])

    def _new_pool(self) -> ProcessPoolExecutor:
        # workers (and their forkserver) die with this process, even under SIGKILL
        return process_pool(self.settings.workers, self.settings.start_method, self.settings.preload)

    def submit(self, token, fn, *args, tries: int = 0) -> None:
        self._inflight[self._pool.submit(_run_task, fn, *args)] = (token, fn, args, tries)

    def _collect(self, future, entry, retry: list) -> None:
        token, fn, args, tries = entry
        try:
            self._done.append((token, *future.result()))
        except BrokenProcessPool:
            retry.append(entry)
        except Exception as exc:  # e.g. a result that cannot be sent back
            self._done.append((token, "error", f"{type(exc).__name__}: {exc}"))

    def next_done(self):
        while not self._done:
            finished, _ = wait(self._inflight, return_when=FIRST_COMPLETED)
            retry: list = []
            for future in finished:
                self._collect(future, self._inflight.pop(future), retry)
            if not retry:
                continue
            # The pool is broken: every task still in it is lost with it (those that finished
            # just before are kept); a new pool runs them again.
            for future, entry in list(self._inflight.items()):
                if future.done():
                    self._collect(future, entry, retry)
                else:
                    retry.append(entry)
            self._inflight.clear()
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            for token, fn, args, tries in retry:
                if tries >= self.settings.max_retries:
                    self._done.append((token, "error", f"{DIED} ({tries + 1} tries)"))
                else:
                    self.submit(token, fn, *args, tries=tries + 1)
        return self._done.popleft()

    def __len__(self) -> int:
        return len(self._inflight) + len(self._done)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayPool(Executor):
    """Tasks on a connected Ray cluster (see :mod:`synergrasp.raycluster`), one CPU each."""

    name = "ray"

    def __init__(self, settings: ExecutorSettings, cpus: int):
        import ray

        super().__init__()
        self.slots = 2 * cpus
        self.settings = settings
        self._remote = ray.remote(num_cpus=1, max_retries=settings.max_retries, retry_exceptions=False)(_run_task)
        self._refs: dict = {}

    def share(self, value):
        import ray

        return ray.put(value)

    def warm(self, modules):
        import ray

        # one import task per CPU: each holds its CPU for the seconds the imports take, so every
        # worker is started and warm
        ray.get([ray.remote(num_cpus=1)(_import_modules).remote(modules) for _ in range(self.slots // 2)])

    def submit(self, token, fn, *args) -> None:
        self._refs[self._remote.remote(fn, *args)] = token

    def next_done(self):
        import ray
        from ray.exceptions import RayError, WorkerCrashedError

        (ref,), _ = ray.wait(list(self._refs), num_returns=1)
        token = self._refs.pop(ref)
        try:
            return (token, *ray.get(ref))
        except WorkerCrashedError:
            return token, "error", f"{DIED} ({self.settings.max_retries + 1} tries)"
        except RayError as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            return token, "error", f"{type(exc).__name__}: {first}"

    def __len__(self) -> int:
        return len(self._refs)

    def close(self) -> None:
        import ray

        if self._refs:
            for ref in self._refs:
                ray.cancel(ref, force=True)
            self._refs.clear()


@dataclass(frozen=True)
class Task:
    """One task to run: ``fn(*args)``, its result handed back with ``token``."""

    token: Any
    fn: Callable
    args: tuple


def drive(pool: Executor, items: Iterable, start: Callable[[Any], Any], finish: Callable[[Any, str, Any], Any]) -> Iterator:
    """The driver's loop over ``items``, yielding an outcome per item.

    start(item) claims an item (in the database) and returns the :class:`Task` to run, or the
    item's outcome when there is nothing to run (done before, taken by another run);
    finish(token, kind, payload) commits a task's result and returns its outcome. Items are
    claimed only as the pool has room, so concurrent drivers of the same items share them.
    """
    pending = deque(items)
    while pending or len(pool):
        while pending and len(pool) < pool.slots:
            claimed = start(pending.popleft())
            if isinstance(claimed, Task):
                pool.submit(claimed.token, claimed.fn, *claimed.args)
            else:
                yield claimed
        if len(pool):
            yield finish(*pool.next_done())


@contextlib.contextmanager
def executor(settings: ExecutorSettings) -> Iterator[Executor]:
    """The executor ``settings`` ask for, open for the block: a Ray cluster started or joined, the
    workers started and their ``preload`` modules imported; ``start_s`` is the time all that took."""
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if settings.ray is not None:
            from synergrasp.raycluster import connect

            cluster = stack.enter_context(connect(settings.ray))
            pool = RayPool(settings, cluster.cpus)
        else:
            pool = Executor() if settings.workers <= 1 else LocalPool(settings)
        stack.callback(pool.close)
        pool.warm(tuple(m for m in settings.preload if m and m != "__main__"))
        pool.start_s = time.perf_counter() - t0
        yield pool
