"""Obstacle shapes: containment, inflation, signed distance, coal/trimesh export, dict round trip, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from reachgrasp.obstacles import (
    Box,
    Cylinder,
    MeshObstacle,
    Sphere,
    load_obstacles,
    obstacle_from_dict,
    obstacles_from_config,
)
from reachgrasp.rotations import pose6_to_matrix

T = pose6_to_matrix([0.5, -0.2, 0.8, 0.3, -0.2, 1.1])


def to_base(local):
    local = np.atleast_2d(local)
    return local @ T[:3, :3].T + T[:3, 3]


def test_box_contains_and_inflation():
    b = Box((0.4, 0.2, 0.1), T)
    local = np.array([[0, 0, 0], [0.19, 0.09, 0.04], [0.21, 0, 0], [0, 0, 0.06], [0.22, 0.12, 0]])
    np.testing.assert_array_equal(b.contains(to_base(local)), [True, True, False, False, False])
    # inflate is a Minkowski ball: the corner-diagonal point at distance sqrt(0.02^2+0.02^2) = 0.028
    np.testing.assert_array_equal(b.contains(to_base(local), inflate=0.025), [True, True, True, True, False])
    np.testing.assert_allclose(b.signed_distance(to_base(local)), [-0.05, -0.01, 0.01, 0.01, math.hypot(0.02, 0.02)], atol=1e-12)


def test_sphere_and_cylinder():
    s = Sphere(0.1, T)
    np.testing.assert_array_equal(s.contains(to_base([[0.09, 0, 0], [0, 0.11, 0]])), [True, False])
    assert s.contains(to_base([[0, 0.11, 0]]), inflate=0.02)[0]
    c = Cylinder(0.1, 0.4, T)  # axis = local z
    local = np.array([[0.09, 0, 0.19], [0.11, 0, 0], [0, 0, 0.21], [0.0, 0.05, -0.15]])
    np.testing.assert_array_equal(c.contains(to_base(local)), [True, False, False, True])
    np.testing.assert_allclose(c.signed_distance(to_base([[0.2, 0, 0.3]])), [math.hypot(0.1, 0.1)], atol=1e-12)


def test_mesh_matches_the_box_it_was_made_from(tmp_path):
    b = Box((0.4, 0.2, 0.1), T)
    tm = b.to_trimesh()
    m = MeshObstacle(tm.vertices, tm.faces)  # vertices already in the base frame
    rng = np.random.default_rng(0)
    P = T[:3, 3] + rng.uniform(-0.3, 0.3, (2000, 3))
    np.testing.assert_array_equal(m.contains(P), b.contains(P))
    np.testing.assert_array_equal(m.contains(P, inflate=0.03), b.contains(P, inflate=0.03))
    np.testing.assert_allclose(m.signed_distance(P[:300]), b.signed_distance(P[:300]), atol=1e-9)
    path = tmp_path / "box.stl"
    tm.export(path)
    f = MeshObstacle.from_file(path, np.eye(4))
    np.testing.assert_array_equal(f.contains(P), b.contains(P))


def test_to_coal_agrees_with_contains():
    coal = pytest.importorskip("coal")
    shapes = [Box((0.4, 0.2, 0.1), T), Sphere(0.1, T), Cylinder(0.1, 0.4, T)]
    tm = shapes[0].to_trimesh()
    shapes.append(MeshObstacle(tm.vertices, tm.faces))
    probe = coal.Sphere(1e-4)
    req = coal.CollisionRequest()
    for ob in shapes:
        geom, tf = ob.to_coal()
        for local, expect in [([0, 0, 0.0], True), ([0.6, 0, 0], False)]:
            p = to_base(local)[0]
            res = coal.CollisionResult()
            hit = coal.collide(probe, coal.Transform3s(np.eye(3), p), geom, tf, req, res)
            if isinstance(ob, MeshObstacle) and expect:
                continue  # a BVH mesh is a surface: a point deep inside does not touch it
            assert bool(hit) == expect, (ob, local)


def test_bounds_cover_the_shape():
    for ob in [Box((0.4, 0.2, 0.1), T), Sphere(0.1, T), Cylinder(0.1, 0.4, T)]:
        lo, hi = ob.bounds(0.01)
        v = ob.to_trimesh().vertices
        assert np.all(v >= lo - 1e-9) and np.all(v <= hi + 1e-9)


@pytest.mark.parametrize(
    "ob",
    [Box((0.4, 0.2, 0.1), T), Sphere(0.1, T), Cylinder(0.1, 0.4, T),
     MeshObstacle([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], T)],
)
def test_dict_round_trip_through_json(ob):
    d = json.loads(json.dumps(ob.to_dict()))
    assert len(d["pose"]) == 7
    back = obstacle_from_dict(d)
    assert back == ob
    np.testing.assert_allclose(back.T_base_obstacle, ob.T_base_obstacle, atol=1e-12)


def test_pose_as_six_values_is_xyz_rpy():
    d = {"type": "sphere", "radius": 0.1, "pose": [0.5, -0.2, 0.8, 0.3, -0.2, 1.1]}
    np.testing.assert_allclose(obstacle_from_dict(d).T_base_obstacle, T, atol=1e-12)


@pytest.mark.parametrize(
    "d, words",
    [
        ({"type": "box", "size": [1, 2], "pose": [0] * 6}, "box.size"),
        ({"type": "box", "size": [1, 2, -1], "pose": [0] * 6}, "box.size[2]"),
        ({"type": "sphere", "radius": 0.1}, "pose"),
        ({"type": "sphere", "radius": 0.1, "pose": [0, 0, 0, 0, 0, 0, 0]}, "quaternion"),
        ({"type": "sphere", "radius": 0.1, "pose": [0, 0, 0]}, "pose"),
        ({"type": "sphere", "radius": "big", "pose": [0] * 6}, "sphere.radius"),
        ({"type": "cylinder", "radius": 0.1, "pose": [0] * 6}, "length"),
        ({"type": "cone", "pose": [0] * 6}, "obstacle.type"),
        ({"type": "box", "size": [1, 1, 1], "pose": [0] * 6, "colour": "red"}, "colour"),
        ({"type": "mesh", "pose": [0] * 6}, "path"),
        ({"type": "mesh", "path": "/nonexistent/x.stl", "pose": [0] * 6}, "not found"),
    ],
)
def test_bad_dicts_name_the_field(d, words):
    with pytest.raises(ValueError, match=words.replace("[", r"\[").replace("]", r"\]")):
        obstacle_from_dict(d)


def test_bad_meshes_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="non-empty"):
        MeshObstacle(np.zeros((0, 3)), np.zeros((0, 3), int))
    with pytest.raises(ValueError, match="non-finite"):
        MeshObstacle([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(ValueError, match="millimetres"):
        MeshObstacle([[0, 0, 0], [500, 0, 0], [0, 500, 0]], [[0, 1, 2]])
    with pytest.raises(ValueError, match="indices"):
        MeshObstacle([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 5]])
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(ValueError, match="mesh"):
        MeshObstacle.from_file(empty)


def test_bad_transform_is_rejected():
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ValueError, match="rotation"):
        Box((1, 1, 1), bad)
    with pytest.raises(ValueError, match="T_base_obstacle"):
        Sphere(0.1, np.eye(3))


def test_load_obstacles_from_toml_and_json(tmp_path):
    (tmp_path / "scene.toml").write_text(
        '[[obstacles]]\ntype = "box"\nsize = [1.0, 1.0, 0.05]\npose = [0.8, 0, 0.7, 0, 0, 0, 1]\n'
        '[[obstacles]]\ntype = "sphere"\nradius = 0.1\npose = [0.5, 0, 1, 0, 0, 0]\n'
    )
    obs = load_obstacles(tmp_path / "scene.toml")
    assert [type(o) for o in obs] == [Box, Sphere]
    (tmp_path / "scene.json").write_text(json.dumps({"obstacles": [o.to_dict() for o in obs]}))
    assert load_obstacles(tmp_path / "scene.json") == obs
    with pytest.raises(ValueError, match=r"obstacles\[1\]"):
        obstacles_from_config([obs[0].to_dict(), {"type": "box"}])


def test_mesh_kernels_numba_and_numpy_agree():
    from reachgrasp import obstacles as O

    if O._mesh_kernels() is None:
        pytest.skip("numba not installed")
    tm = Cylinder(0.1, 0.3, T).to_trimesh()
    tri = np.asarray(tm.vertices)[tm.faces]
    P = T[:3, 3] + np.random.default_rng(4).uniform(-0.3, 0.3, (400, 3))
    np.testing.assert_allclose(O._winding_number(P, tri), O._winding_number_numpy(P, tri), atol=1e-9)
    np.testing.assert_allclose(O._point_triangle_distance(P, tri), O._point_triangle_distance_numpy(P, tri), atol=1e-12)
