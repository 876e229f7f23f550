"""Batched FK / Jacobian against Pinocchio; grid and rotation conventions."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from reachgrasp.reachability.grid import GRID_PRESETS
from reachgrasp.kinematics.chain import fk, fk_jacobian, reach_bounds
from reachgrasp.resources import load_robot
from reachgrasp.rotations import matrix_to_rpy, pose6_to_matrix, rpy_to_matrix

CASES = [("fetch", None), ("fetch", "arm_with_torso"), ("staubli_barrett", None)]


def _random_q(robot, n, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    return lo + (hi - lo) * rng.random((n, robot.n_dof))


@pytest.mark.parametrize("name,group", CASES)
def test_fk_matches_pinocchio(name, group):
    r = load_robot(name, group)
    th = _random_q(r, 100)
    np.testing.assert_allclose(fk(r, th), r.fk(th), atol=1e-12, rtol=0)


@pytest.mark.parametrize("name,group", CASES)
def test_jacobian_matches_pinocchio(name, group):
    r = load_robot(name, group)
    th = _random_q(r, 30, seed=1)
    _, _, J = fk_jacobian(r, th)
    m, d = r.model, r.model.createData()
    cols = [m.idx_vs[j] for j in r.joint_ids]
    Rbw = r.T_base_world[:3, :3]
    for k, t in enumerate(th):
        Jp = pin.computeFrameJacobian(m, d, r.to_pin_q(t)[0], r.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)[:, cols]
        ref = np.vstack([Rbw @ Jp[:3], Rbw @ Jp[3:]])
        np.testing.assert_allclose(J[k], ref, atol=1e-12, rtol=0)


@pytest.mark.parametrize("name,group", CASES)
def test_reach_bound_is_safe(name, group):
    """The wrist point of any configuration lies inside the reach bound."""
    r = load_robot(name, group)
    a, b, w_ee, radius = reach_bounds(r)
    T = fk(r, _random_q(r, 5000, seed=2))
    w = T[:, :3, 3] + T[:, :3, :3] @ w_ee
    ab = b - a
    t = np.clip(((w - a) @ ab) / max(ab @ ab, 1e-300), 0, 1) if ab @ ab > 0 else np.zeros(len(w))
    d = np.linalg.norm(w - (a + t[:, None] * ab), axis=1)
    assert d.max() <= radius + 1e-9
    assert d.max() > 0.8 * radius  # and not absurdly loose


def test_paper_grid_count():
    g = GRID_PRESETS["paper"]
    assert g.shape == (12, 22, 20, 2, 8, 8)
    assert g.n_poses == 675_840
    assert load_robot("fetch").config.grid().n_poses == 675_840


def test_rpy_round_trip():
    rng = np.random.default_rng(3)
    rpy = np.column_stack([rng.uniform(-np.pi, np.pi, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(-np.pi, np.pi, 500)])
    np.testing.assert_allclose(matrix_to_rpy(rpy_to_matrix(rpy)), rpy, atol=1e-12)
    # Convention: R = Rz(yaw) Ry(pitch) Rx(roll).
    r, p, y = 0.3, -0.4, 1.1
    Rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    Rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    np.testing.assert_allclose(pose6_to_matrix([0, 0, 0, r, p, y])[:3, :3], Rz @ Ry @ Rx, atol=1e-15)
