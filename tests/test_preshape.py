"""Synchronized pre-shapes: every touching finger started equally far from its contact."""

from pathlib import Path

import numpy as np
import pytest
import coal

import reachgrasp as rg
from reachgrasp.grasping.hand import Hand
from reachgrasp.grasping.preshape import approach_is_free, synchronized_preshape
from reachgrasp.kinematics.collision_world import CollisionWorld

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def barrett():
    return Hand.load("staubli_barrett")


@pytest.fixture(scope="module")
def fetch():
    return Hand.load("fetch")


def test_touching_fingers_start_as_far_from_contact_as_the_nearest(barrett, fetch):
    pre = np.array([0.3, 0.2, 0.5, 0.3])
    closed = np.array([0.3, 1.0, 1.0, 1.2])
    links = ["bh_finger_12_link", "bh_finger_23_link", "bh_finger_33_link", "bh_base_link"]
    np.testing.assert_allclose(synchronized_preshape(barrett, pre, closed, links), [0.3, 0.5, 0.5, 0.7])
    # a finger that does not touch keeps its pre-shape
    np.testing.assert_allclose(synchronized_preshape(barrett, pre, closed, links[1:]), [0.3, 0.2, 0.5, 0.7])
    assert synchronized_preshape(barrett, pre, closed, ["bh_finger_12_link", "bh_base_link"]) is None
    assert synchronized_preshape(barrett, pre, pre + [0, 0.4, 0.4, 0.4], links) is None  # equally far already
    assert synchronized_preshape(fetch, [0.05], [0.01], ["l_gripper_finger_link", "r_gripper_finger_link"]) is None


def test_the_approach_is_checked_back_along_its_whole_length(fetch):
    T = np.eye(4)
    a = np.array([1.0, 0.0, 0.0])  # the Fetch approaches along its palm x
    world = CollisionWorld()
    assert approach_is_free(fetch, T, [0.05], world, a, 0.1)
    world.add("box", coal.Box(0.02, 0.3, 0.3), np.array(
        [[1, 0, 0, -0.05], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]))  # 5 cm behind the palm  # fmt: skip
    assert not fetch.in_collision(T, [0.05], world)
    assert not approach_is_free(fetch, T, [0.05], world, a, 0.1)
    assert approach_is_free(fetch, T, [0.05], world, a, 0.01)


def test_synchronized_preshapes_keep_the_grasps_and_start_the_touching_fingers_equally_far():
    """The same grasps as the annealer's pre-shape (the palm poses), each either unchanged or re-closed from a
    pre-shape whose touching fingers travel equally far; every one still verified with force closure."""
    mustard = REPO / "objects" / "006_mustard_bottle" / "mesh.obj"
    scene = rg.Scene.from_spec({"robot": "staubli_barrett",
                                "object": {"mesh": str(mustard), "pose": [-0.45, 0.0, -0.35, 0, 0, 0, 1]}})  # fmt: skip
    kw = dict(steps=400, n_grasps=4, seed=1, extra_rounds=1, rescue_rounds=2)
    base = rg.plan(scene, "reachgrasp", preshape="search", **kw)
    sync = rg.plan(scene, "reachgrasp", **kw)  # the default
    assert base.n_returned > 0
    key = lambda g: tuple(np.round(g.pose_in_object.as7(), 9))  # noqa: E731
    assert sorted(map(key, base.grasps)) == sorted(map(key, sync.grasps))
    before = {key(g): g for g in base.grasps}
    hand = scene.hand
    changed = 0
    for g in sync.grasps:
        assert g.force_closure and g.reachability_test == "ik" and g.arm_joint_values
        b = before[key(g)]
        if np.allclose(g.pregrasp_dofs, b.pregrasp_dofs):
            continue
        changed += 1
        travel = np.abs(np.asarray(g.dofs) - np.asarray(g.pregrasp_dofs))[hand.close_velocity != 0]
        moved = travel[travel > 1e-3]
        assert len(moved) >= 2 and np.ptp(moved) < 0.05  # re-closed from the pre-shape: they arrive together
    assert changed > 0
