"""The closed hand's contact model: face normals at smooth link surfaces, and hand self-collision from the SRDF."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from reachgrasp.grasping.autograsp import _patch_normals, patch_labels
from reachgrasp.grasping.hand import CREASE_BAND, Hand, sample_normals
from reachgrasp.grasping.objects import GraspObject
from reachgrasp.kinematics.collision_world import CollisionWorld


@pytest.fixture(scope="module")
def hands() -> dict[str, Hand]:
    return {name: Hand.load(name) for name in ("fetch", "staubli_barrett")}


def test_sample_normals_outward_on_faces_and_undefined_at_creases() -> None:
    box = trimesh.creation.box((0.04, 0.02, 0.01))
    P, face = trimesh.sample.sample_surface(box, 4000, seed=1)
    P = np.concatenate([P, box.vertices])
    N = sample_normals(box, P, face)
    assert N is not None and N.shape == P.shape
    h = np.array([0.02, 0.01, 0.005])
    to_edge = np.sort(h - np.abs(P), axis=1)[:, 1]  # distance to the nearest edge: second-smallest slack
    ok = np.isfinite(N[:, 0])
    assert not ok[-8:].any()  # corners
    assert not ok[to_edge < 0.9 * CREASE_BAND].any()
    assert ok[to_edge > 1.1 * CREASE_BAND].all()
    np.testing.assert_allclose(np.einsum("ij,ij->i", N[ok], box.face_normals[face[ok[:-8]]]), 1.0)
    # outward: the normal points away from the centre
    assert np.all(np.einsum("ij,ij->i", N[ok], P[ok]) > 0)
    flipped = box.copy()
    flipped.invert()
    np.testing.assert_allclose(sample_normals(flipped, P, face)[ok], N[ok])  # an inside-out mesh is still outward
    broken = box.copy()
    broken.faces[0] = broken.faces[0][::-1]
    assert sample_normals(broken, P, face) is None  # winding inconsistent: no outward side


def test_one_normal_per_patch_from_both_surfaces() -> None:
    # a flat face (link normal -z) over a rim whose mesh normals fan out sideways: one patch, pushing along z
    fan = np.array([[0.0, 0.6, 0.8], [0.0, -0.6, 0.8], [0.0, 0.0, 1.0]])
    flat_link = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [np.nan, np.nan, np.nan]])
    P = np.array([[0.0, -0.001, 0.0], [0.0, 0.001, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(_patch_normals(fan, flat_link, P), [[0.0, 0.0, 1.0]] * 3, atol=1e-12)
    # the same contacts 2 cm apart are two patches, each with its own normal
    P2 = np.array([[0.0, -0.01, 0.0], [0.0, 0.01, 0.0], [0.0, 0.01, 0.002]])
    N2 = _patch_normals(fan, np.full((3, 3), np.nan), P2)
    np.testing.assert_allclose(N2[0], fan[0])
    np.testing.assert_allclose(N2[1], N2[2])
    np.testing.assert_allclose(N2[1], (fan[1] + fan[2]) / np.linalg.norm(fan[1] + fan[2]))


def test_patch_labels_are_the_connected_components_in_first_point_order() -> None:
    """Chains of points within the gap are one patch, numbered as scipy's connected_components numbers them."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(7)
    for _ in range(300):
        M = int(rng.integers(2, 60))
        P = rng.random((M, 3)) * rng.choice([0.01, 0.03, 0.1])
        pairs = cKDTree(P).query_pairs(6e-3, output_type="ndarray").reshape(-1, 2)
        adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(M, M))
        np.testing.assert_array_equal(patch_labels(P, 6e-3), connected_components(adj, directed=False)[1])
    line = np.c_[np.arange(10) * 5e-3, np.zeros(10), np.zeros(10)]  # a chain: one patch end to end
    np.testing.assert_array_equal(patch_labels(line[::-1], 6e-3), np.zeros(10))
    np.testing.assert_array_equal(patch_labels(line, 4e-3), np.arange(10))


def test_pads_pinching_a_ball_push_through_its_centre(hands: dict[str, Hand]) -> None:
    """Contacts within the tolerance band of a curved surface: the mesh normals there fan out by up to ~18 degrees
    (2 cm radius, 1 mm band); each pad's patch pushes along one normal, towards the ball's centre."""
    from reachgrasp.grasping.quality import grasp_quality

    fetch = hands["fetch"]
    T = np.eye(4)
    T[:3, 3] = [0.175, 0.0, 0.0]
    obj = GraspObject(trimesh.creation.icosphere(subdivisions=4, radius=0.02), name="ball", T_base_object=T)
    world = CollisionWorld()
    world.add_object(obj)
    r = fetch.autograsp(np.eye(4), fetch.dof_upper.copy(), world, obj)
    assert not r.in_collision and set(r.contact_links) == {"l_gripper_finger_link", "r_gripper_finger_link"}
    N, P = r.contact_normals_world, r.contact_points_world
    for link in ("l_gripper_finger_link", "r_gripper_finger_link"):
        n = N[np.array(r.contact_links) == link]
        np.testing.assert_allclose(n, np.repeat(n[:1], len(n), axis=0))  # one patch, one normal
        assert abs(abs(n[0, 1]) - 1.0) < 1e-3  # along the closing direction (palm y)
    assert np.all(N[:, 1] * P[:, 1] > 0)  # outward
    # two opposed patches with friction still hold the ball
    assert grasp_quality(P, -N, T[:3, 3], 0.02).epsilon > 0


def test_barrett_self_collision_pairs_come_from_the_srdf(hands: dict[str, Hand]) -> None:
    barrett, fetch = hands["staubli_barrett"], hands["fetch"]
    sc = barrett.self_collision
    names = {frozenset((barrett.link_names[barrett.geom_link[i]], barrett.link_names[barrett.geom_link[j]])) for i, j in sc.pairs}
    assert frozenset(("bh_finger_13_link", "bh_finger_33_link")) in names  # fingertips can meet
    assert not any("bh_base_link" in p for p in names)  # the SRDF: the palm never touches a finger
    assert len(fetch.self_collision.pairs) == 0  # the Fetch's two fingers never meet (SRDF)
    assert not sc.collides([0.0, 0.0, 0.0, 0.0]) and not sc.collides([np.pi, 0.0, 0.0, 0.0])
    # spread 1.7 rad, fingers 1 and 3 curled to ~1.7 rad: their tips pass through each other
    assert sc.collides([1.715, 1.749, 1.613, 1.63])
    assert not sc.collides([1.715, 0.5, 0.5, 0.5])


def test_closing_into_a_self_collision_counts_as_in_collision() -> None:
    from reachgrasp.grasping.closing import close_one
    from reachgrasp.resources import load_robot
    from reachgrasp.scene import Scene

    robot = load_robot("staubli_barrett")
    T = np.eye(4)
    T[:3, 3] = [0.6, 0.0, 0.3]
    scene = Scene(robot, GraspObject(trimesh.creation.box((0.01, 0.01, 0.01))), T, [])
    T_far = np.eye(4)
    T_far[:3, 3] = [0.6, 0.5, 0.9]  # nothing to touch: the fingers close to their limits
    free = close_one(scene, T_far, np.array([0.0, 0.0, 0.0, 0.0]), scene.object)
    crossing = close_one(scene, T_far, np.array([1.715, 1.6, 1.6, 1.6]), scene.object)
    assert not free.in_collision
    assert crossing.in_collision


def _labels_reference(points: np.ndarray, gap: float) -> np.ndarray:
    """Components by scipy's KD-tree pairs and sparse graph: what patch_labels computes without them."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(points).query_pairs(gap, output_type="ndarray").reshape(-1, 2)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points), len(points)))
    return connected_components(g, directed=False)[1]


def _farthest_reference(P: np.ndarray, k: int) -> list[int]:
    keep = [int(np.argmax(np.linalg.norm(P - P.mean(0), axis=1)))]
    d = np.linalg.norm(P - P[keep[0]], axis=1)
    while len(keep) < k:
        i = int(np.argmax(d))
        keep.append(i)
        d = np.minimum(d, np.linalg.norm(P - P[i], axis=1))
    return keep


def test_patch_components_and_reduction_match_the_numpy_and_scipy_references() -> None:
    """Contacts 2 mm apart on a lattice put many pairs exactly at the 6 mm gap: ties fall the same way."""
    from reachgrasp.grasping.autograsp import PATCH_GAP, _farthest_points

    rng = np.random.default_rng(1)
    for t in range(400):
        n = int(rng.integers(2, 160))
        P = rng.uniform(0.0, 0.02 * rng.uniform(0.2, 3.0), size=(n, 3))
        if t % 2:
            P = np.round(P / 0.002) * 0.002
        np.testing.assert_array_equal(patch_labels(P, PATCH_GAP), _labels_reference(P, PATCH_GAP))
        if n > 8:
            np.testing.assert_array_equal(_farthest_points(P, P.mean(0), 8), _farthest_reference(P, 8))


def test_a_finger_held_back_by_an_obstacle_closes_on_once_lifted() -> None:
    """The grasp once the object leaves the table: the finger a plate held back reaches the ball when the hand closes
    in the object's world alone (``Scene.object_world``); a grasp nothing else touches is its own lifted grasp."""
    from reachgrasp.grasping.closing import close_one
    from reachgrasp.grasping.planner import _lifted
    from reachgrasp.obstacles import Box
    from reachgrasp.resources import load_robot
    from reachgrasp.scene import Scene

    robot = load_robot("fetch")
    T_bp = np.eye(4)
    T_bp[:3, 3] = [0.6, 0.0, 1.3]  # palm frame = base frame rotated by nothing; fingers close along y
    T_bo = T_bp.copy()
    T_bo[0, 3] += 0.175  # the ball between the pads
    ball = GraspObject(trimesh.creation.icosphere(subdivisions=4, radius=0.02), name="ball")
    T_plate = T_bo.copy()
    T_plate[1, 3] += 0.0275  # a 5 mm plate between the +y finger and the ball
    plate = Box(size=(0.04, 0.005, 0.04), T_base_obstacle=T_plate)
    held = Scene(robot, ball, T_bo, [plate])
    free = Scene(robot, ball, T_bo, [])
    hand = held.hand
    on_table = close_one(held, T_bp, hand.dof_upper.copy(), held.object)
    assert not on_table.in_collision and set(on_table.contact_links) == {"l_gripper_finger_link"}
    assert not on_table.epsilon > 0  # one finger on the ball
    lifted = _lifted(held, T_bp, hand.dof_upper.copy(), on_table, held.object, False)
    assert lifted is not on_table
    assert set(lifted.contact_links) == {"l_gripper_finger_link", "r_gripper_finger_link"} and lifted.epsilon > 0
    assert held.object_world.names == tuple(n for n in held.world.names if n.startswith("object"))
    alone = close_one(free, T_bp, hand.dof_upper.copy(), free.object)
    assert alone.epsilon > 0 and _lifted(free, T_bp, hand.dof_upper.copy(), alone, free.object, False) is alone
