"""Arm motion planning (OMPL RRT-Connect + coal checks): free paths succeed, invalid goals fail, paths are valid."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("ompl", reason="OMPL (the 'eval' extra: pip install 'reachgrasp[eval]') plans the arm motions")

from reachgrasp.kinematics.collision import FREE, CollisionChecker  # noqa: E402
from reachgrasp.kinematics.robot_world import as_geometry_list  # noqa: E402
from reachgrasp.evaluation.motion import MotionChecker, plan_arm_motion  # noqa: E402
from reachgrasp.obstacles import Box  # noqa: E402
from reachgrasp.kinematics.robot import load_robot  # noqa: E402

Q_FORWARD = np.array([0.0, 0.3, 0.0, -1.2, 0.0, 0.9, 0.0])  # Fetch arm stretched forward, hand ~0.75 m out


def T(x: float, y: float, z: float) -> np.ndarray:
    M = np.eye(4)
    M[:3, 3] = (x, y, z)
    return M


@pytest.fixture(scope="module")
def fetch():
    return load_robot("fetch")


def _dense(path: np.ndarray, step: float = 0.005) -> np.ndarray:
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        out.append(a + (b - a) * (np.arange(1, k + 1) / k)[:, None])
    return np.concatenate(out)


def test_straight_free_path_succeeds(fetch):
    qa = Q_FORWARD
    qb = Q_FORWARD + np.array([0.3, -0.1, 0.2, 0.2, 0.3, -0.2, 0.5])
    assert np.all(CollisionChecker(fetch).classify(_dense(np.stack([qa, qb]))) == FREE)  # the segment is free
    res = plan_arm_motion(fetch, qa, qb, [], time_limit=2.0, seed=0)
    assert res.success and res.reason == "ok"
    np.testing.assert_allclose(res.path[0], qa, atol=1e-9)
    np.testing.assert_allclose(res.path[-1], qb, atol=1e-9)
    assert len(res.path) == 2  # the direct connection, after simplification


def test_goal_inside_an_obstacle_fails(fetch):
    palm = fetch.fk(Q_FORWARD[None])[0, :3, 3]
    block = Box(size=(0.3, 0.3, 0.3), T_base_obstacle=T(*palm))
    res = plan_arm_motion(fetch, fetch.home, Q_FORWARD, [block], time_limit=1.0, seed=0)
    assert not res.success and res.path is None
    assert res.reason == "goal_invalid" and res.details["collision"] == "env"


def test_path_around_a_table_is_valid_everywhere_and_deterministic(fetch):
    table = Box(size=(0.8, 1.2, 0.05), T_base_obstacle=T(0.95, 0.0, 0.55))
    res = plan_arm_motion(fetch, fetch.home, Q_FORWARD, [table], time_limit=5.0, seed=3)
    assert res.success
    # independent check (the IK's collision checker): every waypoint and the segments between them, 5 mrad apart
    dense = _dense(res.path)
    assert np.all(CollisionChecker(fetch, list(fetch.environment) + [table]).classify(dense) == FREE)
    lo = np.where(fetch.continuous, -np.pi, fetch.lower)
    hi = np.where(fetch.continuous, np.pi, fetch.upper)
    assert np.all((res.path >= lo - 1e-9) & (res.path <= hi + 1e-9))
    again = plan_arm_motion(fetch, fetch.home, Q_FORWARD, [table], time_limit=5.0, seed=3)
    np.testing.assert_array_equal(res.path, again.path)


def test_hand_may_touch_the_object_only_near_the_goal(fetch):
    """An object between the fingers at the goal: allowed in the approach region, a hand collision elsewhere;
    the same object on the forearm is never allowed."""
    T_palm = fetch.fk(Q_FORWARD[None], fetch.config.palm_frame)[0]
    at_pads = T_palm @ T(0.167, 0.0, 0.0)
    obj = as_geometry_list([Box(size=(0.05, 0.05, 0.05), T_base_obstacle=at_pads)])
    chk = MotionChecker(fetch, Q_FORWARD, [], obj, goal_hand_dofs=[0.025])
    assert chk.first_collision(Q_FORWARD) is None
    strict = MotionChecker(fetch, Q_FORWARD, [], obj, hand_dofs=[0.02], approach_radius=-1.0)  # no approach region
    assert strict.first_collision(Q_FORWARD) == "hand_object"
    res = plan_arm_motion(fetch, fetch.home, Q_FORWARD, [], obj, time_limit=5.0, seed=0, goal_hand_dofs=[0.025])
    assert res.success
    # the forearm (elbow_flex_link's child) through the object: an arm-object collision, even at the goal
    T_fore = fetch.fk(Q_FORWARD[None], "forearm_roll_link")[0]
    on_arm = as_geometry_list([Box(size=(0.08, 0.08, 0.08), T_base_obstacle=T_fore @ T(0.1, 0.0, 0.0))])
    res = plan_arm_motion(fetch, fetch.home, Q_FORWARD, [], on_arm, time_limit=1.0, seed=0)
    assert not res.success and res.details.get("collision") == "arm_object"


def test_continuous_joints_are_wrapped_into_bounds(fetch):
    q = Q_FORWARD.copy()
    q2 = q.copy()
    q2[fetch.continuous] += 2 * np.pi  # the same configuration, angles outside [-pi, pi]
    res = plan_arm_motion(fetch, q, q2, [], time_limit=1.0, seed=0)
    assert res.success
    np.testing.assert_allclose(res.path[-1], q, atol=1e-9)
