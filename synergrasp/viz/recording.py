"""Rerun recordings (``--rrd FILE``): opening, closing and reading them back.

A recording is written to a temporary name beside the target and renamed when it is closed
(:func:`synergrasp.atomic.atomic_path`), so an interrupted command never leaves a half-written
``.rrd`` under the requested name, and a killed one's temporary file goes on the next run.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator

from synergrasp.atomic import atomic_path
from synergrasp.errors import FormatError


@contextlib.contextmanager
def recording(path: str | os.PathLike, application_id: str = "synergrasp") -> Iterator["object"]:
    """Yield a ``rerun.RecordingStream`` saving to ``path``; the file appears when the block ends."""
    import rerun as rr

    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(application_id)
        rec.save(str(tmp))
        try:
            yield rec
            rec.flush()
        finally:
            rec.disconnect()


def entity_paths(path: str | os.PathLike) -> set[str]:
    """The entity paths logged in a recording (read back with rerun's own reader)."""
    from rerun.chunk import RrdReader

    if not Path(path).is_file():
        raise FormatError(f"{path}: no such recording")
    try:
        chunks = RrdReader(str(path)).stream().to_chunks()
    except (ValueError, OSError, RuntimeError) as exc:
        raise FormatError(f"{path}: not a rerun recording ({exc})") from None
    return {c.entity_path for c in chunks if not c.entity_path.startswith("/__")}


def depth_image(depth):
    """A rerun depth image of a depth frame (H, W) m, NaN invalid, as 16-bit millimetres (half the
    bytes of float32, and it compresses: what keeps a recording small enough to open)."""
    import numpy as np
    import rerun as rr

    mm = np.nan_to_num(np.asarray(depth, dtype=float) * 1000.0, nan=0.0).clip(0, 65535).astype(np.uint16)
    return rr.DepthImage(mm, meter=1000.0)
