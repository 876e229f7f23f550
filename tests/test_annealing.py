"""GraspIt!'s SA: schedule, Ingber neighbours, step counting, best list, determinism; search-space poses."""

import math

import numpy as np
import pytest

from reachgrasp.grasping.annealing import (
    ANNEAL_DEFAULT,
    BestList,
    anneal,
    ingber,
    neighbour,
    temperature,
)
from reachgrasp.grasping.search_space import (
    SearchSpace,
    pose_to_state,
    state_distance,
    state_to_pose,
    states_to_poses,
)

SPACE = SearchSpace.axis_angle([-4.0, -4.0], [4.0, 4.0])
A_FETCH = np.array([[0, 0, 1, 0.135], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])  # approach frame, spec §1.2


def test_schedule_matches_spec_table():
    assert temperature(30000) == pytest.approx(9.36e-6, rel=2e-3)
    assert temperature(40000) == pytest.approx(3.69e-6, rel=2e-3)
    # (the spec's 50000 row says 1.76e-6; the formula gives 1.7545e-6, a rounding slip in the table)
    assert temperature(50000) == pytest.approx(1.7545e-6, rel=1e-4)
    assert temperature(70000) == pytest.approx(5.49e-7, rel=2e-3)
    assert ANNEAL_DEFAULT.k0 == 30000 and ANNEAL_DEFAULT.err_adj == 1e-6
    assert ANNEAL_DEFAULT.neighbour_temperature(30000) == pytest.approx(ANNEAL_DEFAULT.accept_temperature(30000))


def test_ingber_samples_in_unit_interval_with_spec_statistics():
    u = np.random.default_rng(0).random(200_000)
    T = temperature(30000)
    y = ingber(u, T)
    assert np.all(np.abs(y) <= 1.0)
    assert abs(np.mean(y > 0) - 0.5) < 0.01
    assert np.median(np.abs(y)) == pytest.approx(0.0031, rel=0.05)
    assert np.mean(np.abs(y) > 0.1) == pytest.approx(0.20, abs=0.01)
    assert ingber(np.array([0.0, 0.5, 1.0]), T) == pytest.approx([-1.0, 0.0, 1.0])


def test_neighbours_stay_in_range_and_phi_wraps():
    rng = np.random.default_rng(1)
    x = SPACE.default.copy()
    x[4] = math.pi - 1e-3
    for _ in range(2000):
        y = neighbour(x, 0.5, SPACE, rng)
        assert np.all(y >= SPACE.lower) and np.all(y <= SPACE.upper)
    wrapped = [neighbour(x, 1.0, SPACE, rng)[4] for _ in range(500)]
    assert min(wrapped) < 0  # phi crossed +pi and came back at -pi


def test_space_defaults_follow_graspit():
    assert SPACE.default.tolist()[:6] == [0.0, 0.0, 350.0, 0.0, 0.0, pytest.approx(math.pi / 2)]
    assert SPACE.default[6:].tolist() == [-4.0, -4.0]
    assert SPACE.max_jump[6:].tolist() == [2.0, 2.0]
    assert SPACE.circular.tolist() == [False] * 4 + [True] + [False] * 3


def test_state_pose_round_trip_and_rigidity():
    rng = np.random.default_rng(2)
    X = rng.uniform(SPACE.lower, SPACE.upper, size=(200, SPACE.n_vars))
    T = states_to_poses(X, A_FETCH)
    R = T[:, :3, :3]
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(T[:, 3], [0, 0, 0, 1])
    X2 = pose_to_state(T, A_FETCH, X[:, 6:])
    assert np.allclose(states_to_poses(X2, A_FETCH), T, atol=1e-9)
    # the approach-frame origin sits at (Tx, Ty, Tz) mm
    assert np.allclose((T @ A_FETCH)[:, :3, 3] * 1e3, X[:, :3])


def test_state_distance():
    x = SPACE.default.copy()
    y = x.copy()
    y[0] += 50.0
    assert state_distance(x, y, 100.0) == pytest.approx(0.5)
    z = x.copy()
    z[5] += math.pi / 2  # 90 deg more about the same axis
    assert state_distance(x, z, 100.0) == pytest.approx(0.25)
    w = x.copy()
    w[6] = 3.0  # posture is ignored
    assert state_distance(x, w, 100.0) == 0.0


def test_best_list_is_sorted_and_distinct():
    rng = np.random.default_rng(3)
    bl = BestList(SPACE.n_vars, 50.0, size=20)
    for _ in range(2000):
        x = rng.uniform(SPACE.lower, SPACE.upper)
        bl.offer(x, float(rng.normal()))
    X, E = bl.states(), bl.energies()
    assert len(X) == 20 and np.all(np.diff(E) >= 0)
    for i in range(len(X)):
        for j in range(i):
            assert state_distance(X[i], X[j], 50.0) >= 0.2
    # a near-duplicate that is better replaces the worse one
    bl2 = BestList(SPACE.n_vars, 50.0, size=5)
    bl2.offer(SPACE.default, 1.0)
    bl2.offer(SPACE.default + 1e-3, 0.5)
    bl2.offer(SPACE.default + 2e-3, 0.7)
    assert bl2.count == 1 and bl2.energies()[0] == 0.5


def _quadratic(target):
    def ev(x):
        return float(np.sum((x[:3] - target) ** 2)) / 100.0

    return ev


def test_anneal_is_deterministic_and_improves():
    ev = _quadratic(np.array([10.0, 20.0, 30.0]))
    a = anneal(ev, SPACE, 3000, np.random.default_rng(5), 100.0)
    b = anneal(ev, SPACE, 3000, np.random.default_rng(5), 100.0)
    c = anneal(ev, SPACE, 3000, np.random.default_rng(6), 100.0)
    assert np.array_equal(a.states, b.states) and np.array_equal(a.energies, b.energies)
    assert not np.array_equal(a.states, c.states)
    assert a.stats.steps == 3000 and a.stats.final_k == 33000
    assert a.energies[0] < ev(SPACE.default)
    assert np.all(np.diff(a.energies) >= 0)


def test_fail_iterations_do_not_advance_the_counter_and_cannot_loop_forever():
    calls = {"n": 0}

    def ev(x):  # every other call is illegal
        calls["n"] += 1
        return None if calls["n"] % 2 else 1.0

    r = anneal(ev, SPACE, 100, np.random.default_rng(0), 100.0)
    assert r.stats.steps == 100 and r.stats.fails == 0 and r.stats.evaluations == 200

    r2 = anneal(lambda x: None, SPACE, 50, np.random.default_rng(0), 100.0)
    assert r2.stats.stopped_early and r2.stats.steps == 0
    assert r2.stats.fails == 51 and r2.stats.evaluations == 51 * 11
    assert len(r2.states) == 0


def test_first_legal_neighbour_is_accepted():
    r = anneal(lambda x: 5e7, SPACE, 1, np.random.default_rng(0), 100.0)
    assert r.stats.jumps == 1
    assert len(r.states) == 0  # 5e7 is above the best-list offer limit (1e5)
    r = anneal(lambda x: 3.0, SPACE, 1, np.random.default_rng(0), 100.0)
    assert r.energies.tolist() == [3.0]
