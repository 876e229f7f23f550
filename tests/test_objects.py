"""GraspObject: loading and validation, mass properties, distance-field closest points vs exact trimesh."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from reachgrasp.grasping.objects import GraspObject, closest_points_kernel

OBJ = Path(__file__).resolve().parents[1] / "objects"


@pytest.fixture(scope="module")
def cracker() -> GraspObject:
    return GraspObject.from_file(OBJ / "003_cracker_box/mesh.obj", collision_path=OBJ / "003_cracker_box/collision_vhacd.stl")


@pytest.fixture(scope="module")
def box() -> GraspObject:
    return GraspObject(trimesh.creation.box([0.06, 0.08, 0.10]), name="box")


def test_load_ycb(cracker: GraspObject) -> None:
    assert cracker.name == "003_cracker_box"
    assert np.all(cracker.mesh.extents < 0.25)
    assert cracker.mesh.is_watertight
    assert np.allclose(cracker.center_of_mass, cracker.mesh.center_mass)
    assert len(cracker.collision_geometries) > 1  # VHACD convex pieces
    assert 0.1 < cracker.max_radius < 0.2


def test_mass_properties_box(box: GraspObject) -> None:
    assert np.allclose(box.center_of_mass, 0.0, atol=1e-12)
    assert np.isclose(box.max_radius, 0.5 * np.linalg.norm([0.06, 0.08, 0.10]))


def test_open_mesh_uses_area_centroid(tmp_path: Path) -> None:
    m = trimesh.creation.box([0.1, 0.1, 0.1])
    m.update_faces(np.arange(len(m.faces)) != 0)  # drop a triangle: no longer watertight
    p = tmp_path / "open.stl"
    m.export(p)
    o = GraspObject.from_file(p)
    assert not o.mesh.is_watertight
    w = o.mesh.area_faces
    assert np.allclose(o.center_of_mass, (o.mesh.triangles_center * w[:, None]).sum(0) / w.sum())


@pytest.mark.parametrize("name", ["003_cracker_box", "006_mustard_bottle", "001_chips_can"])
def test_closest_points_match_exact_near_surface(name: str) -> None:
    o = GraspObject.from_file(OBJ / name / "mesh.obj")
    S, fi = trimesh.sample.sample_surface(o.mesh, 600, seed=3)
    off = np.random.default_rng(3).uniform(0.0, 0.005, (600, 1))
    P = S + o.mesh.face_normals[fi] * off  # within 5 mm outside the surface
    C, D, N = o.closest_points(P)
    Ce, De, _ = trimesh.proximity.closest_point(o.mesh, P)
    assert np.max(np.abs(np.abs(D) - De)) < 1e-3, name
    if o.mesh.is_watertight:
        assert np.mean(D > 0) > 0.99  # outside points: positive
    # the closest point lies on the surface, |D| away from p (on a scanned, slightly bumpy face the exact
    # closest point is ill-conditioned tangentially, so compare to it only in the median)
    _, on, _ = trimesh.proximity.closest_point(o.mesh, C)
    assert np.percentile(on, 99) < 1e-3
    assert np.max(np.abs(np.linalg.norm(P - C, axis=1) - np.abs(D))) < 1e-3
    assert np.median(np.linalg.norm(C - Ce, axis=1)) < 0.5e-3
    assert np.mean(np.einsum("ij,ij->i", N, P - C) >= -1e-4) > 0.98  # normal points toward the outside point


def test_sign_inside_and_far_fallback(box: GraspObject) -> None:
    C, D, N = box.closest_points([[0.0, 0.0, 0.0], [0.0, 0.0, 0.045], [0.5, 0.0, 0.0]])
    assert D[0] < 0 and np.isclose(D[0], -0.03, atol=1e-4)
    assert np.isclose(D[1], -0.005, atol=1e-4) and np.allclose(N[1], [0, 0, 1], atol=1e-3)
    assert np.isclose(D[2], 0.47, atol=1e-6) and np.allclose(C[2], [0.03, 0.0, 0.0], atol=1e-6)  # exact fallback


def test_numba_kernel_direct(box: GraspObject) -> None:
    P = np.array([[0.05, 0.0, 0.0], [0.0, 0.07, 0.0]])
    C, D, N, ok = np.empty_like(P), np.empty(2), np.empty_like(P), np.empty(2, dtype=np.bool_)
    closest_points_kernel(*box.kernel_args, P, C, D, N, ok)
    assert ok.all() and np.allclose(D, [0.02, 0.03], atol=1e-4) and np.allclose(C, [[0.03, 0, 0], [0, 0.04, 0]], atol=1e-4)


def test_reject_bad_meshes(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="empty"):
        GraspObject(trimesh.Trimesh(), name="e")
    m = trimesh.creation.box([0.1, 0.1, 0.1])
    v = m.vertices.copy()
    v[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        GraspObject(trimesh.Trimesh(v, m.faces, process=False), name="n")
    p = tmp_path / "big.stl"
    trimesh.creation.box([100.0, 100.0, 100.0]).export(p)  # e.g. a mesh in mm
    with pytest.raises(ValueError, match="extent"):
        GraspObject.from_file(p)
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(ValueError):
        GraspObject.from_file(bad)
    with pytest.raises(FileNotFoundError):
        GraspObject.from_file(tmp_path / "missing.stl")


def test_formats_roundtrip(tmp_path: Path) -> None:
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
    for ext in ("stl", "obj", "ply", "glb"):
        p = tmp_path / f"s.{ext}"
        m.export(p)
        o = GraspObject.from_file(p)
        assert np.isclose(o.max_radius, 0.04, atol=1e-4)


def test_large_concave_target_without_collision_mesh_gets_convex_pieces():
    import coal

    from reachgrasp.grasping.objects import AUTO_DECOMPOSE_FACES, GraspObject

    obj = GraspObject.from_file(Path(__file__).resolve().parents[1] / "objects" / "025_mug" / "mesh.obj")
    assert len(obj.mesh.faces) > AUTO_DECOMPOSE_FACES and obj.collision_mesh is None
    geoms = obj.collision_geometries
    assert 1 < len(geoms) <= 16 and all(isinstance(g, coal.ConvexBase) for g in geoms)


def test_convex_decomposition_is_cached_on_disk(tmp_path, monkeypatch):
    """The pieces are computed once and read back identical by another process's object (here: a new object);
    a damaged cache file is recomputed, not trusted."""
    from reachgrasp.grasping import objects as O

    monkeypatch.setenv("REACHGRASP_CACHE", str(tmp_path))
    mesh = O.GraspObject.from_file(Path(__file__).resolve().parents[1] / "objects" / "025_mug" / "mesh.obj").mesh
    first = O.cached_decomposition_pieces(mesh)
    files = list((tmp_path / "vhacd").glob("*.npz"))
    assert first and len(files) == 1

    def boom(*a, **k):
        raise AssertionError("recomputed although cached")

    monkeypatch.setattr(O, "_decomposition_pieces", boom)
    again = O.cached_decomposition_pieces(mesh)
    assert len(again) == len(first)
    assert all(np.array_equal(v0, v1) and np.array_equal(f0, f1) for (v0, f0), (v1, f1) in zip(first, again))
    files[0].write_bytes(b"not an npz")
    monkeypatch.setattr(O, "_decomposition_pieces", lambda m: first)
    assert len(O.cached_decomposition_pieces(mesh)) == len(first)


def test_convex_decomposition_runs_in_a_child_that_may_fail(monkeypatch):
    """V-HACD runs in a child interpreter (it holds the GIL for seconds); a child that crashes or fails leaves the
    caller with no pieces (the exact BVH then stands in), not a crash."""
    import trimesh

    from reachgrasp.grasping import objects as O

    monkeypatch.setattr(O, "_VHACD_CHILD", "import os; os._exit(11)")
    assert O._decomposition_pieces(trimesh.creation.annulus(0.02, 0.04, 0.05)) == []


def test_convex_pieces_touching_at_a_corner_stay_apart():
    """V-HACD pieces that touch share a vertex once duplicates are merged; each must stay its own hull (joined, an
    L-shaped object became the hull of the whole L and fingers collided with the empty corner)."""
    import coal

    from reachgrasp.scene import convex_pieces

    a = trimesh.creation.box((0.1, 0.02, 0.02))
    a.apply_translation((0.05, 0.0, 0.0))  # x in [0, 0.1]
    b = trimesh.creation.box((0.02, 0.1, 0.02))
    b.apply_translation((0.11, 0.06, 0.0))  # its corner (0.1, 0.01, -0.01) is one of a's
    soup = trimesh.util.concatenate([a, b])
    soup.merge_vertices()
    pieces = convex_pieces(soup)
    assert len(pieces) == 2
    # a point in the empty corner of the L is outside both pieces
    probe = coal.Sphere(0.002)
    req, res = coal.CollisionRequest(), coal.CollisionResult()
    tf = coal.Transform3s(np.eye(3), np.array([0.08, 0.04, 0.0]))
    assert not any(coal.collide(p, coal.Transform3s(), probe, tf, req, res) for p in pieces)


def test_a_large_object_gets_a_coarser_distance_grid_that_stays_exact_on_its_faces(monkeypatch) -> None:
    """A 50 cm box at the default 2.5 mm would need 10M grid nodes; its grid is coarsened to fit the cap, and its
    distances stay within a tenth of a cell of the box's (far nodes look among fewer surface samples). A
    shipped-size object keeps the requested spacing."""
    from reachgrasp.grasping import objects

    assert GraspObject(trimesh.creation.box((0.21, 0.16, 0.07))).sdf_spacing == 0.0025
    monkeypatch.setattr(objects, "MAX_FIELD_NODES", 200_000)  # the same rule, a test-sized grid
    monkeypatch.setattr(objects, "FAR_SAMPLES", 2_000)
    ext = np.array([0.5, 0.5, 0.3])
    big = GraspObject(trimesh.creation.box(ext), sdf_margin=0.03)
    f = big.distance_field
    assert big.sdf_spacing > 0.0025 and f.spacing == big.sdf_spacing
    assert np.prod(f.values.shape) <= 200_000 < np.prod(np.ceil((ext + 0.06) / 0.0025) + 1)
    axes = [f.origin[i] + f.spacing * np.arange(f.values.shape[i]) for i in range(3)]
    q = np.abs(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)) - ext / 2
    exact = np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)
    assert np.abs(f.values - exact).max() < 0.1 * f.spacing
    assert np.array_equal(np.sign(f.values), np.sign(exact))
