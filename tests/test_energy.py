"""Energies on hand-made cases (fake parallel-jaw gripper on a box; see planner_fakes)."""

import numpy as np
import pytest

from planner_fakes import make_scene, pinch_pose
from reachgrasp.grasping.energy import (
    SA_CP,
    SA_OURS,
    GraspEnergy,
    SDFTable,
    SearchEvaluator,
    contact_energy,
    contact_geometry,
    grasp_energy_terms,
    guided_potential_energy,
    potential_energy,
    reachable_energy,
    state_energy,
)
from reachgrasp.rotations import pose6_to_matrix
from reachgrasp.grasping.search_space import pose_to_state


@pytest.fixture(scope="module")
def scene():
    return make_scene()


def test_contact_energy_formula_and_zero_distance_guard():
    pos = np.zeros((1, 3))
    n = np.array([[0.0, 0.0, 1.0]])
    d, c = contact_geometry(pos, n, np.array([[0.0, 0.0, 10.0]]))
    assert contact_energy(d, c) == pytest.approx(10.0)
    d, c = contact_geometry(pos, n, np.array([[10.0, 0.0, 0.0]]))
    assert contact_energy(d, c) == pytest.approx(10.0 + 50.0)
    # |p| = 0: direction = minus the surface normal
    d, c = contact_geometry(pos, n, pos, surface_normals=np.array([[0.0, 0.0, -1.0]]))
    assert np.isfinite(c).all() and contact_energy(d, c) == pytest.approx(0.0)
    d, c = contact_geometry(pos, n, pos)
    assert c[0] == 1.0


def test_energy_combinations():
    assert potential_energy([0.3, -1.0, 0.0]).tolist() == [-0.3, 1.0, 1.0]
    assert guided_potential_energy([50.0, 50.0], [-0.3, 1.0]).tolist() == [-0.3, 50.0]
    E = reachable_energy([40.0, 40.0, 40.0], [-0.5, 1.0, -0.5], [2.0, 2.0, -1.0])
    assert E.tolist() == pytest.approx([-0.5 - 0.2, 40.0 - 20.0, 40.0 + 10.0])
    with pytest.raises(ValueError):
        GraspEnergy("nope")


def test_pinch_has_force_closure_and_far_hand_has_large_contact_energy(scene):
    q = np.array([[0.031]])
    t = grasp_energy_terms(pinch_pose()[None], q, scene, energy=SA_CP)
    assert t.force_closure[0] and t.epsilon[0] > 0
    assert t.energy[0] == pytest.approx(-t.epsilon[0])  # SA-C&P returns E_p with force closure
    far = pinch_pose()
    far[:3, 3] = [-0.6, 0.0, 0.0]
    t2 = grasp_energy_terms(far[None], q, scene, energy=SA_CP)
    assert not t2.force_closure[0]
    assert t2.contact[0] > 400.0 and t2.energy[0] == t2.contact[0]
    assert t2.contact[0] > 10 * t.contact[0]


def test_sa_ours_energy_rises_when_the_object_leaves_the_reachable_region(scene):
    q = np.array([[0.031]])
    T = pinch_pose()[None]
    here = grasp_energy_terms(T, q, scene, energy=SA_OURS)
    moved = scene.with_object_pose(pose6_to_matrix([0.7, 0.0, 1.8, 0, 0, 0]))  # above the grid: unreachable
    there = grasp_energy_terms(T, q, moved, energy=SA_OURS)
    assert here.R[0] > 0 and there.R[0] < 0
    assert there.energy[0] > here.energy[0]
    assert here.energy[0] == pytest.approx(here.potential[0] - 0.1 * here.R[0])
    assert there.energy[0] == pytest.approx(there.contact[0] - 10 * there.R[0])
    # the grasp terms themselves do not depend on where the object is
    assert there.contact[0] == pytest.approx(here.contact[0])


def test_evaluator_matches_batched_energy(scene):
    hand = scene.hand
    rng = np.random.default_rng(0)
    for kind in ("sa-ours", "sa-cp", "contact", "potential"):
        en = GraspEnergy(kind)
        ev = SearchEvaluator(scene, en)
        n_checked = 0
        for _ in range(60):
            T = pinch_pose()
            T[:3, 3] += rng.normal(scale=0.01, size=3)
            x = pose_to_state(T, hand.T_palm_approach, rng.uniform(0.008, 0.02, 1))
            e = ev(x)
            ref = state_energy(x, scene, energy=en)
            if e is None:  # colliding: the evaluator rejects before computing energy
                continue
            n_checked += 1
            assert e == pytest.approx(ref, rel=1e-12, abs=1e-12)
        assert n_checked > 10


def test_evaluator_rejects_collisions(scene):
    ev = SearchEvaluator(scene, SA_CP)
    inside = np.eye(4)  # palm at the object centre
    x = pose_to_state(inside, scene.hand.T_palm_approach, [0.0])
    assert ev(x) is None


def test_serial_sdf_lookup_matches_library_query(scene):
    sdf = scene.sdf
    rng = np.random.default_rng(1)
    P = np.c_[rng.uniform(0.0, 1.4, (500, 3)), rng.uniform(-np.pi, np.pi, (500, 3))]
    T = pose6_to_matrix(P)
    assert np.allclose(SDFTable.from_sdf(sdf).query(T), sdf.query(T), atol=1e-9)


def test_sa_ours_requires_an_sdf():
    sc = make_scene(sdf=None)
    with pytest.raises(ValueError, match="SDF"):
        SearchEvaluator(sc, SA_OURS)
    with pytest.raises(ValueError, match="SDF"):
        grasp_energy_terms(pinch_pose()[None], [[0.03]], sc, energy=SA_OURS)


@pytest.fixture(scope="module")
def fetch_cylinder_scene():
    """The real Fetch hand and a meshed cylinder on a table (numba kernels for contacts and closest points)."""
    import trimesh

    from reachgrasp.grasping.objects import GraspObject
    from reachgrasp.resources import load_robot
    from reachgrasp.obstacles import Box
    from reachgrasp.scene import Scene

    def at(x, y, z):
        M = np.eye(4)
        M[:3, 3] = (x, y, z)
        return M

    obj = GraspObject(trimesh.creation.cylinder(radius=0.035, height=0.12, sections=32))
    return Scene(load_robot("fetch"), obj, at(0.7, 0.0, 0.81), [Box(size=(0.6, 1.0, 0.04), T_base_obstacle=at(0.75, 0.0, 0.73))])


def test_one_pass_evaluator_equals_the_stage_by_stage_one(fetch_cylinder_scene):
    """The fused numba pass and the stage-by-stage path give the same energies, bit for bit."""
    sc = fetch_cylinder_scene
    hand = sc.hand
    rng = np.random.default_rng(4)
    fused, staged = SearchEvaluator(sc, SA_CP), SearchEvaluator(sc, SA_CP)
    assert fused._fused is not None
    staged._fused = None
    n = 0
    for _ in range(300):
        x = np.r_[rng.normal(0.0, 120.0, 3), rng.uniform(0, np.pi), rng.uniform(-np.pi, np.pi), rng.uniform(0, np.pi),
                  rng.uniform(hand.amp_lower, hand.amp_upper)]
        a, b = fused(x), staged(x)
        assert (a is None) == (b is None)
        if a is not None:
            n += 1
            assert a == b
    assert n > 50
