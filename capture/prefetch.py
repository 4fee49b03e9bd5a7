"""Decoding ahead in a background thread, so reading a session overlaps with working on it.

Reading a frame is mostly file I/O, decompression and numpy conversion, which release the GIL:
on a machine with two cores the next frames are decoded while the current one is detected and
tracked. One reader thread per iterator, at most ``depth`` frames ahead; the consumer sees the
same items in the same order, and any exception the producer raises, where it raised it.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

_DONE = object()


def prefetched(items: Iterable[T], depth: int = 2) -> Iterator[T]:
    """The items of ``items``, produced by a background thread up to ``depth`` ahead.

    Closing the returned generator early (``break`` in a for loop) stops the producer and waits
    for it, so the source (an open file) may be closed right after.
    """
    if depth < 1:
        raise ValueError(f"prefetch depth must be ≥ 1, got {depth}")
    buffer: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                buffer.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put((item, None)):
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            put((_DONE, exc))
            return
        put((_DONE, None))

    worker = threading.Thread(target=produce, name="synergrasp-prefetch", daemon=True)
    worker.start()
    try:
        while True:
            item, exc = buffer.get()
            if item is _DONE:
                if exc is not None:
                    raise exc
                return
            yield item
    finally:
        stop.set()
        worker.join()
