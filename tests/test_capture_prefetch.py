"""Decoding ahead in a background thread: same frames, same errors, no thread left behind."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from synergrasp.capture.prefetch import prefetched
from synergrasp.errors import SessionError


def _threads() -> int:
    return sum(t.name == "synergrasp-prefetch" for t in threading.enumerate())


def test_same_items_in_order():
    assert list(prefetched(range(100), depth=3)) == list(range(100))
    assert _threads() == 0


def test_producer_error_is_raised_where_it_happened():
    def items():
        yield 1
        yield 2
        raise SessionError("chunk 3 is truncated")

    got = []
    with pytest.raises(SessionError, match="truncated"):
        for x in prefetched(items()):
            got.append(x)
    assert got == [1, 2]
    assert _threads() == 0


def test_early_close_stops_the_producer():
    produced = []

    def items():
        for i in range(10_000):
            produced.append(i)
            yield i

    it = prefetched(items(), depth=2)
    assert [next(it) for _ in range(3)] == [0, 1, 2]
    it.close()
    assert _threads() == 0
    assert len(produced) <= 3 + 2 + 1


def test_bad_depth():
    with pytest.raises(ValueError):
        list(prefetched([1], depth=0))


def test_session_frames_prefetched_equal_plain(tmp_path):
    from synergrasp.capture.camera import Intrinsics
    from synergrasp.capture.session import open_session
    from synergrasp.capture.writer import SessionWriter

    k = Intrinsics(width=32, height=24, fx=30.0, fy=30.0, cx=15.5, cy=11.5)
    rng = np.random.default_rng(0)
    path = tmp_path / "s.mcap"
    with SessionWriter(path, k) as w:
        for i in range(12):
            w.write(int(i * 33_333_333), rng.integers(0, 255, (24, 32, 3), dtype=np.uint8),
                    rng.uniform(0.5, 1.0, (24, 32)).astype(np.float32))
    with open_session(path) as r:
        plain = [(f.index, f.color, f.depth) for f in r.frames()]
        ahead = [(f.index, f.color, f.depth) for f in r.frames(prefetch=2)]
    assert [p[0] for p in plain] == [a[0] for a in ahead] == list(range(12))
    for (_, c0, d0), (_, c1, d1) in zip(plain, ahead):
        assert np.array_equal(c0, c1)
        np.testing.assert_array_equal(d0, d1)
