"""Conservative advancement in the closing: the clearance bounds it rests on, and closings identical with and
without it."""

from __future__ import annotations

from typing import Any

import coal
import numpy as np
import pytest
import trimesh

from reachgrasp.grasping.hand import Hand
from reachgrasp.grasping.objects import GraspObject
from reachgrasp.kinematics.collision_world import CollisionWorld, to_transform3s
from reachgrasp.obstacles import MeshObstacle

ROBOTS = ["fetch", "staubli_barrett"]


@pytest.fixture(scope="module", params=ROBOTS)
def hand(request) -> Hand:
    return Hand.load(request.param)


class _WithoutClearance:
    """A collision world without ``clearance``: the closing checks every step as it did before the shortcut."""

    def __init__(self, world: CollisionWorld) -> None:
        self._world = world

    def __getattr__(self, name: str) -> Any:
        if name == "clearance":
            raise AttributeError(name)
        return getattr(self._world, name)


def test_clearance_is_a_lower_bound_of_the_distance_and_exact_when_near() -> None:
    rng = np.random.default_rng(3)
    world = CollisionWorld()
    world.add("box", coal.Box(0.1, 0.2, 0.05), np.eye(4))
    T_c = np.eye(4)
    T_c[:3, 3] = [0.3, 0.0, 0.0]
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=16)
    world.add_object(GraspObject(cyl, name="cyl", T_base_object=T_c))
    probe = coal.Box(0.02, 0.01, 0.03)
    A = np.array([[-0.01, -0.005, -0.015], [0.01, 0.005, 0.015]])
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    near = far = touching = 0
    for _ in range(300):
        T = np.eye(4)
        q = rng.normal(size=4)
        T[:3, :3] = trimesh.transformations.quaternion_matrix(q / np.linalg.norm(q))[:3, :3]
        T[:3, 3] = rng.uniform([-0.2, -0.3, -0.2], [0.5, 0.3, 0.2])
        lb = world.clearance([probe], T[None], A[None], exact_within=0.02)[0]
        true = np.inf
        for b in world._bodies:
            res.clear()
            true = min(true, max(coal.distance(probe, to_transform3s(T), b.geometry, b.tf, req, res), 0.0))
        assert 0.0 <= lb <= true + 1e-9
        if true == 0.0:
            touching += 1
        elif true < 0.02:
            near += 1
            assert lb == pytest.approx(true, abs=1e-9)  # the near bodies get coal's own distance
        else:
            far += 1
    assert near and far and touching
    assert CollisionWorld().clearance([probe], np.eye(4)[None], A[None])[0] == np.inf
    bad = np.eye(4)
    bad[0, 3] = np.nan
    assert world.clearance([probe], bad[None], A[None])[0] == 0.0  # no certificate, and coal never sees it


def test_geometry_reach_bounds_how_far_each_geometry_moves(hand: Hand) -> None:
    """No corner of a geometry's box moves farther than sum_j |dq_j| reach[g, j], from any configuration."""
    rng = np.random.default_rng(0)
    reach = hand._geom_reach
    k = hand.kin
    A = hand.geom_aabb_local
    corners = np.array([[[a[x][0], a[y][1], a[z][2]] for x in (0, 1) for y in (0, 1) for z in (0, 1)] for a in A])
    assert np.all(reach[np.asarray(hand._geom_joint) < 0] == 0.0)  # the palm's geometries do not move
    for _ in range(200):
        q0 = rng.uniform(k.lower, k.upper)
        dq = rng.normal(scale=0.05, size=len(q0)) * (k.upper - k.lower)
        q1 = np.clip(q0 + dq, k.lower, k.upper)
        T0, T1 = hand._geometry_transforms_q(q0), hand._geometry_transforms_q(q1)
        p0 = np.einsum("gij,gcj->gci", T0[:, :3, :3], corners) + T0[:, None, :3, 3]
        p1 = np.einsum("gij,gcj->gci", T1[:, :3, :3], corners) + T1[:, None, :3, 3]
        moved = np.linalg.norm(p1 - p0, axis=2).max(axis=1)
        assert np.all(moved <= np.abs(q1 - q0) @ reach.T + 1e-12)


def _scenes(hand: Hand) -> list[tuple[CollisionWorld, GraspObject, np.ndarray, np.ndarray]]:
    """Closings of a box, a cylinder and a sphere from palm poses near the object, a plate beyond it, the hand open."""
    rng = np.random.default_rng(7)
    shapes = [trimesh.creation.box([0.04, 0.05, 0.06]), trimesh.creation.cylinder(radius=0.03, height=0.12),
              trimesh.creation.icosphere(radius=0.035)]  # fmt: skip
    fetch = hand.n_dof == 1  # the Fetch gripper (one DOF), else the Barrett hand
    out = []
    for i in range(24):
        T_o = np.eye(4)
        T_o[:3, 3] = [0.175, 0.0, 0.0] if fetch else [0.0, 0.0, 0.1]  # between the open fingers
        obj = GraspObject(shapes[i % 3], name=f"o{i}", T_base_object=T_o)
        world = CollisionWorld()
        world.add_object(obj)
        T_t = np.eye(4)  # a plate beyond the object along the approach, which long fingers can touch
        ax = 0 if fetch else 2
        T_t[ax, 3] = T_o[ax, 3] + rng.uniform(0.035, 0.05) * (1.0 if fetch else 2.0)
        size = [0.04 if k == ax else 0.5 for k in range(3)]
        if i % 2:  # a triangle mesh (coal BVH), as mesh obstacles are, on every other scene
            box = trimesh.creation.box(size)
            world.add("plate", MeshObstacle(np.asarray(box.vertices), np.asarray(box.faces)).to_coal()[0], T_t)
        else:
            world.add("plate", coal.Box(*size), T_t)
        T_p = np.eye(4)
        ang = rng.uniform(-0.15, 0.15, 3)
        T_p[:3, :3] = trimesh.transformations.euler_matrix(*ang)[:3, :3]
        T_p[:3, 3] = rng.uniform(-0.01, 0.01, 3)
        start = hand.dof_upper.copy() if fetch else np.zeros(hand.n_dof)
        if not fetch:
            start[0] = rng.uniform(0.0, hand.dof_upper[0])  # the spread
        out.append((world, obj, T_p, start))
    return out


def test_closing_with_the_clearance_shortcut_is_identical_to_checking_every_step(hand: Hand) -> None:
    n_closed = 0
    for world, obj, T_p, start in _scenes(hand):
        a = hand.autograsp(T_p, start, world, obj)
        b = hand.autograsp(T_p, start, _WithoutClearance(world), obj)
        assert a.in_collision == b.in_collision and a.steps == b.steps
        np.testing.assert_array_equal(a.dofs, b.dofs)
        np.testing.assert_array_equal(a.joint_values, b.joint_values)
        np.testing.assert_array_equal(a.contact_points_world, b.contact_points_world)
        np.testing.assert_array_equal(a.contact_normals_world, b.contact_normals_world)
        assert a.contact_links == b.contact_links
        n_closed += int(not a.in_collision and len(a.contact_links) > 0)
    assert n_closed >= 6  # the comparison covered real closings onto the objects
