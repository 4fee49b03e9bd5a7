"""Meshes through their signed distance field: accuracy, sign of open meshes, the cache, the kernels."""

from __future__ import annotations

import numpy as np
import pytest

from synergrasp.errors import SynthesisError
from synergrasp.synthesis.distance_field import FieldSettings, build_field, cached_field, field_sdf

trimesh = pytest.importorskip("trimesh")


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    """Each test its own cache folder."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def _near_surface(mesh, n, rng):
    """Points within 1 cm of the surface and trimesh's exact signed distance (negative inside)."""
    s, _ = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(1 << 30)))
    p = s + rng.normal(scale=0.004, size=s.shape)
    exact = -trimesh.proximity.signed_distance(mesh, p)        # trimesh: positive inside
    keep = np.abs(exact) < 0.01
    return p[keep], exact[keep]


@pytest.mark.parametrize("shape", ["box", "torus", "capsule"])
def test_the_field_agrees_with_exact_distances_within_half_a_millimetre(shape, rng):
    mesh = {"box": lambda: trimesh.creation.box([0.06, 0.09, 0.12]),
            "torus": lambda: trimesh.creation.torus(0.035, 0.012, 48, 24),       # not convex
            "capsule": lambda: trimesh.creation.capsule(0.08, 0.03)}[shape]()
    field = build_field(mesh.vertices, mesh.faces)
    p, exact = _near_surface(mesh, 1500, rng)
    d, g = field_sdf(field, p)
    assert np.abs(d - exact).max() <= 5e-4
    # the normals: the gradient points away from the nearest surface point, within a few degrees
    closest, _, _ = trimesh.proximity.closest_point(mesh, p)
    away = (p - closest) * np.sign(exact)[:, None]
    far = np.linalg.norm(away, axis=1) > 2e-3
    cos = np.einsum("ij,ij->i", g[far], away[far] / np.linalg.norm(away[far], axis=1, keepdims=True))
    assert np.median(cos) > 0.99


def test_the_compiled_field_reads_as_the_numpy_one(rng):
    from synergrasp.synthesis._kernels import solid_sdf_nb
    from synergrasp.synthesis.objects import Mesh, pack_solids

    mesh = trimesh.creation.torus(0.035, 0.012, 32, 16)
    solid = Mesh(mesh, "torus")
    row = pack_solids([solid])[0]
    p = rng.uniform(-0.08, 0.08, (300, 3))                     # inside the grid and beyond it
    d, g = solid.sdf_and_gradient(p)
    compiled = np.array([solid_sdf_nb(row, *q) for q in p])
    np.testing.assert_allclose(compiled[:, 0], d, atol=1e-12)
    np.testing.assert_allclose(compiled[:, 1:], g, atol=1e-9)


def test_a_mesh_with_holes_gets_a_consistent_inside(rng):
    closed = trimesh.creation.icosphere(3, 0.04)
    holed = closed.copy()
    keep = np.ones(len(holed.faces), dtype=bool)
    keep[rng.choice(len(keep), 12, replace=False)] = False      # twelve triangles missing (a scan's gaps)
    holed.update_faces(keep)
    assert not holed.is_watertight
    a, b = build_field(closed.vertices, closed.faces), build_field(holed.vertices, holed.faces)
    p = rng.uniform(-0.055, 0.055, (4000, 3))
    r = np.linalg.norm(p, axis=1)
    clear = np.abs(r - 0.04) > 0.002                           # away from the surface and its gaps
    da, db = field_sdf(a, p[clear])[0], field_sdf(b, p[clear])[0]
    assert np.all(np.sign(db) == np.sign(r[clear] - 0.04))
    assert np.all(np.sign(da) == np.sign(db))


def test_an_open_sheet_is_refused_in_one_line():
    vertices = np.array([[0, 0, 0], [0.06, 0, 0], [0.06, 0.06, 0.0], [0, 0.06, 0.015]])
    with pytest.raises(SynthesisError, match="no inside can be defined") as err:
        build_field(vertices, np.array([[0, 1, 2], [0, 2, 3]]), source="sheet.stl")
    assert "\n" not in str(err.value)


def test_the_cache_is_read_back_and_a_corrupt_or_stale_entry_rebuilt(tmp_path):
    from synergrasp.synthesis.distance_field import _cache_path, cache_dir

    mesh = trimesh.creation.box([0.05, 0.06, 0.07])
    first = cached_field("abc", mesh.vertices, mesh.faces)
    path = _cache_path("abc", FieldSettings())
    assert not first.cached and path.is_file() and path.is_relative_to(cache_dir())
    assert cache_dir() == tmp_path / "cache" / "synergrasp"
    again = cached_field("abc", mesh.vertices, mesh.faces)
    assert again.cached and np.array_equal(again.values, first.values)
    path.write_bytes(path.read_bytes()[:100])                   # truncated: rebuilt
    rebuilt = cached_field("abc", mesh.vertices, mesh.faces)
    assert not rebuilt.cached and np.array_equal(rebuilt.values, first.values)
    other = trimesh.creation.box([0.03, 0.03, 0.03])            # another mesh's field under this key: rebuilt
    stale = cached_field("xyz", other.vertices, other.faces)
    _cache_path("xyz", FieldSettings()).replace(path)
    fixed = cached_field("abc", mesh.vertices, mesh.faces)
    assert not fixed.cached and np.array_equal(fixed.values, first.values) and stale.values.shape != first.values.shape


def test_a_mesh_plans_with_the_compiled_kernels_as_the_numpy_path_evaluates(tmp_path, rng):
    from synergrasp.synthesis.objects import load_mesh, Scene
    from synergrasp.synthesis.planner import PlannerSettings, build_problem, load_synergies

    trimesh.creation.cylinder(0.033, 0.122, sections=48).export(tmp_path / "can.stl")
    mesh = load_mesh(tmp_path / "can.stl")
    assert mesh.bottom == pytest.approx(0.0, abs=1e-9) and mesh.to_dict()["sha256"]
    problem, _ = build_problem(Scene("can", mesh), load_synergies(), PlannerSettings())
    assert problem.compiled
    X = rng.uniform(problem.bounds.lower, problem.bounds.upper, (400, 8))
    compiled = problem.costs(X)
    Q, hit = problem.evaluate(X)
    both = np.isfinite(compiled) & ~hit
    np.testing.assert_allclose(compiled[both], Q[both], rtol=1e-9)
    assert np.mean(np.isfinite(compiled) == ~hit) > 0.97       # collisions: sampled 2.5 mm vs 5 mm along links
