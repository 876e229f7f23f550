"""Antipodal pinch candidates: palm poses that put two opposing fingers on an antipodal pair of object points.

The hand's pinch is learnt from its own geometry, so any hand works: the closing DOFs move from open to closed in
free space (DOFs that do not close at their lower limit, the Barrett's spread 0) and the leaf links (fingertips)
that meet first are the opposing pair. Along that closing, :func:`pinch_family` records the gap between them, the
midpoint of their closest points and the direction between those (the pinch axis), in the palm frame.

An antipodal pair is two surface points whose inward normals oppose within the friction cone (``mu``): a ray
into the object from a sampled surface point, and its exit. For a pair of width ``d`` the palm is placed so that the
pinch midpoint at gap ``d`` sits at the pair's midpoint with the pinch axis along the pair, rolled about that axis
(evenly spaced rolls, plus the one whose approach points horizontally away from the robot's base; approaches from
below the object's base-frame horizon are skipped), and the pre-grasp posture is the one whose gap is
``d + 2 * margin``; a pose whose pre-grasp hand collides is backed off along the approach until it is free, and is
also offered backed off further (a shallower pinch, nearer the fingertips) where the object still lies between the
fingers.
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from reachgrasp.scene import Scene

__all__ = ["pinch_family", "antipodal_pairs", "antipodal_candidates"]

F64 = NDArray[np.float64]
_FAMILIES: "weakref.WeakKeyDictionary[Any, Any]" = weakref.WeakKeyDictionary()


def _leaf_links(hand: Any) -> list[str]:
    """Hand links carried by a joint that has no child joint (the fingertips)."""
    kin = hand.kin
    has_child = {int(p) for p in kin.parent}
    out = []
    for li, link in enumerate(kin.link_names):
        j = int(kin.link_joint[li])
        if j >= 0 and j not in has_child:
            out.append(link)
    return out


def pinch_family(hand: Any, n: int = 120, touch: float = 0.002) -> tuple[F64, F64, F64, F64] | None:
    """The hand's pinch along its free-space closing, up to where the fingertips meet (palm frame, metres).

    Returns:
        ``(gap (k,), centre (k, 3), axis (k, 3), dofs (k, n_dof))`` with ``gap`` falling, or None when no two
        fingertips meet (a hand without an opposing pair)."""
    if hand in _FAMILIES:
        return _FAMILIES[hand]
    from scipy.spatial import cKDTree

    open_ = np.where(hand.close_velocity != 0, hand.open_dofs, hand.dof_lower)
    shut = hand.closed_dofs  # DOFs that do not close stay at their lower limit
    leaves = _leaf_links(hand)
    meshes = hand.link_meshes()
    leaves = [lk for lk in leaves if lk in meshes]
    idx = [hand.kin.link_names.index(lk) for lk in leaves]
    V = [np.asarray(meshes[lk].vertices, dtype=np.float64) for lk in leaves]
    D = open_[None] + np.linspace(0.0, 1.0, n)[:, None] * (shut - open_)[None]
    T = hand.link_transforms(D)
    pairs = [(a, b) for a in range(len(V)) for b in range(a + 1, len(V))]
    G = np.full((n, len(pairs)), np.inf)
    C = np.zeros((n, len(pairs), 3))
    A = np.zeros((n, len(pairs), 3))
    for k in range(n):
        P = [V[q] @ T[k, i][:3, :3].T + T[k, i][:3, 3] for q, i in enumerate(idx)]
        for m, (a, b) in enumerate(pairs):
            dist, j = cKDTree(P[a]).query(P[b])
            r = int(np.argmin(dist))
            pa, pb = P[a][j[r]], P[b][r]
            G[k, m], C[k, m], A[k, m] = dist[r], 0.5 * (pa + pb), (pb - pa) / max(float(dist[r]), 1e-9)
    met = G < touch
    first = np.array([int(np.argmax(met[:, m])) if met[:, m].any() else n for m in range(len(pairs))])
    out = None
    if len(pairs) and first.min() < n:
        use = [m for m in range(len(pairs)) if first[m] <= first.min() + max(1, n // 20)]
        k = int(first.min()) + 1
        out = (G[:k, use].mean(axis=1), C[:k, use].mean(axis=1), A[:k, use[0]], D[:k])
    _FAMILIES[hand] = out
    return out


def antipodal_pairs(mesh: Any, n: int, rng: np.random.Generator, mu: float, max_width: float) -> tuple[F64, F64, F64]:
    """Antipodal point pairs on a closed mesh (object frame): ``(p1 (m, 3), p2 (m, 3), width (m,))``.

    ``n`` surface points are sampled; each one's ray into the object along its inward normal exits at ``p2``; the
    pair is antipodal when the exit's outward normal is within ``atan(mu)`` of the ray and ``width <= max_width``."""
    import trimesh

    pts, face = trimesh.sample.sample_surface(mesh, int(n), seed=int(rng.integers(2**31)))
    normals = np.asarray(mesh.face_normals)
    n1 = normals[face]
    locs, ray, tri = mesh.ray.intersects_location(pts - 1e-4 * n1, -n1, multiple_hits=True)
    best: dict[int, tuple[float, int]] = {}
    for h, (i, t) in enumerate(zip(ray, tri)):
        d = float(np.linalg.norm(locs[h] - pts[i]))
        if d > 2e-3 and (i not in best or d < best[int(i)][0]):
            best[int(i)] = (d, h)
    cos = float(np.cos(np.arctan(mu)))
    keep = [(i, h, d) for i, (d, h) in best.items()
            if d <= max_width and float(normals[tri[h]] @ n1[i]) <= -cos]
    if not keep:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    i = np.array([k[0] for k in keep], dtype=np.int64)
    h = np.array([k[1] for k in keep], dtype=np.int64)
    return pts[i], locs[h], np.array([k[2] for k in keep], dtype=np.float64)


def antipodal_candidates(scene: "Scene", rng: np.random.Generator, n_points: int = 300, n_roll: int = 8,
                         margin: float = 0.01, max_backoff: float = 0.03,
                         shallower: tuple[float, ...] = (0.015, 0.03)) -> tuple[F64, F64, F64]:  # fmt: skip
    """Pinch poses on the scene's object whose pre-grasp hand is collision-free in the scene.

    Each collision-free pinch is also offered backed off by each of ``shallower`` (m) along the approach, where
    it grips the same surfaces nearer the fingertips (an object at the border of the workspace is often reachable
    only so), if the object is still between the fingers there (the pair's midpoint, moved back as far, inside it;
    not so above a tool lying flat).

    Returns:
        ``(T_object_palm (N, 4, 4), pre_dofs (N, n_dof), target_in_object (N, 3))``: the palm poses, their pre-grasp
        DOFs and the midpoint of the antipodal pair each one pinches (object frame, metres)."""
    hand = scene.hand
    fam = pinch_family(hand)
    empty = (np.zeros((0, 4, 4)), np.zeros((0, int(hand.n_dof))), np.zeros((0, 3)))
    if fam is None:
        return empty
    gap, cen, axes, D = fam
    p1, p2, width = antipodal_pairs(scene.object.mesh, n_points, rng, float(hand.config.mu), float(gap.max()) - margin)
    T_bo = np.asarray(scene.T_base_object, dtype=np.float64)
    a_palm = hand.T_palm_approach[:3, 2]
    away = T_bo[:3, 3] * np.array([1.0, 1.0, 0.0])  # horizontal, from the base's vertical axis to the object
    away = T_bo[:3, :3].T @ (away / max(float(np.linalg.norm(away)), 1e-9))  # object frame
    poses: list[F64] = []
    pres: list[F64] = []
    targets: list[F64] = []
    for q1, q2, d in zip(p1, p2, width):
        t = 0.5 * (q1 + q2)
        kc = int(np.argmax(gap <= d)) if (gap <= d).any() else len(gap) - 1
        wide = np.nonzero(gap >= d + 2.0 * margin)[0]
        pre = D[int(wide.max()) if len(wide) else 0]
        u, g = axes[kc], cen[kc]
        ap = a_palm - (a_palm @ u) * u
        ap /= np.linalg.norm(ap)
        B_palm = np.column_stack([u, ap, np.cross(u, ap)])
        ax = (q2 - q1) / d
        e1 = np.cross(ax, T_bo[:3, :3].T @ np.array([0.0, 0.0, 1.0]))
        if np.linalg.norm(e1) < 1e-6:
            e1 = np.cross(ax, [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(ax, e1)
        rolls = list(rng.uniform(0.0, 2.0 * np.pi) + np.arange(n_roll) * 2.0 * np.pi / n_roll)
        r = away - (away @ ax) * ax  # the roll whose approach points away from the robot, if there is one
        if np.linalg.norm(r) > 1e-3:
            rolls.insert(0, float(np.arctan2(r @ e2, r @ e1)))
        for s in (1.0, -1.0):
            for phi in rolls:
                v = np.cos(phi) * e1 + np.sin(phi) * e2  # approach direction, object frame
                if (T_bo[:3, :3] @ v)[2] > 0.2:
                    continue  # from below
                B_obj = np.column_stack([s * ax, v, np.cross(s * ax, v)])
                T = np.eye(4)
                T[:3, :3] = B_obj @ B_palm.T
                T[:3, 3] = t - T[:3, :3] @ g
                for off in np.arange(0.0, max_backoff + 1e-9, 0.0025):
                    Tb = T_bo @ T
                    Tb[:3, 3] -= off * (Tb[:3, :3] @ a_palm)
                    if not hand.in_collision(Tb, pre, scene.world):
                        poses.append(np.linalg.solve(T_bo, Tb))
                        pres.append(pre)
                        targets.append(t)
                        mid = t - (off + np.asarray(shallower, dtype=np.float64))[:, None] * v
                        deep = scene.object.closest_points(mid)[1] < 0.0 if len(shallower) else []
                        for extra, inside in zip(shallower, deep):  # the same pinch nearer the fingertips
                            if not inside:  # the object is no longer between the fingers there
                                continue
                            Ts = Tb.copy()
                            Ts[:3, 3] -= extra * (Tb[:3, :3] @ a_palm)
                            if not hand.in_collision(Ts, pre, scene.world):
                                poses.append(np.linalg.solve(T_bo, Ts))
                                pres.append(pre)
                                targets.append(t)
                        break
    if not poses:
        return empty
    return np.array(poses), np.array(pres), np.array(targets)
