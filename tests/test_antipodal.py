"""Antipodal pinch candidates: the hand's pinch from its own geometry, antipodal pairs, poses, and the planner's
last resort."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

import reachgrasp as rg
from reachgrasp.grasping.antipodal import antipodal_candidates, antipodal_pairs, pinch_family
from reachgrasp.grasping.hand import Hand

REPO = Path(__file__).resolve().parents[1]
MUSTARD = REPO / "objects" / "006_mustard_bottle" / "mesh.obj"
TABLE = {"type": "box", "size": [0.8, 1.6, 0.04], "pose": [0.82, 0.0, 0.70, 0, 0, 0, 1]}
POSE = [0.75, 0.0, 0.72, 0, 0, 0, 1]


@pytest.fixture(scope="module")
def fetch_hand():
    return Hand.load("fetch")


def test_fetch_pinch_closes_the_jaw_across_its_pads(fetch_hand):
    gap, centre, axis, dofs = pinch_family(fetch_hand)
    assert np.all(np.diff(gap) <= 1e-9) and gap[-1] < 0.003 < 0.09 < gap[0]  # from open (~10 cm) to touching
    assert np.allclose(np.abs(axis), [0.0, 1.0, 0.0], atol=1e-6)  # the fingers slide along the palm's y
    assert np.ptp(centre, axis=0).max() < 1e-3  # both pads move: the pinch point stays between them
    assert dofs[0, 0] == pytest.approx(fetch_hand.dof_upper[0]) and dofs[-1, 0] < dofs[0, 0]  # open -> closed


def test_barrett_pinch_opposes_the_thumb_to_the_two_fingers():
    hand = Hand.load("staubli_barrett")
    gap, centre, axis, dofs = pinch_family(hand)
    assert gap[-1] < 0.003 and gap[0] > 0.15
    assert np.all(dofs[:, 0] == hand.dof_lower[0])  # the spread (not closing) held at its lower limit
    assert abs(axis[len(axis) // 2][1]) > 0.9  # thumb (finger 3) against fingers 1-2 across the palm's y
    assert pinch_family(hand) is pinch_family(hand)  # learnt once per hand


def test_antipodal_pairs_of_a_box_are_its_opposite_faces():
    box = trimesh.creation.box(extents=[0.04, 0.06, 0.10])
    p1, p2, width = antipodal_pairs(box, 400, np.random.default_rng(0), mu=0.4, max_width=0.08)
    assert len(width) > 100
    assert np.all(np.isin(np.round(width, 6), [0.04, 0.06]))  # the 10 cm pairs exceed max_width
    d = (p2 - p1) / width[:, None]
    assert np.allclose(np.abs(d).max(axis=1), 1.0)  # straight across, along a box axis
    none = antipodal_pairs(box, 100, np.random.default_rng(0), mu=0.4, max_width=0.03)
    assert len(none[2]) == 0


def test_candidates_put_the_pinch_on_the_object_with_a_free_pre_grasp():
    scene = rg.Scene.from_spec({"robot": "fetch", "object": {"mesh": str(MUSTARD), "pose": POSE}, "obstacles": [TABLE]})
    T_op, pre, target = antipodal_candidates(scene, np.random.default_rng(1), n_points=60, n_roll=4)
    assert len(T_op) > 20 and pre.shape == (len(T_op), scene.hand.n_dof) and target.shape == (len(T_op), 3)
    T_bo = np.asarray(scene.T_base_object)
    lo, hi = scene.object.mesh.bounds
    assert np.all(target > lo - 1e-6) and np.all(target < hi + 1e-6)  # midpoints of pairs on the object
    gap, centre, axis, _ = pinch_family(scene.hand)
    for T, q, t in zip(T_op[:10], pre[:10], target[:10]):
        T_bp = T_bo @ T
        assert not scene.hand.in_collision(T_bp, q, scene.world)
        # the pinch axis lies across the target: the target is on the line through the pinch centre along it,
        # at most the back-off and the shallower grip (<= 6 cm) along the approach from the centre
        d = t - (T @ np.append(centre[-1], 1.0))[:3]
        u = T[:3, :3] @ axis[-1]
        assert np.linalg.norm(d - (d @ u) * u) < 0.07
        assert (T_bp[:3, :3] @ scene.hand.T_palm_approach[:3, 2])[2] <= 0.2 + 1e-9  # never from below


def test_planner_falls_back_to_antipodal_candidates_only_when_annealing_found_nothing(monkeypatch):
    scene = rg.Scene.from_spec({"robot": "fetch", "object": {"mesh": str(MUSTARD), "pose": POSE}, "obstacles": [TABLE]})
    kw = dict(steps=1, n_grasps=2, seed=0, extra_rounds=0, rescue_rounds=0)
    off = rg.plan(scene, "reachgrasp", antipodal_rescue=False, reach_repair=False, **kw)
    assert off.n_returned == 0  # one annealing step finds no grasp
    on = rg.plan(scene, "reachgrasp", antipodal_candidates=60, **kw)
    assert on.n_returned >= 1
    if on.n_returned < 2:
        assert "antipodal pinch candidates" in on.shortfall_reason
    for g in on.grasps:
        assert g.force_closure and g.reachable and g.reachability_test == "ik" and g.arm_joint_values
    # a plan the annealing already solved never runs the fallback: the same grasps with it off
    solved = dict(kw, steps=10000)
    a = rg.plan(scene, "reachgrasp", **solved)
    b = rg.plan(scene, "reachgrasp", antipodal_rescue=False, **solved)
    assert a.n_returned >= 1 and [g.model_dump() for g in a.grasps] == [g.model_dump() for g in b.grasps]


def test_last_resort_order_reachable_nearest_the_centre_of_mass_then_nearest_to_reachable():
    from reachgrasp.grasping import planner as P

    far = [1.05, 0.35, 0.72, 0, 0, 0, 1]  # part of the pinches reachable by the SDF, part not
    scene = rg.Scene.from_spec({"robot": "fetch", "object": {"mesh": str(MUSTARD), "pose": far}, "obstacles": [TABLE]})
    req = rg.PlanRequest(planner="reachgrasp", steps=1)
    c = P._antipodal(scene, P._energy("sa-ours", req.weights), req, np.random.SeedSequence(0))
    assert c is not None and sorted(c.order.tolist()) == list(range(len(c.T_op)))
    reach = c.terms.reachable[c.order]
    assert reach.any() and not reach.all()
    k = int(reach.sum())
    assert reach[:k].all()  # the SDF-reachable ones first
    _, _, target = antipodal_candidates(scene, np.random.default_rng(np.random.SeedSequence(0)))
    lever = np.linalg.norm(target - scene.object.center_of_mass, axis=1)[c.order[:k]]
    assert np.all(np.diff(lever) >= 0)  # nearest the centre of mass first
    assert np.all(np.diff(c.terms.R[c.order[k:]]) <= 0)  # then the highest SDF value first
