"""Grasp reachability ground truth: collision-free IK in the full scene; only the hand may touch the target object."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from reachgrasp.kinematics.collision_world import CollisionWorld
from reachgrasp.kinematics.robot_world import RobotWorld, object_pieces
from reachgrasp.evaluation.ground_truth import grasp_from_palm, grasp_ik
from reachgrasp.kinematics.ik import pose_errors
from reachgrasp.grasping.objects import GraspObject
from reachgrasp.obstacles import Box
from reachgrasp.resources import load_robot
from reachgrasp.scene import Scene

PALM_TO_PADS = 0.167  # m along the Fetch palm's +x (approach) from wrist_roll_link to the finger pads' centre


def T(x: float, y: float, z: float) -> np.ndarray:
    M = np.eye(4)
    M[:3, 3] = (x, y, z)
    return M


@pytest.fixture(scope="module")
def fetch():
    return load_robot("fetch")


@pytest.fixture(scope="module")
def small_box():
    return GraspObject(trimesh.creation.box((0.05, 0.05, 0.05)))


def _pinch(robot, scene, T_base_object):
    """A horizontal Fetch pinch (approach +x of the base) centred on the object."""
    return grasp_from_palm(robot, T_base_object @ T(-PALM_TO_PADS, 0, 0), [0.025], T_base_object=T_base_object,
                           hand=scene.hand)


def test_free_space_grasp_is_accepted_with_a_verified_solution(fetch, small_box):
    To = T(0.75, 0.0, 0.75)
    sc = Scene(fetch, small_box, To, [])
    g = _pinch(fetch, sc, To)
    (res,) = grasp_ik(sc, [g])
    assert res.success and res.reason == "ok"
    pe, re = pose_errors(fetch, res.q[None], g.ee_pose.matrix()[None])
    assert pe[0] < 1e-3 and re[0] < 1e-2
    assert fetch.within_limits(np.where(fetch.continuous, 0.0, res.q))[0]
    # independently: the solution is free of self / environment collisions and of arm-object contact
    w = RobotWorld(fetch, [], object_pieces(sc), hand_dofs=g.dofs, hand=sc.hand)
    assert w.first_collision(res.q, ("self", "env", "arm_object")) is None


def test_grasp_under_a_table_whose_arm_must_pass_through_it_is_rejected(fetch, small_box):
    To = T(0.75, 0.0, 0.45)
    table = Box(size=(1.2, 1.4, 0.04), T_base_obstacle=T(0.75, 0.0, 0.55))  # spans x 0.15..1.35, bottom at 0.53 m
    g_scene = Scene(fetch, small_box, To, [table])
    g = _pinch(fetch, g_scene, To)
    # the hand alone (closed on the box) is clear of the table: only the arm can be blocked
    w = CollisionWorld()
    w.add_obstacle(table)
    assert not g_scene.hand.in_collision(g.pose_in_base.matrix(), g.dofs, w)
    # without the table the grasp is reachable ...
    (free,) = grasp_ik(Scene(fetch, small_box, To, []), [g])
    assert free.success
    # ... with it, every IK solution found collides: rejected as an environment collision
    (blocked,) = grasp_ik(g_scene, [g])
    assert not blocked.success and blocked.q is None
    assert blocked.reason == "env_collision" and blocked.collisions.get("env", 0) > 0


def test_grasp_below_the_table_top_is_rejected(fetch, small_box):
    """Object inside the table slab: the closed hand itself intersects the table."""
    table = Box(size=(0.8, 1.2, 0.1), T_base_obstacle=T(0.8, 0.0, 0.65))
    To = T(0.75, 0.0, 0.65)
    sc = Scene(fetch, small_box, To, [table])
    (res,) = grasp_ik(sc, [_pinch(fetch, sc, To)])
    assert not res.success and res.reason == "env_collision"


def test_only_the_hand_may_touch_the_target_object(fetch):
    """A bar grasped at one end: reaching forward along it only the fingers and palm touch it (accepted); a bar
    extending back towards the robot runs through the wrist and forearm (arm-object contact: rejected)."""
    To = T(0.75, 0.0, 0.75)
    forward = trimesh.creation.box((0.40, 0.04, 0.04))
    forward.apply_translation((0.18, 0.0, 0.0))  # from the grasp point 0.02 m behind the pads to 0.38 m in front
    backward = trimesh.creation.box((0.40, 0.04, 0.04))
    backward.apply_translation((-0.18, 0.0, 0.0))
    res = {}
    for name, mesh in (("forward", forward), ("backward", backward)):
        sc = Scene(fetch, GraspObject(mesh), To, [])
        (res[name],) = grasp_ik(sc, [_pinch(fetch, sc, To)])
    assert res["forward"].success
    assert not res["backward"].success and res["backward"].collisions.get("arm_object", 0) > 0


def test_batch_results_do_not_depend_on_order(fetch, small_box):
    sc = Scene(fetch, small_box, T(0.75, 0.0, 0.75), [])
    gs = [_pinch(fetch, sc, T(0.75, y, z)) for y, z in ((0.0, 0.75), (0.3, 0.9), (-0.2, 0.6), (0.0, 2.5))]
    a = grasp_ik(sc, gs)
    b = grasp_ik(sc, gs[::-1])[::-1]
    assert [r.success for r in a] == [r.success for r in b]
    assert not a[-1].success and a[-1].reason in ("out_of_reach", "no_ik")
    for ra, rb in zip(a, b):
        if ra.success:
            np.testing.assert_allclose(ra.q, rb.q)


def test_a_world_re_posed_at_other_hand_dofs_checks_as_a_new_one(fetch, small_box):
    To = T(0.75, 0.0, 0.75)
    sc = Scene(fetch, small_box, To, [])
    g = _pinch(fetch, sc, To)
    (res,) = grasp_ik(sc, [g])
    assert res.success
    wide, shut = [0.05], [0.0]  # open: the fingers clear the box; shut: they pass through it
    fresh = RobotWorld(fetch, [], object_pieces(sc), hand_dofs=shut, hand=sc.hand)
    other = RobotWorld(fetch, [], object_pieces(sc), hand_dofs=wide, hand=sc.hand)
    reused = RobotWorld(fetch, [], object_pieces(sc), hand_dofs=wide, hand=sc.hand)
    reused.set_hand_dofs(shut)
    rng = np.random.default_rng(0)
    qs = res.q + rng.normal(0.0, 0.01, (40, len(res.q)))
    verdicts = [[w.first_collision(q, ("hand_object",)) for q in qs] for w in (fresh, reused, other)]
    assert verdicts[1] == verdicts[0]
    assert verdicts[2] != verdicts[0]  # the re-posing matters: the open hand checks differently
