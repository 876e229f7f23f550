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
