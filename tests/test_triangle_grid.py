"""Exact closest points through the triangle grid: the global nearest triangle, as a brute-force search finds it."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from reachgrasp.grasping.triangle_grid import build_triangle_grid, closest_on_triangle, closest_points_on_mesh


def _brute_force(mesh: trimesh.Trimesh, P: np.ndarray) -> np.ndarray:
    """(N,) exact distance to the nearest triangle, every triangle tried."""
    T = mesh.triangles
    out = np.empty(len(P))
    for n, p in enumerate(P):
        out[n] = min(np.linalg.norm(p - np.array(closest_on_triangle(*p, *t[0], *t[1], *t[2]))) for t in T)
    return out


def _meshes() -> list[trimesh.Trimesh]:
    bunny_like = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    bunny_like.vertices *= [1.0, 0.6, 1.4]  # an ellipsoid: no symmetry to hide a wrong cell
    mug = trimesh.creation.annulus(r_min=0.03, r_max=0.04, height=0.09, sections=24)  # concave: inner wall
    return [trimesh.creation.box([0.1, 0.05, 0.2]), trimesh.creation.cylinder(0.035, 0.12, sections=32), bunny_like, mug]


@pytest.mark.parametrize("k", range(4))
def test_closest_points_are_the_global_nearest(k: int) -> None:
    mesh = _meshes()[k]
    rng = np.random.default_rng(k)
    S, _ = trimesh.sample.sample_surface(mesh, 150, seed=k)
    P = np.concatenate([S + rng.normal(0, 0.004, S.shape),  # near the surface, both sides
                        rng.uniform(mesh.bounds[0] - 0.05, mesh.bounds[1] + 0.05, (60, 3)),  # around and inside
                        rng.normal(0, 2.0, (10, 3)),  # far outside the grid
                        mesh.vertices[:10]])  # on the surface
    grid = build_triangle_grid(mesh.vertices, mesh.faces, mesh.face_normals, cell=0.01)
    C, D, F = closest_points_on_mesh(grid, P)
    np.testing.assert_allclose(D, _brute_force(mesh, P), atol=2e-9)
    np.testing.assert_allclose(np.linalg.norm(P - C, axis=1), D, atol=1e-12)
    # the reported point lies on the reported face
    for p, c, f in zip(P, C, F):
        t = mesh.triangles[f]
        assert np.linalg.norm(c - np.array(closest_on_triangle(*c, *t[0], *t[1], *t[2]))) < 1e-12


def test_at_an_edge_the_face_facing_the_point_is_taken() -> None:
    box = trimesh.creation.box([0.1, 0.1, 0.1])
    grid = build_triangle_grid(box.vertices, box.faces, box.face_normals)
    # beyond the +x face, level with the +z edge: the closest point is on the edge, nearer the +x side
    P = np.array([[0.08, 0.0, 0.052], [0.052, 0.0, 0.08]])
    C, D, F = closest_points_on_mesh(grid, P)
    np.testing.assert_allclose(C, [[0.05, 0.0, 0.05], [0.05, 0.0, 0.05]], atol=1e-12)
    np.testing.assert_allclose(box.face_normals[F], [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], atol=1e-12)


def test_matches_trimesh_on_a_scan_sized_mesh() -> None:
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=0.04)  # 20k faces
    rng = np.random.default_rng(3)
    P = rng.normal(0, 0.03, (300, 3))
    C, D, F = closest_points_on_mesh(build_triangle_grid(mesh.vertices, mesh.faces, mesh.face_normals), P)
    Ct, Dt, _ = trimesh.proximity.closest_point(mesh, P)
    assert np.all(D <= Dt + 1e-12)  # never farther than trimesh's answer
    # trimesh counts faces whose squared distances differ by < 1e-8 m^2 as tied and may take the farther one
    assert np.all(Dt**2 - D**2 < 1.01e-8)
    assert np.mean(np.abs(D - Dt) < 1e-12) > 0.9


def test_bad_input_is_refused() -> None:
    box = trimesh.creation.box([0.1, 0.1, 0.1])
    grid = build_triangle_grid(box.vertices, box.faces, box.face_normals)
    with pytest.raises(ValueError, match="points"):
        closest_points_on_mesh(grid, [[np.nan, 0.0, 0.0]])
    with pytest.raises(ValueError, match="faces"):
        build_triangle_grid(box.vertices, np.zeros((0, 3), dtype=int), np.zeros((0, 3)))
    C, D, F = closest_points_on_mesh(grid, np.zeros((0, 3)))
    assert C.shape == (0, 3) and D.shape == (0,) and F.shape == (0,)
