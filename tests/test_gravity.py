"""Holding weight of a closed grasp: the static linear program against gravity with drive limits."""

import numpy as np
import pytest

from reachgrasp.grasping.gravity import W_CAP, holding_weight, joint_loads
from reachgrasp.grasping.gravity import _cone_edges

MU, F = 0.4, 60.0


def _pinch(pad: float = 0.0, com=(0.0, 0.0, 0.0)):
    """A parallel jaw along x pinching at x = +-0.02 m; each pad a single point (pad = 0) or a square of 4 points
    of half-side ``pad`` in the y-z plane; each finger a prismatic joint along its closing direction."""
    offs = [(0.0, 0.0)] if pad == 0 else [(-pad, -pad), (-pad, pad), (pad, -pad), (pad, pad)]
    P, N = [], []
    for side in (+1, -1):
        for dy, dz in offs:
            P.append((side * 0.02, dy, dz))
            N.append((-side, 0.0, 0.0))  # the pad pushes into the object
    P, N = np.array(P), np.array(N)
    k = len(offs)
    on = np.zeros((2, len(P)), dtype=bool)
    on[0, :k], on[1, k:] = True, True
    axes = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])  # each finger closes toward the object
    loads = joint_loads(P, _cone_edges(N, MU), on, axes, np.zeros((2, 3)), np.array([True, True]))
    return P, N, loads, np.array([F, F]), np.asarray(com, dtype=np.float64)


def test_a_centred_pinch_holds_twice_the_friction_of_one_pad():
    P, N, L, e, com = _pinch()
    assert holding_weight(P, N, com, MU, L, e) == pytest.approx(2 * MU * F, rel=1e-6)


def test_without_drive_limits_force_closure_holds_any_weight_and_no_contact_holds_none():
    P, N, _, _, com = _pinch(pad=0.005)
    assert holding_weight(P, N, com, MU) == pytest.approx(W_CAP)
    assert holding_weight(np.zeros((0, 3)), np.zeros((0, 3)), com, MU) == 0.0


def test_point_pads_resist_no_torque_about_the_jaw_axis_patches_do_and_less_the_farther_the_mass():
    # the centre of mass 5 cm beside the jaw axis (along y, gravity along -z): its weight twists about x
    P, N, L, e, com = _pinch(pad=0.0, com=(0.0, 0.05, 0.0))
    assert holding_weight(P, N, com, MU, L, e) == pytest.approx(0.0, abs=1e-9)
    held = [holding_weight(*_pinch(pad=0.008, com=(0.0, y, 0.0))[:2], np.array([0.0, y, 0.0]), MU,
                           *_pinch(pad=0.008)[2:4]) for y in (0.0, 0.02, 0.05, 0.1)]  # fmt: skip
    assert held[0] == pytest.approx(2 * MU * F, rel=1e-6)
    assert all(a > b > 0 for a, b in zip(held, held[1:]))


def test_a_self_locking_finger_pressing_along_gravity_costs_the_pinch_its_push():
    """Two bounded jaws pinch along x; a third, self-locking finger presses down (along gravity) from the top. Free to
    push less, it would cost nothing; self-locking, it pushes at least its limit and the pinch's friction carries
    that push before any weight."""
    mu = 0.8
    P = np.array([[0.02, 0.0, 0.0], [-0.02, 0.0, 0.0], [0.0, 0.0, 0.02]])
    N = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    on = np.eye(3, dtype=bool)
    axes = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # each finger closes toward the object
    L = joint_loads(P, _cone_edges(N, mu), on, axes, np.zeros((3, 3)), np.array([True, True, True]))
    e = np.array([F, F, F])
    bounded = holding_weight(P, N, np.zeros(3), mu, L, e)
    assert bounded == pytest.approx(2 * mu * F, rel=1e-6)
    # the third finger closes along its axis; its load is -(f . axis), so pushing at least F is tau_3 / F <= -1
    pushes = np.array([[0.0, 0.0, 1.0 / F]])
    locked = holding_weight(P, N, np.zeros(3), mu, L, e, pushes=pushes, free=np.array([False, False, True]))
    assert locked == pytest.approx((2 * mu - 1) * F, rel=1e-6)
    assert holding_weight(P, N, np.zeros(3), 0.4, joint_loads(P, _cone_edges(N, 0.4), on, axes, np.zeros((3, 3)),
                          np.array([True, True, True])), e, pushes=pushes, free=np.array([False, False, True])) == 0.0  # fmt: skip


def test_the_barretts_fingers_are_self_locking_and_the_fetchs_jaws_are_not():
    from reachgrasp.grasping.hand import Hand

    assert Hand.load("staubli_barrett").self_locking.tolist() == [False, True, True, True]
    assert not Hand.load("fetch").self_locking.any()


def test_squeeze_study_a_centred_pinch_holds_the_same_and_an_unbalanced_squeeze_holds_nothing():
    """scripts/squeeze_study.py: with the drive pushing at its limit a centred Fetch pinch of a ball holds what the
    planner's check says; a single pad pushed at its limit with nothing opposite it holds nothing."""
    import sys
    from pathlib import Path

    import trimesh

    from reachgrasp.grasping.closing import close_one
    from reachgrasp.grasping.gravity import grasp_holding_weight
    from reachgrasp.grasping.objects import GraspObject
    from reachgrasp.resources import load_robot
    from reachgrasp.scene import Scene

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    import squeeze_study

    T_bp = np.eye(4)
    T_bp[:3, 3] = [0.6, 0.0, 1.3]
    T_bo = T_bp.copy()
    T_bo[0, 3] += 0.175  # the ball between the pads
    scene = Scene(load_robot("fetch"), GraspObject(trimesh.creation.icosphere(subdivisions=4, radius=0.02)), T_bo, [])
    closed = close_one(scene, T_bp, scene.hand.dof_upper.copy(), scene.object)
    assert set(closed.contact_links) == {"l_gripper_finger_link", "r_gripper_finger_link"}
    com = T_bo[:3, 3]
    args = (scene.hand, T_bp, closed.joint_values, closed.contact_points, closed.contact_normals,
            closed.contact_links, com)  # fmt: skip
    check = grasp_holding_weight(*args)
    assert 0 < check < W_CAP
    assert squeeze_study.squeeze_weight(*args, variant="equal") == pytest.approx(check, rel=1e-6)
    assert squeeze_study.squeeze_weight(*args, variant="self_locking") >= check * (1 - 1e-9)
    r = np.asarray(closed.contact_links) == "r_gripper_finger_link"
    one = (scene.hand, T_bp, closed.joint_values, closed.contact_points[r], closed.contact_normals[r],
           np.asarray(closed.contact_links)[r], com)  # fmt: skip
    assert squeeze_study.squeeze_weight(*one, variant="equal") == 0.0
