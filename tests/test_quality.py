"""Friction-cone wrenches, potential epsilon (numba hull vs scipy), Ferrari–Canny epsilon and volume."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from reachgrasp.grasping.quality import (
    FRICTION_EDGES_PCWF,
    contact_tangents,
    edge_wrenches,
    force_edges,
    grasp_quality,
    gws_quality,
    hull_epsilon_3d,
    point_contact_edges,
    potential_epsilon,
    potential_epsilon_batch,
    scale_factor,
)


def soft_edges(eps2=1.641):
    """GraspIt soft-contact edges: 5 latitudes (pi/2, pi/4, 0, -pi/4, -pi/2) with (1, 5, 8, 5, 1) directions."""
    rows = []
    for phi, nd in zip([np.pi / 2, np.pi / 4, 0.0, -np.pi / 4, -np.pi / 2], [1, 5, 8, 5, 1]):
        for j in range(nd):
            th = 2 * np.pi * j / nd
            c = np.array([np.cos(th) * np.cos(phi), np.sin(th) * np.cos(phi), np.sin(phi)])
            den = np.sqrt(c[0] ** 2 + c[1] ** 2 + (c[2] / eps2) ** 2)
            rows.append([c[0] / den, c[1] / den, 0, 0, 0, c[2] / den])
    return np.array(rows)


def scipy_eps(P):
    h = ConvexHull(P, qhull_options="QJ")
    e = -h.equations[:, -1]
    return -1.0 if e.min() <= 1e-12 * np.linalg.norm(P, axis=1).max() else float(e.min())


def pinch(w=0.02, mu=0.5, xs=(0.0, 0.03)):
    """Two contacts per side on the faces y = +-w of a box, normals pointing into the box."""
    p, n = [], []
    for s in (1, -1):
        for x in xs:
            p.append([x, s * w, 0.0])
            n.append([0.0, -s, 0.0])
    return np.array(p), np.array(n), mu


def test_hull_epsilon_matches_scipy_on_random_sets():
    rng = np.random.default_rng(0)
    for _ in range(300):
        n = int(rng.integers(4, 150))
        P = rng.normal(size=(n, 3)) + rng.normal(size=3) * rng.uniform(0, 1.5)
        assert hull_epsilon_3d(P, n) == pytest.approx(scipy_eps(P), abs=1e-7)


def test_hull_epsilon_on_coplanar_friction_cones_matches_scipy():
    # Real potential-energy point sets: many coplanar points per contact (one plane per contact).
    rng = np.random.default_rng(1)
    fe = force_edges(np.full(6, 0.4), [point_contact_edges(8)] * 6)
    for _ in range(100):
        n = rng.normal(size=(6, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        tx, ty = contact_tangents(n)
        sf = rng.uniform(0.3, 2.0, size=6)
        pts = []
        for k in range(6):
            for c in fe.coef[k, : fe.count[k]]:
                pts.append(sf[k] * (n[k] + c[0] * tx[k] + c[1] * ty[k]))
        P = np.array(pts)
        assert hull_epsilon_3d(P, len(P)) == pytest.approx(scipy_eps(P), abs=1e-7)


def test_degenerate_sets_are_not_force_closure():
    flat = np.c_[np.random.default_rng(2).normal(size=(20, 2)), np.zeros(20)]
    assert hull_epsilon_3d(flat, 20) == -1.0
    assert hull_epsilon_3d(np.zeros((5, 3)), 5) == -1.0
    assert hull_epsilon_3d(np.eye(3), 3) == -1.0


def test_tangents_are_orthonormal_and_guarded_for_y_parallel_normals():
    n = np.array([[0, 1.0, 0], [0, -1.0, 0], [1.0, 0, 0], [0.3, 0.4, np.sqrt(0.75)]])
    tx, ty = contact_tangents(n)
    for a, b, c in zip(tx, ty, n):
        M = np.stack([a, b, c])
        assert np.allclose(M @ M.T, np.eye(3), atol=1e-12)
    # GraspIt rule away from the guard: t_x = normalise(y x n).
    assert np.allclose(tx[2], np.cross([0, 1, 0], n[2]))


def test_edge_wrench_formula():
    p = np.array([[0.01, 0.02, 0.03]])
    n = np.array([[0.0, 0.0, 1.0]])
    e = np.array([[1.0, 0, 0, 0, 0, 0.5]])
    w = edge_wrenches(p, n, 0.4, [e], center=np.zeros(3), radius=0.1)
    tx, ty = contact_tangents(n)
    f = n[0] + 0.4 * tx[0]
    tau = (np.cross(p[0], f) + 0.4 * 0.5 * n[0]) / 0.1
    assert np.allclose(w[0], np.r_[f, tau])


def test_scale_factor():
    assert scale_factor(0.0, 1.0) == pytest.approx(2.0)
    assert scale_factor(51.0, 1.0) == 0.0
    assert scale_factor(10.0, 0.69) == 0.0
    assert scale_factor(25.0, 0.9) == pytest.approx(np.cos(3.14 / 2) + 1)


def test_antipodal_pinch_has_potential_force_closure():
    p, n, mu = pinch()
    fe = force_edges(np.full(4, mu), [FRICTION_EDGES_PCWF] * 4)
    eps = potential_epsilon(n, np.zeros(4), np.ones(4), fe)
    assert eps > 0
    # agrees with scipy on the same point set
    tx, ty = contact_tangents(n)
    P = np.array([2 * (n[k] + c[0] * tx[k] + c[1] * ty[k]) for k in range(4) for c in fe.coef[k]])
    assert eps == pytest.approx(scipy_eps(P), abs=1e-9)


def test_one_sided_or_far_contacts_have_no_potential_force_closure():
    p, n, mu = pinch()
    fe = force_edges(np.full(4, mu), [FRICTION_EDGES_PCWF] * 4)
    one_sided = np.tile([0.0, -1.0, 0.0], (4, 1))
    assert potential_epsilon(one_sided, np.zeros(4), np.ones(4), fe) == -1.0
    assert potential_epsilon(n, np.full(4, 60.0), np.ones(4), fe) == -1.0  # beyond 50 mm: sf = 0
    assert potential_epsilon(n, np.array([0, 0, 45.0, 45.0]), np.ones(4), fe) == -1.0  # only 2 close


def test_pruned_soft_edges_give_the_same_potential_epsilon():
    # Only the 2-D hull of (e0, e1) matters in force space; force_edges keeps those. Compare with all 20 edges.
    rng = np.random.default_rng(3)
    e = soft_edges()
    fe = force_edges(np.full(5, 0.2), [e] * 5)
    assert fe.count[0] == 8
    for _ in range(30):
        n = rng.normal(size=(5, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        d = rng.uniform(0, 30, 5)
        sf = scale_factor(d, np.ones(5))
        tx, ty = contact_tangents(n)
        P = np.array([sf[k] * (n[k] + 0.2 * (r[0] * tx[k] + r[1] * ty[k])) for k in range(5) for r in e])
        assert potential_epsilon(n, d, np.ones(5), fe) == pytest.approx(scipy_eps(P), abs=1e-9)


def test_potential_epsilon_batch_equals_single():
    rng = np.random.default_rng(4)
    fe = force_edges(np.full(5, 0.3), [FRICTION_EDGES_PCWF] * 5)
    n = rng.normal(size=(50, 5, 3))
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    d = rng.uniform(0, 40, (50, 5))
    c = rng.uniform(0.5, 1, (50, 5))
    b = potential_epsilon_batch(n, d, c, fe)
    assert np.allclose(b, [potential_epsilon(n[i], d[i], c[i], fe) for i in range(50)])
    assert np.any(b > 0) and np.any(b == -1)


def test_closed_grasp_quality_6d():
    p, n, mu = pinch(mu=0.4)
    q = grasp_quality(p, n, center=np.zeros(3), radius=0.05)
    assert q.force_closure and q.epsilon > 0 and q.volume > 0
    # two point contacts cannot resist torque about the line through them
    q2 = grasp_quality(p[[0, 2]], n[[0, 2]], center=np.zeros(3), radius=0.05)
    assert not q2.force_closure
    # soft contacts (torsional friction) can
    w = edge_wrenches(p[[0, 2]], n[[0, 2]], 0.4, soft_edges(), np.zeros(3), 0.05)
    assert gws_quality(w).epsilon > 0
    # one-sided contacts
    q3 = grasp_quality(p[:2], n[:2], center=np.zeros(3), radius=0.05)
    assert q3.epsilon == -1.0


def test_closed_grasp_quality_degenerate_inputs():
    assert gws_quality(np.zeros((3, 6))).epsilon == -1.0
    assert gws_quality(np.zeros((20, 6))).volume == 0.0
    assert grasp_quality(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3), 0.1).epsilon == -1.0


def test_lp_prefilter_gives_the_same_verdict_as_the_hull():
    from reachgrasp.grasping.quality import gws_quality, origin_in_hull

    rng = np.random.default_rng(7)
    verdicts = []
    for k in range(60):
        w = rng.normal(size=(40, 6))
        w[:, k % 6] += rng.uniform(0.0, 2.5)  # from well inside to well outside the origin
        fast, full = gws_quality(w), gws_quality(w, volume=True)
        assert fast.force_closure == full.force_closure
        if full.force_closure:
            assert fast.epsilon == full.epsilon and fast.volume == full.volume
        if not origin_in_hull(w):
            assert not full.force_closure and np.isnan(fast.volume)
        verdicts.append(full.force_closure)
    assert 0 < sum(verdicts) < len(verdicts)


def _contact_wrenches(rng, k):
    """Edge wrenches of k point contacts on a unit sphere (normals inward), with a few on a shared flat patch."""
    p = rng.normal(size=(k, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    n = -p.copy()
    n[: k // 3] = n[0]  # a flat pad: several contacts with the same normal
    return edge_wrenches(p, n, 0.4, FRICTION_EDGES_PCWF, np.zeros(3), 1.0)


def test_epsilon_without_the_whole_hull_equals_the_hulls():
    from reachgrasp.grasping.quality import gws_epsilon, gws_quality_no_volume

    rng = np.random.default_rng(11)
    held = 0
    for k in range(40):
        w = _contact_wrenches(rng, 4 + k % 21) if k % 2 else rng.normal(size=(60, 6)) + [rng.uniform(0, 1.5), 0, 0, 0, 0, 0]
        full = gws_quality(w, volume=True)
        h = ConvexHull(w, qhull_options="QJ")
        eps = gws_epsilon(w)
        q = gws_quality_no_volume(w)
        assert q.force_closure == full.force_closure and np.isnan(q.volume)
        if full.force_closure:
            held += 1
            assert q.epsilon == pytest.approx(full.epsilon, rel=1e-6)
        if eps is not None:  # the certified subset epsilon is the whole hull's (up to qhull's joggle)
            assert eps == pytest.approx(float((-h.equations[:, -1]).min()), rel=1e-6, abs=1e-9)
    assert 5 < held < 40


def test_descent_proves_the_origin_outside_where_the_cheap_test_cannot():
    from reachgrasp.grasping.quality import _descent_separates, gws_quality, origin_in_hull, separated_from_origin

    rng = np.random.default_rng(3)
    hard = screened = 0
    for k in range(40):
        # a cloud just beside the origin along a random direction, wide enough that no axis and not the mean
        # direction separates it
        u = rng.normal(size=6)
        u /= np.linalg.norm(u)
        w = rng.normal(size=(120, 6)) * 1.5
        w -= np.outer(w @ u, u)
        w = np.ascontiguousarray(w + np.outer(rng.uniform(0.02, 0.3, len(w)), u))
        assert not gws_quality(w, volume=True).force_closure
        if separated_from_origin(w):
            continue
        hard += 1
        assert _descent_separates(w, 10_000, 1e-9)  # enough steps always find the separating direction
        screened += not origin_in_hull(w)  # the screen's short descent
    assert hard >= 20 and screened >= hard // 2
    inside = np.ascontiguousarray(rng.normal(size=(120, 6)))
    assert origin_in_hull(inside) and not _descent_separates(inside, 10_000, 1e-9)
