"""The evaluation's independent reachability check: TRAC-IK + the ground truth's collision checks."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from reachgrasp.evaluation.ground_truth import grasp_from_palm, grasp_ik
from reachgrasp.evaluation.tracik_check import cross_check, tracik_available
from reachgrasp.grasping.objects import GraspObject
from reachgrasp.obstacles import Box
from reachgrasp.resources import load_robot
from reachgrasp.scene import Scene

pytestmark = pytest.mark.skipif(not tracik_available(), reason="pytracik (TRAC-IK) is not installed: pip install pytracik "
                                "(in the 'test' and 'bench' extras; .ci/run installs '.[test]')")  # fmt: skip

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
    return grasp_from_palm(robot, T_base_object @ T(-PALM_TO_PADS, 0, 0), [0.025], T_base_object=T_base_object,
                           hand=scene.hand)  # fmt: skip


def test_tracik_confirms_reachable_and_rejects_unreachable_grasps(fetch, small_box):
    """Free space: a pinch in front of the robot is confirmed with a solution at the pose; one 2.5 m up has none."""
    sc = Scene(fetch, small_box, T(0.75, 0.0, 0.75), [])
    gs = [_pinch(fetch, sc, T(0.75, 0.0, 0.75)), _pinch(fetch, sc, T(0.75, 0.0, 2.5))]
    near, far = cross_check(sc, gs)
    assert near.success and near.reason == "ok"
    np.testing.assert_allclose(fetch.fk(near.q[None])[0], gs[0].ee_pose.matrix(), atol=2e-3)
    assert not far.success and far.q is None and far.reason == "no_ik"
    assert [v.success for v in cross_check(sc, gs)] == [True, False]  # deterministic per pose


def test_tracik_applies_the_scene_collisions(fetch, small_box):
    """A grasp under a table whose arm must pass through it: TRAC-IK finds IK, every solution collides -- the
    same verdict as the evaluation's own IK; without the table both accept it."""
    To = T(0.75, 0.0, 0.45)
    table = Box(size=(1.2, 1.4, 0.04), T_base_obstacle=T(0.75, 0.0, 0.55))
    blocked = Scene(fetch, small_box, To, [table])
    g = _pinch(fetch, blocked, To)
    (v,) = cross_check(blocked, [g])
    (gt,) = grasp_ik(blocked, [g])
    assert not v.success and v.reason == "collision" and v.collisions.get("env", 0) > 0 and not gt.success
    free = Scene(fetch, small_box, To, [])
    (v_free,) = cross_check(free, [g])
    assert v_free.success and grasp_ik(free, [g])[0].success


def test_tracik_arm_may_not_touch_the_target(fetch):
    """A bar extending back towards the robot through the wrist: arm-object contact, rejected."""
    To = T(0.75, 0.0, 0.75)
    backward = trimesh.creation.box((0.40, 0.04, 0.04))
    backward.apply_translation((-0.18, 0.0, 0.0))
    sc = Scene(fetch, GraspObject(backward), To, [])
    (v,) = cross_check(sc, [_pinch(fetch, sc, To)])
    assert not v.success and v.collisions.get("arm_object", 0) > 0


def test_tracik_on_the_staubli(small_box):
    """The Staubli-Barrett's chain root is not its base frame: the end-effector pose of a collision-free arm
    configuration is confirmed, with a solution on that pose."""
    from reachgrasp.kinematics.robot_world import RobotWorld

    robot = load_robot("staubli_barrett")
    sc = Scene(robot, small_box, T(0.0, 0.0, 10.0), [])  # the target far away: only the arm and its cell matter
    dofs = [0.0] * len(sc.hand.dof_names)
    world = RobotWorld(robot, [], [], hand_dofs=dofs, hand=sc.hand)
    q = next(q for q in (robot.home + d for d in np.linspace(0.1, 0.6, 6)[:, None] * np.array([1, -1, 1, 1, 1, 1][: robot.n_dof]))
             if world.first_collision(q, ("self", "env")) is None)  # fmt: skip
    T_be = robot.fk(q[None])[0]
    g = grasp_from_palm(robot, T_be @ robot.T_ee_palm, dofs, hand=sc.hand)
    (v,) = cross_check(sc, [g])
    assert v.success, v
    np.testing.assert_allclose(robot.fk(v.q[None])[0], T_be, atol=2e-3)
