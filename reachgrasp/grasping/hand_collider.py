"""Hand-vs-scene collision test for the annealer's inner loop: the same geometry and coal narrowphase as
``Hand.in_collision`` on the scene's ``CollisionWorld``, with the per-call Python/numpy work cut down.

Per query: hand geometry poses from the hand's FK (``Hand.geometry_transforms``), one numba pass for world AABBs and
the AABB-overlap broadphase against the static bodies, then cached ``coal.ComputeCollision`` functors on the
overlapping pairs only, stopping at the first hit. Bodies (object pieces, obstacles, robot environment; base
frame) are taken from the :class:`~reachgrasp.scene.Scene`, as ``Scene.world`` is built.
"""

from __future__ import annotations

from typing import Any, Sequence

import numba as nb
import numpy as np
from numpy.typing import NDArray

from reachgrasp.grasping.hand import _frames
from reachgrasp.kinematics.obb import obb_filter as _narrow_candidates
from reachgrasp.kinematics.obb import world_box

__all__ = ["HandCollider", "scene_bodies"]


def scene_bodies(scene: Any) -> list[tuple[str, Any, NDArray[np.float64]]]:
    """[(name, coal geometry, T_base_body)] of everything the hand must not touch, as ``Scene.world`` holds it."""
    out: list[tuple[str, Any, NDArray[np.float64]]] = []
    T_bo = np.asarray(scene.T_base_object, dtype=np.float64)
    pieces = getattr(scene, "object_collision", None)
    if pieces is None:
        pieces = getattr(scene.object, "collision_geometries", None) or (scene.object.geometry,)
    for i, g in enumerate(pieces):
        out.append(("object" if i == 0 else f"object#{i}", g, T_bo))
    for i, ob in enumerate(scene.obstacles):
        out.append((f"obstacle_{i}", ob.to_coal()[0], np.asarray(ob.T_base_obstacle, dtype=np.float64)))
    for i, ob in enumerate(getattr(scene.robot, "environment", []) or []):
        out.append((f"env_{i}", ob.to_coal()[0], np.asarray(ob.T_base_obstacle, dtype=np.float64)))
    return out


def _local_aabb(g: Any) -> NDArray[np.float64]:
    g.computeLocalAABB()
    return np.array([g.aabb_local.min_, g.aabb_local.max_], dtype=np.float64)


@nb.njit(cache=True)
def _broadphase(T_wp, T_pg, aabb, bc, bh, T_wg, pairs):
    """World poses of the hand geometries into ``T_wg`` and the (geometry, body) AABB overlaps into ``pairs``."""
    G = T_pg.shape[0]
    B = bc.shape[0]
    n = 0
    for g in range(G):
        for i in range(4):
            for j in range(4):
                s = 0.0
                for k in range(4):
                    s += T_wp[i, k] * T_pg[g, k, j]
                T_wg[g, i, j] = s
        cx = np.empty(3)
        hx = np.empty(3)
        world_box(aabb[g], T_wg[g], cx, hx)
        for b in range(B):
            if (abs(cx[0] - bc[b, 0]) <= hx[0] + bh[b, 0] and abs(cx[1] - bc[b, 1]) <= hx[1] + bh[b, 1]
                    and abs(cx[2] - bc[b, 2]) <= hx[2] + bh[b, 2]):
                pairs[n, 0] = g
                pairs[n, 1] = b
                n += 1
    return n


@nb.njit(cache=True)
def _candidate_pairs(dofs, coupling, parent, T_pj, axis, prismatic, geom_joint, T_jg, T_wp, aabb, bc, bh, obR, obc, obh,
                     T_wg, pairs, R_wg, p_wg):
    """Hand FK, broadphase and oriented-box filter in one pass: the number of (geometry, body) pairs left for the
    narrowphase, written to ``pairs``; the geometries' world poses to ``T_wg``, and for the geometries of those pairs
    their rotations and positions to ``R_wg`` (G, 3, 3) and ``p_wg`` (G, 3) (contiguous, as coal takes them)."""
    T_pg = _frames(dofs, coupling, parent, T_pj, axis, prismatic, geom_joint, T_jg)[0]
    n = _broadphase(T_wp, T_pg, aabb, bc, bh, T_wg, pairs)
    if n == 0:
        return 0
    n = _narrow_candidates(T_wg, aabb, obR, obc, obh, pairs, n)
    for i in range(n):
        g = pairs[i, 0]
        for a in range(3):
            for b in range(3):
                R_wg[g, a, b] = T_wg[g, a, b]
            p_wg[g, a] = T_wg[g, a, 3]
    return n


class HandCollider:
    """``collides(T_base_palm, dofs) -> bool`` for one hand against fixed bodies (not thread-safe)."""

    def __init__(self, hand: Any, bodies: Sequence[tuple[str, Any, NDArray[np.float64]]]) -> None:
        import coal

        self.hand = hand
        self.geoms = tuple(hand.geometries)
        self.aabb = np.ascontiguousarray(getattr(hand, "geom_aabb_local", None) if getattr(hand, "geom_aabb_local", None) is not None
                                         else np.array([_local_aabb(g) for g in self.geoms]), dtype=np.float64)
        self.body_names = [b[0] for b in bodies]
        self.body_geoms = [b[1] for b in bodies]
        self.body_tf = [coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3])) for _, _, T in bodies]
        cs, hs = [], []
        for _, g, T in bodies:
            a = _local_aabb(g)
            c, h = 0.5 * (a[0] + a[1]), 0.5 * (a[1] - a[0])
            cs.append(T[:3, :3] @ c + T[:3, 3])
            hs.append(np.abs(T[:3, :3]) @ h)
        self.bc = np.asarray(cs, dtype=np.float64).reshape(-1, 3)
        self.bh = np.asarray(hs, dtype=np.float64).reshape(-1, 3)
        # oriented boxes of the bodies: their local AABBs in the world
        obc, obh, obR = [], [], []
        for _, g, T in bodies:
            a = _local_aabb(g)
            obc.append(T[:3, :3] @ (0.5 * (a[0] + a[1])) + T[:3, 3])
            obh.append(0.5 * (a[1] - a[0]))
            obR.append(T[:3, :3])
        self.obc = np.asarray(obc, dtype=np.float64).reshape(-1, 3)
        self.obh = np.asarray(obh, dtype=np.float64).reshape(-1, 3)
        self.obR = np.ascontiguousarray(np.asarray(obR, dtype=np.float64).reshape(-1, 3, 3))
        self._last_hit = (-1, -1)
        self._functors = [[coal.ComputeCollision(g, bg) for bg in self.body_geoms] for g in self.geoms]
        self._req = coal.CollisionRequest()
        self._req.num_max_contacts = 1
        self._res = coal.CollisionResult()
        self._T_wg = np.zeros((len(self.geoms), 4, 4))
        self._pairs = np.zeros((len(self.geoms) * max(len(bodies), 1), 2), dtype=np.int64)
        self._R_wg = np.zeros((len(self.geoms), 3, 3))
        self._p_wg = np.zeros((len(self.geoms), 3))
        self._tf = [coal.Transform3s() for _ in self.geoms]  # reused, set before each use
        k = hand.kin
        self._fk_args = (np.ascontiguousarray(hand.coupling, dtype=np.float64), k.parent, k.T_parent_joint, k.axis, k.prismatic,
                         hand._geom_joint, hand._T_joint_geom)  # fmt: skip
        self._box_args = (self.aabb, self.bc, self.bh, self.obR, self.obc, self.obh, self._T_wg, self._pairs, self._R_wg,
                          self._p_wg)  # fmt: skip

    @classmethod
    def from_scene(cls, scene: Any) -> "HandCollider":
        return cls(scene.hand, scene_bodies(scene))

    def collides(self, T_base_palm: NDArray[np.float64], dofs: NDArray[np.float64]) -> bool:
        """True if any hand geometry at ``dofs`` (n_dof,), palm at ``T_base_palm``, intersects any body."""
        d = dofs.reshape(1, -1)
        if not d.flags.c_contiguous or d.dtype != np.float64:
            d = np.ascontiguousarray(d, dtype=np.float64)
        n = _candidate_pairs(d, *self._fk_args, T_base_palm, *self._box_args)
        if n == 0:
            return False
        res, req, functors, body_tf, tfs = self._res, self._req, self._functors, self.body_tf, self._tf
        pairs = self._pairs[:n].tolist()
        if n > 1:
            lh = list(self._last_hit)
            if lh in pairs:  # temporal coherence: neighbours of a colliding state tend to hit the same pair
                pairs.remove(lh)
                pairs.insert(0, lh)
        posed = -1
        for g, b in pairs:
            tf = tfs[g]
            if g != posed:  # set once per run of one geometry's pairs
                tf.setRotation(self._R_wg[g])
                tf.setTranslation(self._p_wg[g])
                posed = g
            res.clear()
            if functors[g][b](tf, body_tf[b], req, res):
                self._last_hit = (g, b)
                return True
        return False
