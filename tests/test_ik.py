"""Collision-free IK: solutions verified independently; unreachable targets rejected with a reason."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from reachgrasp.kinematics.collision import checker_for
from reachgrasp.kinematics.ik import IKSettings, IKSolver, Reason, arm_collides, ik_one, pose_errors, solve_ik
from reachgrasp.kinematics.chain import fk
from reachgrasp.obstacles import Box
from reachgrasp.resources import load_robot
from reachgrasp.rotations import pose6_to_matrix


def _pin_self_collides(robot, th):
    m, g = robot.model, robot.collision_model
    d, gd = m.createData(), g.createData()
    return np.array([pin.computeCollisions(m, d, g, gd, robot.to_pin_q(t)[0], True) for t in th])


def _free_configs(robot, n, seed):
    solver = IKSolver(robot)
    th = solver.random_seeds(4 * n, np.random.default_rng(seed))
    free = checker_for(robot).classify(th) == 0
    return th[free][:n]


@pytest.mark.parametrize("name,group", [("fetch", None), ("fetch", "arm_with_torso"), ("staubli_barrett", None)])
def test_solutions_of_reachable_targets_are_verified(name, group):
    r = load_robot(name, group)
    T = fk(r, _free_configs(r, 150, seed=4))
    res = solve_ik(r, T)
    assert res.success.mean() > 0.97
    ok = res.success
    q = res.q[ok]
    pe, re = pose_errors(r, q, T[ok])
    assert pe.max() <= 1e-3 and re.max() <= 1e-2
    assert r.within_limits(np.where(np.isfinite(r.lower), q, 0.0)).all()
    assert not _pin_self_collides(r, q).any()
    assert not checker_for(r).env_collides(q).any()
    assert np.all(np.isnan(res.q[~ok]))
    assert set(np.unique(res.reason[ok])) == {Reason.OK}


def test_far_and_inside_body_targets_rejected():
    r = load_robot("fetch")
    far = pose6_to_matrix(np.array([[3.0, 0, 0.8, 0, 0, 0], [0.5, 0.0, 2.5, 0, 0, 0]]))
    res = solve_ik(r, far)
    assert not res.success.any()
    assert (res.reason == Reason.OUT_OF_REACH).all()
    # Inside the torso / base: in reach, but no collision-free solution.
    inside = np.array([[0.0, 0.0, 0.5, 0, 0, a] for a in np.linspace(-3, 3, 8)] + [[0.05, 0.0, 0.2, 0, 0, 0]])
    res = solve_ik(r, inside)
    assert not res.success.any()
    assert set(np.unique(res.reason)) <= {Reason.NO_IK, Reason.SELF_COLLISION, Reason.ENV_COLLISION}
    assert np.isnan(res.q).all()


def test_environment_collision_reason():
    """A Staubli target below the table top: any IK solution puts the hand in the table."""
    r = load_robot("staubli_barrett")
    res = solve_ik(r, np.array([[-0.7, 0.0, -0.45, 0.0, 0.0, 0.0]]))
    assert not res.success[0]
    assert res.reason[0] in (Reason.ENV_COLLISION, Reason.SELF_COLLISION, Reason.NO_IK)


def test_numba_and_numpy_backends_agree():
    r = load_robot("fetch")
    T = fk(r, _free_configs(r, 60, seed=5))
    a = IKSolver(r, IKSettings(backend="numba")).solve(T)
    b = IKSolver(r, IKSettings(backend="numpy")).solve(T)
    np.testing.assert_array_equal(a.success, b.success)
    np.testing.assert_allclose(a.q[a.success], b.q[b.success], atol=1e-8)


def test_continuous_joints_wrapped_and_seeds_used():
    r = load_robot("fetch")
    th = _free_configs(r, 20, seed=6)
    T = fk(r, th)
    res = solve_ik(r, T, seeds=th)  # the exact answer as seed: solved at once, joint values unchanged
    assert res.success.all()
    cont = ~np.isfinite(r.lower)
    assert np.all(np.abs(res.q[:, cont]) <= np.pi + 1e-12)
    np.testing.assert_allclose(res.q, th, atol=1e-9)


def test_ik_one():
    r = load_robot("fetch")
    ok = ik_one(r, [0.6, 0.0, 0.8, 0.0, 0.0, 0.0])
    assert ok.success and ok.reason == Reason.OK and ok.q.shape == (7,)
    assert ok.pos_err < 1e-3 and ok.rot_err < 1e-2
    bad = ik_one(r, [5.0, 0.0, 0.8, 0.0, 0.0, 0.0])
    assert not bad.success and bad.q is None and bad.reason == Reason.OUT_OF_REACH
    assert ik_one(r, pose6_to_matrix([0.6, 0.0, 0.8, 0.0, 0.0, 0.0])).success


def test_arm_collides_with_extra_obstacles():
    r = load_robot("fetch")
    q = ik_one(r, [0.6, 0.0, 0.8, 0.0, 0.0, 0.0]).q
    T_ee = fk(r, q)[0]
    on_hand = Box(size=(0.1, 0.1, 0.1), T_base_obstacle=T_ee)
    far = Box(size=(0.1, 0.1, 0.1), T_base_obstacle=pose6_to_matrix([-2.0, 0, 0.5, 0, 0, 0]))
    got = arm_collides(r, np.stack([q, r.home]), [on_hand])
    assert got[0] and not got[1]  # the tucked arm is nowhere near the hand pose
    assert not arm_collides(r, q[None], [far]).any()
    assert arm_collides(r, q[None], []).shape == (1,)


def test_settings_hash_changes_with_settings():
    a, b = IKSettings(), dataclasses.replace(IKSettings(), restarts=3)
    assert a.hash != b.hash and a.hash == IKSettings().hash
    with pytest.raises(ValueError, match="backend"):
        IKSettings(backend="gpu")
