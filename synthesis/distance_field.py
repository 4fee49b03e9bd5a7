"""A mesh's signed distance field: built once per mesh, cached on disk, read by the compiled kernels.

The grid covers the mesh's bounding box and ``margin_m`` (12 mm) around it at ``spacing_m`` (1.5 mm);
distances are trilinear between nodes and normals the gradient of that interpolant, so the
annealing and closing kernels read a mesh as cheaply as an analytic solid (a few grid reads a
point). Building it:

1. unsigned distance: exact point–triangle distances for the nodes within 1.75 spacings of each
   triangle (a narrow band), then carried outwards by closest-point passes (a vector distance
   transform): each node beyond the band takes the nearest of its neighbours' exact surface points;
2. sign: a node inside when the mesh's generalised winding number there exceeds ½ (libigl's fast
   winding number), which defines an inside for meshes with holes or gaps too (scans, CAD); the band's
   nodes are signed one by one, the rest per connected region (the band separates inside from
   outside) when a sample of its nodes agrees, else node by node (a hole wider than the band). A mesh none of whose nodes is inside (an open
   sheet) has no inside and is refused.

Accuracy (tests/test_objects.py against trimesh's exact distances): ≤ 0.5 mm within 1 cm of the
surface. Beyond the grid (``margin_m`` out) the distance is measured to the surface point nearest the
clamped point, an upper bound that is exact in the limit of a far point.

The cache: ``$XDG_CACHE_HOME/synergrasp/fields`` (else ``~/.cache/synergrasp/fields``), one file per
mesh content (sha256 of the file's bytes) and grid setting, in the mesh file's own frame; a file that
does not read back whole and consistent is rebuilt.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import SynthesisError
from synergrasp.synthesis._field_kernels import propagate_nb, splat_band_nb

FIELD_VERSION = 2
#: Nodes of each region between the band's walls whose winding number is sampled; when they disagree
#: (inside and outside meet through a hole wider than the band) every node of the region is evaluated.
REGION_SAMPLES = 64


@dataclass(frozen=True)
class FieldSettings:
    spacing_m: float = 0.0015
    margin_m: float = 0.012          # ≥ 1 cm: the stated accuracy holds in the grid
    band_cells: float = 1.75         # exact distances this many spacings around each triangle (≥ √3:
    #                                  every corner of a cell the surface crosses)
    sweeps: int = 1                  # closest-point passes (forward and backward)
    max_nodes: int = 12_000_000      # a grid larger than this is refused (memory)

    def __post_init__(self):
        check_fields(self, SynthesisError, positive=("spacing_m", "band_cells"), non_negative=("margin_m",), at_least={"sweeps": 1, "max_nodes": 1})


@dataclass(frozen=True, eq=False)
class DistanceField:
    """Signed distances ``values`` (nx, ny, nz) m at nodes ``origin + spacing·(i, j, k)``."""

    origin: np.ndarray
    spacing: float
    values: np.ndarray
    build_s: float = 0.0             # wall time it took to build (or to read from the cache)
    build_cpu_s: float = 0.0         # and this thread's CPU time
    cached: bool = False

    def moved(self, delta) -> "DistanceField":
        return DistanceField(self.origin + np.asarray(delta, dtype=float), self.spacing, self.values,
                             self.build_s, self.build_cpu_s, self.cached)


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "synergrasp"


def field_sdf(field: DistanceField, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (...,) m and unit gradient (..., 3) at points (..., 3) m; the numpy twin of
    :func:`synergrasp.synthesis._field_kernels.field_sdf_nb`."""
    p = np.asarray(points, dtype=float)
    shape = p.shape[:-1]
    p = p.reshape(-1, 3)
    vals = field.values
    n = np.array(vals.shape)
    h = field.spacing
    raw = (p - field.origin) / h
    uvw = np.clip(raw, 0.0, n - 1.0)
    ijk = np.minimum(uvw.astype(np.int64), n - 2)
    f = uvw - ijk
    i, j, k = ijk.T
    fu, fv, fw = f.T
    c = {(a, b, e): vals[i + a, j + b, k + e] for a in (0, 1) for b in (0, 1) for e in (0, 1)}
    c00 = c[0, 0, 0] + (c[0, 0, 1] - c[0, 0, 0]) * fw
    c01 = c[0, 1, 0] + (c[0, 1, 1] - c[0, 1, 0]) * fw
    c10 = c[1, 0, 0] + (c[1, 0, 1] - c[1, 0, 0]) * fw
    c11 = c[1, 1, 0] + (c[1, 1, 1] - c[1, 1, 0]) * fw
    c0 = c00 + (c01 - c00) * fv
    c1 = c10 + (c11 - c10) * fv
    d = c0 + (c1 - c0) * fu
    g = np.stack([(c1 - c0) / h, ((1 - fu) * (c01 - c00) + fu * (c11 - c10)) / h,
                  ((1 - fu) * ((1 - fv) * (c[0, 0, 1] - c[0, 0, 0]) + fv * (c[0, 1, 1] - c[0, 1, 0]))
                   + fu * ((1 - fv) * (c[1, 0, 1] - c[1, 0, 0]) + fv * (c[1, 1, 1] - c[1, 1, 0]))) / h], -1)
    norm = np.linalg.norm(g, axis=-1)
    g = np.where((norm > 1e-12)[:, None], g / np.maximum(norm, 1e-12)[:, None], np.array([0.0, 0.0, 1.0]))
    q = field.origin + uvw * h
    beyond = np.any(raw != uvw, axis=-1)
    if beyond.any():
        r = p[beyond] - (q[beyond] - d[beyond, None] * g[beyond])
        rn = np.linalg.norm(r, axis=-1)
        ok = rn > 1e-12
        idx = np.flatnonzero(beyond)[ok]
        d[idx] = rn[ok]
        g[idx] = r[ok] / rn[ok, None]
    return d.reshape(shape), g.reshape(shape + (3,))


def _winding_inside(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    import igl

    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    w = igl.fast_winding_number(np.ascontiguousarray(vertices, dtype=float), np.ascontiguousarray(faces, dtype=np.int64),
                                np.ascontiguousarray(points, dtype=float))
    return np.asarray(w) > 0.5


def build_field(vertices: np.ndarray, faces: np.ndarray, settings: FieldSettings = FieldSettings(),
                source: str = "mesh") -> DistanceField:
    """The signed distance field of a triangle mesh (vertices (V, 3) m, faces (F, 3) int)."""
    from scipy import ndimage

    t0, c0 = time.perf_counter(), time.thread_time()
    V = np.ascontiguousarray(vertices, dtype=float)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    h = float(settings.spacing_m)
    lo = V.min(0) - settings.margin_m
    n = np.ceil((V.max(0) + settings.margin_m - lo) / h).astype(int) + 1
    if int(np.prod(n)) > settings.max_nodes:
        raise SynthesisError(f"{source}: a distance field of {n.tolist()} nodes at {h * 1e3:.1f} mm is too large "
                             f"(extents {np.round(V.max(0) - V.min(0), 3).tolist()} m)")
    dist = np.full(tuple(n), np.inf)
    closest = np.zeros(tuple(n) + (3,))
    splat_band_nb(V, F, lo, h, dist, closest, settings.band_cells * h)
    band = np.isfinite(dist)
    propagate_nb(dist, closest, lo, h, settings.sweeps)
    grid = np.stack(np.meshgrid(*(lo[d] + h * np.arange(n[d]) for d in range(3)), indexing="ij"), -1)
    inside = np.zeros(tuple(n), dtype=bool)
    near = band & (dist <= settings.band_cells * h)
    inside[near] = _winding_inside(V, F, grid[near])
    labels, count = ndimage.label(~near)
    if count:
        rng = np.random.default_rng(0)
        flat = labels.ravel()
        order = np.argsort(flat, kind="stable")
        bounds = np.searchsorted(flat[order], np.arange(1, count + 2))
        samples, owners = [], []
        for r in range(count):
            members = order[bounds[r]:bounds[r + 1]]
            pick = members if len(members) <= REGION_SAMPLES else rng.choice(members, REGION_SAMPLES, replace=False)
            samples.append(pick)
            owners.append(np.full(len(pick), r + 1))
        samples, owners = np.concatenate(samples), np.concatenate(owners)
        points = grid.reshape(-1, 3)
        votes = _winding_inside(V, F, points[samples])
        share = np.bincount(owners, weights=votes, minlength=count + 1) / np.maximum(np.bincount(owners, minlength=count + 1), 1)
        flat_inside = inside.ravel()
        for r in range(1, count + 1):
            members = order[bounds[r - 1]:bounds[r]]
            if share[r] in (0.0, 1.0):      # a region the band closes off: one sign
                flat_inside[members] = share[r] == 1.0
            else:                           # inside and outside meet through a hole: node by node
                flat_inside[members] = _winding_inside(V, F, points[members])
        inside = flat_inside.reshape(inside.shape)
    if not inside.any():
        raise SynthesisError(f"{source}: no inside can be defined (an open surface: its winding number nowhere exceeds ½)")
    values = np.where(inside, -dist, dist)
    return DistanceField(lo, h, values, time.perf_counter() - t0, time.thread_time() - c0, False)


def _cache_path(sha256: str, settings: FieldSettings) -> Path:
    key = f"{sha256}-{settings.spacing_m:.6g}-{settings.margin_m:.6g}-{settings.band_cells:.3g}-{settings.sweeps}-v{FIELD_VERSION}"
    return cache_dir() / "fields" / f"{key}.npz"


def _read_cached(path: Path, sha256: str, settings: FieldSettings) -> DistanceField | None:
    """The cached field, or None when it is absent, unreadable or does not match (then it is rebuilt)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["sha256"]) != sha256 or int(z["version"]) != FIELD_VERSION \
                    or not np.isclose(float(z["spacing"]), settings.spacing_m):
                return None
            values = np.array(z["values"], dtype=float)
            origin = np.array(z["origin"], dtype=float)
            checksum = str(z["values_sha256"])
    except Exception:  # noqa: BLE001 - any unreadable cache entry is rebuilt
        return None
    if values.ndim != 3 or min(values.shape) < 2 or origin.shape != (3,) or not np.all(np.isfinite(values)) \
            or hashlib.sha256(values.tobytes()).hexdigest() != checksum:
        return None
    return DistanceField(origin, settings.spacing_m, values)


def cached_field(sha256: str, vertices: np.ndarray, faces: np.ndarray, settings: FieldSettings = FieldSettings(),
                 source: str = "mesh") -> DistanceField:
    """The field of the mesh whose file content hashes to ``sha256``: from the cache, else built and stored."""
    t0, c0 = time.perf_counter(), time.thread_time()
    path = _cache_path(sha256, settings)
    hit = _read_cached(path, sha256, settings) if path.is_file() else None
    if hit is not None:
        return DistanceField(hit.origin, hit.spacing, hit.values, time.perf_counter() - t0, time.thread_time() - c0, True)
    field = build_field(vertices, faces, settings, source)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, sha256=sha256, version=FIELD_VERSION, spacing=field.spacing, origin=field.origin,
                     values=field.values, values_sha256=hashlib.sha256(field.values.tobytes()).hexdigest())
        os.replace(tmp, path)
    except OSError:
        pass    # a read-only cache only costs the next run the build
    return DistanceField(field.origin, field.spacing, field.values, time.perf_counter() - t0, time.thread_time() - c0, False)
