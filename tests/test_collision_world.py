"""CollisionWorld: add bodies, true/false on hand-made cases, names, obstacles."""

from __future__ import annotations

import numpy as np
import pytest

coal = pytest.importorskip("coal")

from reachgrasp.kinematics.collision_world import CollisionWorld  # noqa: E402


def _T(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def test_boxes_hit_and_miss() -> None:
    w = CollisionWorld()
    w.add("a", coal.Box(0.2, 0.2, 0.2), _T(0, 0, 0))
    w.add("b", coal.Sphere(0.05), _T(1.0, 0, 0))
    probe = coal.Box(0.05, 0.05, 0.05)
    assert w.collides([(probe, _T(0.0, 0.0, 0.0))])  # inside a
    assert w.collides([(probe, _T(0.12, 0.0, 0.0))])  # overlapping a's face
    assert not w.collides([(probe, _T(0.5, 0.0, 0.0))])
    assert w.collides_named([(probe, _T(0.98, 0.0, 0.0)), (probe, _T(0.0, 0.1, 0.0))]) == {"a", "b"}
    assert w.collides_named([(probe, _T(3.0, 0.0, 0.0))]) == set()
    tf = coal.Transform3s(np.eye(3), np.array([1.0, 0.0, 0.0]))
    assert w.collides([(probe, tf)])  # coal transforms accepted too


def test_rotated_body_broadphase() -> None:
    w = CollisionWorld()
    R = np.eye(4)
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    R[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    w.add("long", coal.Box(1.0, 0.02, 0.02), R)  # diagonal bar
    probe = coal.Sphere(0.01)
    assert w.collides([(probe, _T(0.3, 0.3, 0.0))])
    assert not w.collides([(probe, _T(0.3, -0.3, 0.0))])


def test_duplicate_and_remove() -> None:
    w = CollisionWorld()
    w.add("a", coal.Sphere(0.1))
    with pytest.raises(ValueError):
        w.add("a", coal.Sphere(0.1))
    w.remove("a")
    assert len(w) == 0 and not w.collides([(coal.Sphere(0.1), _T())])
    with pytest.raises(KeyError):
        w.remove("a")


def test_obstacles_module() -> None:
    from reachgrasp import obstacles

    box = obstacles.Box(size=(0.4, 0.4, 0.1), T_base_obstacle=_T(0.5, 0.0, 0.2))
    w = CollisionWorld()
    w.add_obstacle(box, name="table")
    probe = coal.Sphere(0.02)
    assert w.collides_named([(probe, _T(0.5, 0.0, 0.25))]) == {"table"}
    assert not w.collides([(probe, _T(0.5, 0.0, 0.4))])


def test_oriented_box_filter_drops_no_colliding_pair() -> None:
    """The candidate pairs are filtered by oriented boxes before coal: the pairs found equal coal on every pair."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(5)
    w = CollisionWorld()
    bodies = [coal.Box(0.3, 0.02, 0.1), coal.Cylinder(0.03, 0.2), coal.Sphere(0.04)]
    for i, g in enumerate(bodies):
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=10 + i).as_matrix()
        T[:3, 3] = rng.uniform(-0.1, 0.1, 3)
        w.add(f"b{i}", g, T)
    probes = [coal.Box(0.08, 0.01, 0.03), coal.Capsule(0.01, 0.06)]
    found = 0
    for _ in range(300):
        Ts = np.repeat(np.eye(4)[None], len(probes), axis=0)
        Ts[:, :3, :3] = Rotation.random(len(probes), random_state=int(rng.integers(1 << 30))).as_matrix()
        Ts[:, :3, 3] = rng.uniform(-0.25, 0.25, (len(probes), 3))
        pairs = set(w.colliding_pairs(probes, Ts))
        truth = set()
        for gi, g in enumerate(probes):
            for bi, b in enumerate(bodies):
                req, res = coal.CollisionRequest(), coal.CollisionResult()
                tf = coal.Transform3s(Ts[gi, :3, :3], Ts[gi, :3, 3])
                if coal.collide(g, tf, b, w._bodies[bi].tf, req, res):
                    truth.add((gi, bi))
        assert pairs == truth
        found += len(pairs)
    assert found > 20  # the poses do hit the bodies
