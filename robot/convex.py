"""Convex decomposition of a mesh object for MuJoCo (whose mesh collisions are convex): CoACD.

MuJoCo collides a mesh geom as its convex hull, so a non-convex object (a mug, a torus) is given to
it as the convex parts of CoACD's approximate convex decomposition, each a geom of the object's
body. The parts are cached like the distance field: by the mesh file's content hash in
``$XDG_CACHE_HOME/synergrasp/convex`` (else ``~/.cache/synergrasp/convex``), relative to the mesh's
bounding-box centre; a file that does not read back whole is rebuilt.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import RobotError
from synergrasp.synthesis.distance_field import cache_dir

DECOMPOSITION_VERSION = 1


@dataclass(frozen=True)
class DecompositionSettings:
    """CoACD's settings: concavity threshold (lower: more, tighter parts), parts at most."""

    threshold: float = 0.08
    max_parts: int = 12
    resolution: int = 1000
    preprocess_resolution: int = 30
    mcts_iterations: int = 60

    def __post_init__(self):
        check_fields(self, RobotError, positive=("threshold",), at_least={"max_parts": 1, "resolution": 1, "preprocess_resolution": 1, "mcts_iterations": 1})


def _path(sha256: str, s: DecompositionSettings) -> "os.PathLike":
    key = f"{sha256}-{s.threshold:g}-{s.max_parts}-{s.resolution}-{s.preprocess_resolution}-{s.mcts_iterations}-v{DECOMPOSITION_VERSION}"
    return cache_dir() / "convex" / f"{key}.npz"


def _read(path) -> list[tuple[np.ndarray, np.ndarray]] | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            count = int(z["count"])
            parts = [(np.array(z[f"v{k}"], dtype=float), np.array(z[f"f{k}"], dtype=np.int64)) for k in range(count)]
            checksum = str(z["checksum"])
    except Exception:  # noqa: BLE001 - any unreadable cache entry is rebuilt
        return None
    if not parts or _checksum(parts) != checksum:
        return None
    return parts


def _checksum(parts) -> str:
    h = hashlib.sha256()
    for v, f in parts:
        h.update(np.ascontiguousarray(v, dtype=float).tobytes())
        h.update(np.ascontiguousarray(f, dtype=np.int64).tobytes())
    return h.hexdigest()


def convex_parts(sha256: str, vertices: np.ndarray, faces: np.ndarray,
                 settings: DecompositionSettings = DecompositionSettings()) -> list[tuple[np.ndarray, np.ndarray]]:
    """The convex parts [(vertices (n, 3) m, faces (m, 3))] of a mesh, relative to its bounding-box centre."""
    import coacd

    path = _path(sha256, settings)
    if path.is_file():
        hit = _read(path)
        if hit is not None:
            return hit
    v = np.asarray(vertices, dtype=float)
    v = v - 0.5 * (v.min(0) + v.max(0))
    coacd.set_log_level("error")
    raw = coacd.run_coacd(coacd.Mesh(v, np.asarray(faces, dtype=np.int64)), threshold=settings.threshold,
                          max_convex_hull=settings.max_parts, resolution=settings.resolution,
                          preprocess_resolution=settings.preprocess_resolution, mcts_iterations=settings.mcts_iterations,
                          seed=0)
    parts = [(np.asarray(pv, dtype=float), np.asarray(pf, dtype=np.int64)) for pv, pf in raw if len(pf) >= 4]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        arrays = {f"v{k}": pv for k, (pv, _) in enumerate(parts)} | {f"f{k}": pf for k, (_, pf) in enumerate(parts)}
        with open(tmp, "wb") as fh:
            np.savez(fh, count=len(parts), checksum=_checksum(parts), **arrays)
        os.replace(tmp, path)
    except OSError:
        pass    # a read-only cache only costs the next run the decomposition
    return parts
