"""A mesh set of our own for the benchmarks: procedural shapes 6–12 cm, convex and not, some open.

Made with trimesh's primitives and booleans (manifold3d); "open" ones have faces removed or are
overlapping parts never merged, as scans and CAD exports often are. :func:`mesh_figures` measures
the distance field (build time, accuracy against trimesh's exact distances) and planning on them.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np


def _shapes() -> dict:
    import trimesh
    from trimesh.creation import box, capsule, cone, cylinder, icosphere, torus

    def upright(m):
        m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
        return m

    def holed(m, n, seed):
        keep = np.ones(len(m.faces), dtype=bool)
        keep[np.random.default_rng(seed).choice(len(keep), n, replace=False)] = False
        m.update_faces(keep)
        return m

    cup = trimesh.boolean.difference([cylinder(0.04, 0.10, sections=48),
                                      cylinder(0.033, 0.10, sections=48).apply_translation([0, 0, 0.01])], engine="manifold")
    lshape = trimesh.boolean.union([box([0.09, 0.03, 0.06]), box([0.03, 0.03, 0.10]).apply_translation([0.03, 0, 0.02])],
                                   engine="manifold")
    bottle = trimesh.util.concatenate([cylinder(0.035, 0.08, sections=40),
                                       cylinder(0.015, 0.04, sections=24).apply_translation([0, 0, 0.055])])
    open_can = cylinder(0.033, 0.11, sections=48)
    open_can.update_faces(open_can.face_normals[:, 2] < 0.99)          # no lid
    return {  # name: (mesh, convex, watertight)
        "box": (box([0.06, 0.08, 0.10]), True, True),
        "cylinder": (cylinder(0.035, 0.11, sections=48), True, True),
        "sphere": (icosphere(3, 0.04), True, True),
        "capsule": (capsule(0.06, 0.03), True, True),
        "cone": (cone(0.045, 0.10, sections=48), True, True),
        "ring": (upright(torus(0.035, 0.014, 48, 24)), False, True),
        "cup": (cup, False, True),
        "l_block": (lshape, False, True),
        "bottle_parts": (bottle, False, False),
        "open_can": (open_can, True, False),
        "holed_box": (holed(box([0.07, 0.07, 0.07]).subdivide().subdivide(), 6, 1), True, False),
        "holed_sphere": (holed(icosphere(3, 0.035), 10, 2), True, False),
    }


def mesh_set(folder: Path) -> list[tuple[str, Path, bool, bool]]:
    """The set written as STL files into ``folder``: (name, path, convex, watertight) each."""
    out = []
    for name, (mesh, convex, watertight) in _shapes().items():
        path = Path(folder) / f"{name}.stl"
        mesh.export(path)
        out.append((name, path, convex, watertight))
    return out


def _field_error_mm(mesh, field, rng) -> float:
    """The field's largest distance error (mm) on points within 1 cm of the surface, against
    trimesh's exact unsigned distance (the sign is tested apart: open meshes have no exact one)."""
    import trimesh

    from synergrasp.synthesis.distance_field import field_sdf

    s, _ = trimesh.sample.sample_surface(mesh, 1500, seed=int(rng.integers(1 << 30)))
    p = s + rng.normal(scale=0.004, size=s.shape)
    _, exact, _ = trimesh.proximity.closest_point(mesh, p)
    near = exact < 0.01
    return float(np.abs(np.abs(field_sdf(field, p[near])[0]) - exact[near]).max() * 1e3)


def mesh_figures(quick: bool = False) -> dict:
    """Distance-field build time (first plan, field included) and accuracy, and planning time with the
    field cached, over the mesh set; seeds 1.. per mesh. Times: this thread's CPU ms and wall ms."""
    from synergrasp.synthesis.objects import Scene, load_mesh
    from synergrasp.synthesis.planner import PlannerSettings, load_synergies, plan

    syn = load_synergies()
    rng = np.random.default_rng(0)
    rows = []
    before = os.environ.get("XDG_CACHE_HOME")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["XDG_CACHE_HOME"] = str(Path(tmp) / "cache")        # an unseen mesh: its field is built
        try:
            shapes = mesh_set(Path(tmp))
            for name, path, convex, watertight in shapes[:4] if quick else shapes:
                c0, t0 = time.thread_time(), time.perf_counter()
                mesh = load_mesh(path)
                first = plan(Scene(name, mesh), syn, PlannerSettings(seed=1))
                first_cpu, first_wall = 1e3 * (time.thread_time() - c0), 1e3 * (time.perf_counter() - t0)
                cached = []
                for seed in (2, 3) if quick else (2, 3, 4, 5):
                    p = plan(Scene(name, load_mesh(path)), syn, PlannerSettings(seed=seed))
                    cached.append(p.timings)
                rows.append({
                    "mesh": name, "triangles": int(len(mesh.mesh.faces)), "convex": convex, "watertight": watertight,
                    "field_build_cpu_ms": 1e3 * mesh.field.build_cpu_s, "field_build_ms": 1e3 * mesh.field.build_s,
                    "field_max_error_mm": _field_error_mm(mesh.mesh, mesh.field, rng),
                    "first_plan_cpu_ms": first_cpu, "first_plan_ms": first_wall,
                    "anneal_cpu_ms": float(np.median([t["anneal_cpu_ms"] for t in cached])),
                    "plan_cpu_ms": float(np.median([t["total_cpu_ms"] - t["field_cpu_ms"] for t in cached])),
                    "holds": bool(first.selection.get("holds")),
                })
        finally:
            if before is None:
                os.environ.pop("XDG_CACHE_HOME", None)
            else:
                os.environ["XDG_CACHE_HOME"] = before
    return {
        "meshes": len(rows),
        "median_anneal_cpu_ms": float(np.median([r["anneal_cpu_ms"] for r in rows])),
        "median_plan_cpu_ms": float(np.median([r["plan_cpu_ms"] for r in rows])),
        "median_field_build_cpu_ms": float(np.median([r["field_build_cpu_ms"] for r in rows])),
        "max_first_plan_cpu_ms": float(max(r["first_plan_cpu_ms"] for r in rows)),
        "field_max_error_mm": float(max(r["field_max_error_mm"] for r in rows)),
        "rows": rows,
    }
