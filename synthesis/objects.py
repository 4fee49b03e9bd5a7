"""Objects to grasp: analytic solids with vectorised signed distance, closest point and normal.

The world frame (docs/conventions.md): origin on the table top, X along the reaching direction, Z up.
Every solid rests on or above the table (z ≥ 0). A scene is the object to grasp plus the
obstacles around it (the ball's stand); the table is the plane z = 0.

Sphere, cylinder and box are analytic (and have a compiled twin, ``_kernels.solid_sdf_nb``, for the
annealing kernels); triangle meshes (STL/OBJ/PLY via trimesh, metres) are read through their signed
distance field (distance_field.py: built once per mesh content and cached), which the same compiled
kernels read, so a mesh plans at the analytic objects' speed. A mesh need not be watertight: its
inside is where its winding number exceeds ½.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from synergrasp.errors import SynthesisError
from synergrasp.synthesis.distance_field import DistanceField, FieldSettings, build_field, cached_field, field_sdf


def _as_points(points) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), got {p.shape}")
    return p


class Solid:
    """Base of the analytic solids. Subclasses give ``sdf_and_gradient``."""

    kind: str = ""
    centre: np.ndarray
    #: Convex solids let a segment's clearance be found by a 1-D convex search (collisions.py).
    convex: bool = True

    def sdf_and_gradient(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (...,) m (negative inside) and its unit gradient (..., 3)."""
        raise NotImplementedError

    def signed_distance(self, points) -> np.ndarray:
        """Signed distance (...,) m of points (..., 3) m; negative inside."""
        return self.sdf_and_gradient(_as_points(points))[0]

    def normal(self, points) -> np.ndarray:
        """Outward unit normal (..., 3) of the surface point nearest each point (..., 3)."""
        return self.sdf_and_gradient(_as_points(points))[1]

    def closest_point(self, points) -> np.ndarray:
        """The nearest surface point (..., 3) m to each point (..., 3) m."""
        p = _as_points(points)
        d, g = self.sdf_and_gradient(p)
        return p - d[..., None] * g

    @property
    def radius(self) -> float:
        """The object's radius for the paper's Table I bounds (horizontal half-extent, m)."""
        raise NotImplementedError

    @property
    def bottom(self) -> float:
        """Lowest z of the solid (m)."""
        raise NotImplementedError

    @property
    def bounding_radius(self) -> float:
        """Radius (m) of a sphere about ``centre`` holding the solid."""
        raise NotImplementedError

    @property
    def top(self) -> float:
        """Highest z of the solid (m)."""
        raise NotImplementedError

    @property
    def volume(self) -> float:
        """The solid's volume (m³)."""
        raise NotImplementedError

    @property
    def mass_centre(self) -> np.ndarray:
        """Its centre of mass (3,) m at uniform density: ``centre`` for the symmetric solids."""
        return self.centre

    def at(self, centre) -> "Solid":
        """The same solid with its centre moved to ``centre`` (3,) m."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        raise NotImplementedError


@dataclass(frozen=True)
class Sphere(Solid):
    radius_m: float
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))
    kind: str = "sphere"

    def __post_init__(self):
        object.__setattr__(self, "centre", np.asarray(self.centre, dtype=float).reshape(3))
        if not np.isfinite(self.radius_m) or self.radius_m <= 0:
            raise SynthesisError(f"sphere radius must be positive, got {self.radius_m}")

    def sdf_and_gradient(self, points):
        v = points - self.centre
        r = np.linalg.norm(v, axis=-1)
        g = np.where(r[..., None] > 1e-12, v / np.maximum(r, 1e-12)[..., None], np.array([0.0, 0.0, 1.0]))
        return r - self.radius_m, g

    @property
    def radius(self):
        return self.radius_m

    @property
    def bottom(self):
        return float(self.centre[2] - self.radius_m)

    @property
    def bounding_radius(self):
        return self.radius_m

    @property
    def top(self):
        return float(self.centre[2] + self.radius_m)

    @property
    def volume(self):
        return float(4.0 / 3.0 * np.pi * self.radius_m ** 3)

    def at(self, centre):
        return Sphere(self.radius_m, centre)

    def to_dict(self):
        return {"kind": "sphere", "radius": self.radius_m, "centre": self.centre.tolist()}


@dataclass(frozen=True)
class Cylinder(Solid):
    """A capped cylinder with a vertical axis; ``centre`` is the middle of its axis."""

    radius_m: float
    height: float
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))
    kind: str = "cylinder"

    def __post_init__(self):
        object.__setattr__(self, "centre", np.asarray(self.centre, dtype=float).reshape(3))
        if not (np.isfinite(self.radius_m) and self.radius_m > 0 and np.isfinite(self.height) and self.height > 0):
            raise SynthesisError(f"cylinder radius and height must be positive, got r={self.radius_m}, h={self.height}")

    def sdf_and_gradient(self, points):
        v = points - self.centre
        rho = np.hypot(v[..., 0], v[..., 1])
        radial = np.where(
            rho[..., None] > 1e-12,
            np.stack([v[..., 0], v[..., 1], np.zeros_like(rho)], -1) / np.maximum(rho, 1e-12)[..., None],
            np.array([1.0, 0.0, 0.0]),
        )
        axial = np.stack([np.zeros_like(rho), np.zeros_like(rho), np.sign(v[..., 2]) + (v[..., 2] == 0)], -1)
        dr = rho - self.radius_m
        dz = np.abs(v[..., 2]) - self.height / 2
        outside = np.hypot(np.maximum(dr, 0), np.maximum(dz, 0))
        inside = np.minimum(np.maximum(dr, dz), 0.0)
        sd = outside + inside
        g_out = radial * np.maximum(dr, 0)[..., None] + axial * np.maximum(dz, 0)[..., None]
        g_out = g_out / np.maximum(outside, 1e-12)[..., None]
        g_in = np.where((dr >= dz)[..., None], radial, axial)
        g = np.where((outside > 0)[..., None], g_out, g_in)
        return sd, g

    @property
    def radius(self):
        return self.radius_m

    @property
    def bottom(self):
        return float(self.centre[2] - self.height / 2)

    @property
    def bounding_radius(self):
        return math.hypot(self.radius_m, self.height / 2)

    @property
    def top(self):
        return float(self.centre[2] + self.height / 2)

    @property
    def volume(self):
        return float(np.pi * self.radius_m ** 2 * self.height)

    def at(self, centre):
        return Cylinder(self.radius_m, self.height, centre)

    def to_dict(self):
        return {"kind": "cylinder", "radius": self.radius_m, "height": self.height, "centre": self.centre.tolist()}


@dataclass(frozen=True)
class Box(Solid):
    """An axis-aligned box; ``size`` (3,) full extents (m), ``centre`` its centre."""

    size: np.ndarray
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))
    kind: str = "box"

    def __post_init__(self):
        object.__setattr__(self, "centre", np.asarray(self.centre, dtype=float).reshape(3))
        object.__setattr__(self, "size", np.asarray(self.size, dtype=float).reshape(3))
        if not np.all(np.isfinite(self.size)) or np.any(self.size <= 0):
            raise SynthesisError(f"box size must be positive, got {self.size.tolist()}")

    def sdf_and_gradient(self, points):
        v = points - self.centre
        half = self.size / 2
        q = np.abs(v) - half
        sgn = np.where(v >= 0, 1.0, -1.0)
        qpos = np.maximum(q, 0)
        outside = np.linalg.norm(qpos, axis=-1)
        qmax = q.max(axis=-1)
        sd = outside + np.minimum(qmax, 0)
        g_out = sgn * qpos / np.maximum(outside, 1e-12)[..., None]
        axis = np.argmax(q, axis=-1)
        g_in = np.zeros_like(v)
        np.put_along_axis(g_in, axis[..., None], np.take_along_axis(sgn, axis[..., None], -1), -1)
        g = np.where((outside > 0)[..., None], g_out, g_in)
        return sd, g

    @property
    def radius(self):
        return float(max(self.size[0], self.size[1]) / 2)

    @property
    def bottom(self):
        return float(self.centre[2] - self.size[2] / 2)

    @property
    def bounding_radius(self):
        return float(np.linalg.norm(self.size / 2))

    @property
    def top(self):
        return float(self.centre[2] + self.size[2] / 2)

    @property
    def volume(self):
        return float(np.prod(self.size))

    def at(self, centre):
        return Box(self.size, centre)

    def to_dict(self):
        return {"kind": "box", "size": self.size.tolist(), "centre": self.centre.tolist()}


@dataclass(frozen=True, eq=False)
class Mesh(Solid):
    """A triangle mesh (metres, world frame); ``centre`` is the centre of its bounding box.

    Signed distance, closest point and normal come from its distance field (negative inside, trilinear
    between the field's nodes, ≤ 0.5 mm off within 1 cm of the surface). Meshes are not assumed
    convex, nor watertight. ``sha256`` is the content hash of the file it was read from.
    """

    mesh: object  # trimesh.Trimesh
    source: str = ""
    field: DistanceField | None = None
    sha256: str = ""
    kind: str = "mesh"
    convex: bool = False

    def __post_init__(self):
        m = self.mesh
        if m is None or len(getattr(m, "faces", ())) == 0:
            raise SynthesisError(f"mesh {self.source}: no triangles")
        if not np.all(np.isfinite(m.vertices)):
            raise SynthesisError(f"mesh {self.source}: non-finite vertices")
        if not np.all(m.extents > 1e-4):
            raise SynthesisError(f"mesh {self.source}: degenerate (flat) extents {np.round(m.extents, 6).tolist()} m")
        if self.field is None:
            object.__setattr__(self, "field", build_field(m.vertices, m.faces, FieldSettings(), self.source or "mesh"))

    @property
    def centre(self) -> np.ndarray:
        return np.asarray(self.mesh.bounds.mean(axis=0), dtype=float)

    def sdf_and_gradient(self, points):
        return field_sdf(self.field, points)

    @property
    def radius(self):
        return float(max(self.mesh.extents[0], self.mesh.extents[1]) / 2)

    @property
    def bottom(self):
        return float(self.mesh.bounds[0, 2])

    @property
    def bounding_radius(self):
        return float(np.linalg.norm(self.mesh.vertices - self.centre, axis=-1).max())

    @property
    def top(self):
        return float(self.mesh.bounds[1, 2])

    @property
    def volume(self):
        """The field's inside nodes × spacing³: defined for meshes with holes too."""
        return float((self.field.values < 0).sum()) * self.field.spacing ** 3

    @property
    def mass_centre(self):
        """The mean of the field's inside nodes (m)."""
        inside = np.argwhere(self.field.values < 0)
        return self.field.origin + self.field.spacing * inside.mean(axis=0)

    def at(self, centre):
        delta = np.asarray(centre, dtype=float).reshape(3) - self.centre
        moved = self.mesh.copy()
        moved.apply_translation(delta)
        return Mesh(moved, self.source, self.field.moved(delta), self.sha256)

    def to_dict(self):
        return {"kind": "mesh", "file": self.source, "sha256": self.sha256, "extents": self.mesh.extents.tolist(),
                "centre": self.centre.tolist()}


#: The largest extent (m) a mesh may have: a graspable object, in metres (a file in millimetres reads 1000× too large).
MAX_MESH_EXTENT_M = 1.0


def load_mesh(path: str | Path, field: FieldSettings = FieldSettings()) -> Mesh:
    """Read an STL/OBJ/PLY mesh in metres, placed standing on the table with its centre over the origin;
    its distance field from the cache (by the file's content hash) or built and cached."""
    import hashlib
    import io

    import trimesh

    path = Path(path)
    if not path.is_file():
        raise SynthesisError(f"{path}: no such mesh file")
    data = path.read_bytes()
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=path.suffix.lstrip(".").lower(), process=True, force="mesh")
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for unreadable files
        raise SynthesisError(f"{path}: not a readable mesh ({type(exc).__name__}: {exc})".rstrip()) from None
    if isinstance(loaded, trimesh.Scene):
        geoms = list(loaded.geometry.values())
        loaded = trimesh.util.concatenate(geoms) if geoms else None
    if loaded is None or not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise SynthesisError(f"{path}: the mesh is empty (no triangles)")
    if not np.all(np.isfinite(loaded.vertices)):
        raise SynthesisError(f"{path}: non-finite vertices")
    if float(np.max(loaded.extents)) > MAX_MESH_EXTENT_M:
        raise SynthesisError(f"{path}: extents {np.round(loaded.extents, 3).tolist()} m — larger than "
                             f"{MAX_MESH_EXTENT_M:g} m: meshes must be in metres")
    if not np.all(loaded.extents > 1e-4):
        raise SynthesisError(f"{path}: degenerate (flat) extents {np.round(loaded.extents, 6).tolist()} m")
    sha = hashlib.sha256(data).hexdigest()
    mesh = Mesh(loaded, str(path), cached_field(sha, loaded.vertices, loaded.faces, field, str(path)), sha)
    low = mesh.mesh.bounds[0]
    return mesh.at([0.0, 0.0, mesh.centre[2] - low[2]])


def mesh_scene(path: str | Path, at=None) -> "Scene":
    """A scene holding the mesh in ``path`` (on the table at the origin, or centred at ``at``)."""
    mesh = load_mesh(path)
    return Scene(Path(path).stem, mesh if at is None else mesh.at(at))


@dataclass(frozen=True)
class Scene:
    """The object to grasp, the obstacles beside it (stand), and the table plane z = 0."""

    name: str
    target: Solid
    obstacles: tuple[Solid, ...] = ()

    def __post_init__(self):
        if self.target.bottom < -1e-9:
            raise SynthesisError(f"{self.name}: the object reaches below the table (bottom z = {self.target.bottom:.4f} m)")

    def solids(self) -> tuple[Solid, ...]:
        return (self.target,) + tuple(self.obstacles)

    def moved_to(self, centre) -> "Scene":
        """The scene with the target's centre at ``centre`` (3,) m; a stand follows and is resized."""
        centre = np.asarray(centre, dtype=float).reshape(3)
        if not np.all(np.isfinite(centre)):
            raise SynthesisError("object placement must be finite")
        target = self.target.at(centre)
        obstacles = tuple(_stand_under(target) for _ in self.obstacles[:1]) if self.obstacles else ()
        return Scene(self.name, target, obstacles)


STAND_RADIUS = 0.008


def _stand_under(target: Solid) -> Cylinder:
    """A thin vertical stand from the table to the underside of ``target``."""
    height = target.bottom
    if height <= 1e-4:
        raise SynthesisError("a stand needs the object above the table")
    return Cylinder(STAND_RADIUS, height, [target.centre[0], target.centre[1], height / 2])


def _on_stand(name: str, target: Solid) -> Scene:
    return Scene(name, target, (_stand_under(target),))


#: The named objects and their default placement in the world.
CATALOGUE: dict[str, Scene] = {
    "ball": _on_stand("ball", Sphere(0.03, [0.0, 0.0, 0.13])),
    "cylinder": Scene("cylinder", Cylinder(0.04, 0.22, [0.0, 0.0, 0.11])),
    "box": Scene("box", Box([0.06, 0.09, 0.16], [0.0, 0.0, 0.08])),
    "can": Scene("can", Cylinder(0.033, 0.122, [0.0, 0.0, 0.061])),
    "bottle": Scene("bottle", Cylinder(0.035, 0.25, [0.0, 0.0, 0.125])),
    "tennis_ball": _on_stand("tennis_ball", Sphere(0.0335, [0.0, 0.0, 0.12])),
    "cube": Scene("cube", Box([0.05, 0.05, 0.05], [0.0, 0.0, 0.025])),
}


def catalogue_scene(name: str, at=None) -> Scene:
    """The named object's scene, optionally with its centre moved to ``at`` (3,) m."""
    try:
        scene = CATALOGUE[name]
    except KeyError:
        raise SynthesisError(f"unknown object {name!r}; the catalogue has {', '.join(CATALOGUE)}") from None
    return scene if at is None else scene.moved_to(at)


MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off")


def load_scene(name: str, at=None) -> Scene:
    """A catalogue object by name, or a mesh file (metres) by its path."""
    if Path(name).suffix.lower() in MESH_SUFFIXES:
        return mesh_scene(name, at)
    return catalogue_scene(name, at)


# --- Compiled signed distance for the analytic solids (the annealing kernels' inner loop) ---------
#: Row layout of a packed solid: kind, centre (3), three shape numbers, bounding radius about the centre;
#: a mesh's row goes on with its distance field (_field_kernels.FIELD_HEADER).
SPHERE, CYLINDER, BOX, MESH = 0, 1, 2, 3


def pack_solids(solids) -> np.ndarray:
    """The solids as an (n, 8) array for the compiled kernels (see ``_kernels.solid_sdf_nb``), wider when a
    mesh is among them (every row padded to the widest).

    Sphere: (r, 0, 0); cylinder: (r, h/2, 0); box: half sizes; mesh: its field's node counts, then
    after the bounding radius the field's origin (3), spacing and node values.
    """
    rows = []
    for s in solids:
        c = s.centre
        if isinstance(s, Sphere):
            rows.append([SPHERE, *c, s.radius_m, 0.0, 0.0, s.radius_m])
        elif isinstance(s, Cylinder):
            rows.append([CYLINDER, *c, s.radius_m, s.height / 2, 0.0, math.hypot(s.radius_m, s.height / 2)])
        elif isinstance(s, Box):
            h = s.size / 2
            rows.append([BOX, *c, *h, float(np.linalg.norm(h))])
        elif isinstance(s, Mesh):
            f = s.field
            rows.append(np.concatenate([[MESH, *c, *f.values.shape, s.bounding_radius, *f.origin, f.spacing],
                                        f.values.ravel()]))
        else:
            raise SynthesisError(f"a {s.kind} has no compiled signed distance")
    width = max((len(r) for r in rows), default=8)
    out = np.zeros((len(rows), width))
    for k, r in enumerate(rows):
        out[k, :len(r)] = r
    return out
